"""kgtool.console (the one progress display, the reusing line) and the shared figure helpers."""

from __future__ import annotations

import io

import numpy as np
import pytest

from kgtool.console import ProgressDisplay, progress_bar, reusing_message
from kgtool.figures import moving_mean


class _Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_log_gets_one_complete_summary_line_per_interval():
    out, clock = io.StringIO(), _Clock()
    with ProgressDisplay(True, interval_s=30, stream=out, clock=clock) as p:
        t = p.task("train", 5000, completed=1000, unit="episodes", detail="starting")
        clock.t = 110
        p.update(t, completed=1200, detail="1,200 ep  3.1 ep/s  SR 12.5%")  # within the interval: nothing
        assert out.getvalue() == ""
        clock.t = 131
        p.update(t, completed=1500, detail="1,500 ep  3.2 ep/s  SR 13.0%")
        p.log("validation at 1,500 episodes: SR 20.0%")
        clock.t = 3700
        p.advance(t, 500)
    assert out.getvalue().splitlines() == [
        "train: 1,500/5,000 episodes (30 %), 1,500 ep  3.2 ep/s  SR 13.0% [0:00:31]",
        "validation at 1,500 episodes: SR 20.0%",
        "train: 2,000/5,000 episodes (40 %), 1,500 ep  3.2 ep/s  SR 13.0% [1:00:00]",
    ]


def test_bytes_and_unknown_totals_and_finish():
    out, clock = io.StringIO(), _Clock()
    with ProgressDisplay(True, stream=out, clock=clock) as p:
        update = p.bytes_task("reading relationships.json.gz")
        clock.t = 102
        update(1_500_000, 4_000_000)
        count = p.task("counting")
        p.advance(count, 7)
        p.finish(count)
        p.finish(count)  # once only
    assert out.getvalue().splitlines() == [
        "counting: 7 [0:00:00]",
        "reading relationships.json.gz: 1.5 MB/4.0 MB (38 %) [0:00:02]",
    ]


def test_disabled_prints_nothing():
    out = io.StringIO()
    with ProgressDisplay(False, stream=out) as p:
        assert p.task("x", 3) is None and p.bytes_task("y") is None
        p.advance(None)
        p.log("hidden")
    assert out.getvalue() == ""
    with progress_bar(False, "nothing", 3) as tick:
        tick(2)


def test_reusing_message():
    assert reusing_message("graph/default/v1") == \
        "reusing graph/default/v1 (inputs and parameters unchanged; --force rebuilds)"
    assert reusing_message("runs/x/v2", "retrains").endswith("; --force retrains)")


def test_moving_mean_default_window_and_given_window():
    x = np.arange(1, 41)
    s = np.array([0, 1] * 20, dtype=float)
    xm, m = moving_mean(x, s)  # 40 points: window 2
    assert xm.tolist() == list(range(2, 41)) and m.tolist() == [0.5] * 39
    xm, m = moving_mean([1, 2, 3, 4], [1.0, 2.0, 6.0, 0.0], window=3)
    assert xm.tolist() == [3.0, 4.0] and m == pytest.approx([3.0, 8 / 3])
    xm, m = moving_mean([5], [1.0])
    assert xm.tolist() == [5.0] and m.tolist() == [1.0]
