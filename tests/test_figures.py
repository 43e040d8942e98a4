"""kgtool.figures: a heatmap laid out before its values, and drawn by a second process."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest
from matplotlib.image import imread

from kgtool.figures import BackgroundHeatmap, HeatmapFrame, background_drawing_available, heatmap

ROWS = ["Apple", "Bowl", "Cup"]
COLS = ["Sink", "Stove", "Fridge", "Table"]
FIXED = dict(annotate=False, cmap="Greys", vmin=0, vmax=1, colorbar_label="edge")


def _matrix(shape=(3, 4)) -> np.ndarray:
    m = np.zeros(shape)
    m[0, 1] = m[2, 3] = 1.0
    return m


def test_a_frame_laid_out_first_draws_the_same_picture_as_heatmap(tmp_path):
    heatmap(_matrix(), ROWS, COLS, tmp_path / "direct.png", title="2 edges", **FIXED)
    frame = HeatmapFrame((3, 4), ROWS, COLS, title="placeholder", **FIXED)
    frame.save(_matrix(), tmp_path / "frame.png", title="2 edges")
    assert np.array_equal(imread(tmp_path / "direct.png"), imread(tmp_path / "frame.png"))


def test_a_frame_without_limits_scales_to_the_values_it_is_given(tmp_path):
    frame = HeatmapFrame((3, 4), ROWS, COLS)
    values = _matrix() * 7.0 - 2.0
    frame.save(values, tmp_path / "auto.png")
    assert (frame.cells.norm.vmin, frame.cells.norm.vmax) == (-2.0, 5.0)


def test_a_frame_refuses_a_matrix_of_another_shape(tmp_path):
    frame = HeatmapFrame((3, 4), ROWS, COLS, **FIXED)
    with pytest.raises(ValueError, match=r"shape \(3, 4\) given a matrix of shape \(4, 3\)"):
        frame.save(np.zeros((4, 3)), tmp_path / "x.png")


@pytest.mark.skipif(not background_drawing_available(), reason="draws in a second process on Linux only")
def test_the_background_heatmap_is_drawn_by_another_process_and_matches(tmp_path):
    heatmap(_matrix(), ROWS, COLS, tmp_path / "direct.png", title="2 edges", **FIXED)
    with BackgroundHeatmap((3, 4), ROWS, COLS, title="placeholder", **FIXED) as painter:
        pid = painter.pid
        assert pid is not None and pid != os.getpid()
        painter.save(_matrix(), tmp_path / "bg.png", title="2 edges")
        assert painter.wait() == tmp_path / "bg.png"
        assert painter.pid is None  # joined
    assert np.array_equal(imread(tmp_path / "direct.png"), imread(tmp_path / "bg.png"))


def test_a_dead_background_process_still_leaves_the_picture(tmp_path):
    with BackgroundHeatmap((3, 4), ROWS, COLS, title="t", **FIXED) as painter:
        if painter.pid is not None:
            os.kill(painter.pid, signal.SIGKILL)
        painter.save(_matrix(), tmp_path / "bg.png", title="t")
        assert painter.wait() == tmp_path / "bg.png"
    heatmap(_matrix(), ROWS, COLS, tmp_path / "direct.png", title="t", **FIXED)
    assert np.array_equal(imread(tmp_path / "direct.png"), imread(tmp_path / "bg.png"))


def test_an_error_while_drawing_is_raised_by_wait(tmp_path):
    with BackgroundHeatmap((3, 4), ROWS, COLS, **FIXED) as painter:
        painter.save(_matrix(), tmp_path / "missing-folder" / "x.png")
        with pytest.raises(FileNotFoundError):
            painter.wait()


def test_closing_without_a_job_stops_the_process():
    painter = BackgroundHeatmap((3, 4), ROWS, COLS, **FIXED)
    pid = painter.pid
    painter.close()
    painter.close()
    assert painter.pid is None
    if pid is not None:
        with pytest.raises(ProcessLookupError):  # gone, and reaped
            os.kill(pid, 0)


def test_without_a_second_process_the_heatmap_is_drawn_here(tmp_path, monkeypatch):
    import kgtool.figures as figures

    monkeypatch.setattr(figures, "background_drawing_available", lambda: False)
    with BackgroundHeatmap((3, 4), ROWS, COLS, title="t", **FIXED) as painter:
        assert painter.pid is None
        painter.save(_matrix(), tmp_path / "here.png", title="t")
        assert painter.wait() == tmp_path / "here.png"
    heatmap(_matrix(), ROWS, COLS, tmp_path / "direct.png", title="t", **FIXED)
    assert np.array_equal(imread(tmp_path / "direct.png"), imread(tmp_path / "here.png"))
