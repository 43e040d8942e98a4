"""The CLI's shared list parsers (kgtool.cli.common): one for camera pitches, one for repeatable floorplan
options, each with its one-line error."""

from __future__ import annotations

import pytest

from kgtool.cli.common import parse_floorplan_options, parse_horizons
from kgtool.errors import KgtoolError


def test_horizons_are_integers_in_the_order_given():
    assert parse_horizons("0,30") == (0, 30)
    assert parse_horizons(" 30 , -30,") == (30, -30)


@pytest.mark.parametrize("text, message", [
    ("a", "--horizons 'a': expected integers like 0,30"),
    ("0,1.5", "--horizons '0,1.5': expected integers like 0,30"),
    (" , ", "--horizons: give at least one camera pitch"),
])
def test_bad_horizons_are_one_line(text, message):
    with pytest.raises(KgtoolError) as exc:
        parse_horizons(text)
    assert str(exc.value) == message


def test_floorplan_options_join_repeats_and_ranges_without_repeats():
    assert parse_floorplan_options(None) == ()
    assert parse_floorplan_options(["3-5", "FloorPlan21,4", "501"]) == (3, 4, 5, 21, 501)


def test_a_backwards_floorplan_range_is_refused():
    with pytest.raises(KgtoolError) as exc:
        parse_floorplan_options(["5-3"])
    assert str(exc.value) == "--floorplan: range '5-3' runs backwards"
