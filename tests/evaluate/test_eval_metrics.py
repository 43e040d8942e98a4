"""SR / SPL / bootstrap on hand-computed scripted episodes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kgtool.evaluate.metrics import (
    END_DONE,
    END_DONE_EARLY,
    END_LIMIT,
    EpisodeResult,
    aggregate,
    aggregate_to_json,
    bootstrap_ci,
    rate,
    spl,
    summarize,
)


def ep(eid, optimal, length, success, room="kitchen", seed=0, model="m", ended=None, reward=0.0):
    ended = ended or (END_DONE if success else END_LIMIT)
    return EpisodeResult(model, seed, eid, room, 21, "Mug", optimal, success, length, reward, ended)


# an optimal success (5 nodes, 4 moves + Done), a detour (5 nodes, 8 actions), a failure (7 nodes), a short one
SCRIPTED = [
    ep("optimal", 5, 5, True),
    ep("detour", 5, 8, True),
    ep("failure", 7, 100, False),
    ep("short", 3, 4, True, room="bedroom"),
]


def test_spl_single_values():
    assert spl(True, 5, 5) == 1.0
    assert spl(True, 5, 8) == pytest.approx(5 / 8)
    assert spl(False, 7, 100) == 0.0
    assert spl(True, 3, 4) == pytest.approx(0.75)
    # an agent shorter than the optimum (only possible with an environment stop) is capped at 1
    assert spl(True, 4, 3) == 1.0
    # unreachable target
    assert spl(True, -1, 3) == 0.0


def test_spl_vectorised():
    out = spl(np.array([1, 1, 0]), np.array([5, 5, 7]), np.array([5, 8, 100]))
    assert out.tolist() == pytest.approx([1.0, 0.625, 0.0])


def test_summary_l1_and_l5_hand_computed():
    s1 = summarize(SCRIPTED, 1)
    assert s1.n == 4
    assert s1.sr.value == pytest.approx(3 / 4)
    assert s1.spl.value == pytest.approx((1 + 0.625 + 0 + 0.75) / 4)
    s5 = summarize(SCRIPTED, 5)
    assert s5.n == 3  # the length-3 episode is left out
    assert s5.sr.value == pytest.approx(2 / 3)
    assert s5.spl.value == pytest.approx((1 + 0.625) / 3)
    assert s1.mean_length == pytest.approx((5 + 8 + 100 + 4) / 4)
    assert s1.ended_by[END_DONE] == pytest.approx(0.75)
    assert s1.ended_by[END_LIMIT] == pytest.approx(0.25)


def test_aggregate_per_room():
    agg = aggregate(SCRIPTED)
    kitchen = agg["m"]["rooms"]["kitchen"]
    bedroom = agg["m"]["rooms"]["bedroom"]
    assert kitchen[1].sr.value == pytest.approx(2 / 3)
    assert kitchen[1].spl.value == pytest.approx((1 + 0.625) / 3)
    assert bedroom[1].sr.value == 1.0 and bedroom[1].spl.value == pytest.approx(0.75)
    assert bedroom[5].n == 0 and math.isnan(bedroom[5].sr.value)
    js = aggregate_to_json(agg)
    assert js["m"]["overall"]["L>=5"]["sr"]["value"] == pytest.approx(2 / 3)


def test_seed_spread_and_paired_means():
    # two seeds: episode a succeeds in both, b only under seed 1
    rows = [ep("a", 2, 2, True, seed=0), ep("b", 2, 3, False, seed=0),
            ep("a", 2, 2, True, seed=1), ep("b", 2, 4, True, seed=1)]
    s = summarize(rows)
    assert s.sr.per_seed == (0.5, 1.0)
    assert s.sr.value == pytest.approx(0.75)
    assert s.sr.seed_std == pytest.approx(np.std([0.5, 1.0], ddof=1))
    assert s.spl.per_seed == pytest.approx((0.5, (1 + 0.5) / 2))


def test_incomplete_seeds_rejected():
    from kgtool.errors import KgtoolError

    rows = [ep("a", 2, 2, True, seed=0), ep("b", 2, 3, False, seed=0), ep("a", 2, 2, True, seed=1)]
    with pytest.raises(KgtoolError, match="incomplete"):
        summarize(rows)


def test_bootstrap_reproducible_with_seed():
    values = np.r_[np.ones(300), np.zeros(700)]
    a = bootstrap_ci(values, seed=7)
    b = bootstrap_ci(values, seed=7)
    assert a == b
    assert a[0] < 0.3 < a[1]
    spls = np.random.default_rng(0).random(200)  # continuous values: another seed moves the ends
    assert bootstrap_ci(spls, seed=1) == bootstrap_ci(spls, seed=1)
    assert bootstrap_ci(spls, seed=1) != bootstrap_ci(spls, seed=2)
    # normal approximation: 0.3 +- 1.96 * sqrt(0.3 * 0.7 / 1000) = 0.3 +- 0.0284
    assert a[0] == pytest.approx(0.3 - 0.0284, abs=0.006)
    assert a[1] == pytest.approx(0.3 + 0.0284, abs=0.006)
    assert a[0] < 0.3 < a[1]


def test_bootstrap_degenerate_inputs():
    assert bootstrap_ci([0.4]) == (0.4, 0.4)
    lo, hi = bootstrap_ci([])
    assert math.isnan(lo) and math.isnan(hi)
    m = rate(np.ones((5, 3)))
    assert (m.value, m.ci_low, m.ci_high, m.seed_std) == (1.0, 1.0, 1.0, 0.0)


def test_episode_row_and_pct():
    r = ep("x", 4, 8, True, ended=END_DONE)
    assert r.row()["spl"] == 0.5
    m = rate(np.array([1.0, 0.0, 1.0, 1.0]))
    assert m.pct().startswith("75.0 [")
    assert ep("y", 4, 1, False, ended=END_DONE_EARLY).spl == 0.0


def test_paired_difference():
    from kgtool.evaluate.metrics import paired_difference

    a = [ep("e1", 3, 3, True, model="a"), ep("e2", 3, 6, True, model="a"), ep("e3", 3, 9, False, model="a")]
    b = [ep("e1", 3, 3, False, model="b"), ep("e2", 3, 3, True, model="b"), ep("e3", 3, 3, False, model="b")]
    d = paired_difference(a, b)
    assert d.value == pytest.approx(1 / 3)  # e1: 1 - 0, e2: 1 - 1, e3: 0 - 0
    assert d.ci_low <= d.value <= d.ci_high
    s = paired_difference(a, b, "spl")
    assert s.value == pytest.approx((1.0 + 0.5 - 1.0 + 0.0) / 3)
    same = paired_difference(a, a)
    assert (same.value, same.ci_low, same.ci_high) == (0.0, 0.0, 0.0)
