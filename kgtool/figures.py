"""Plots shared by the stages (matplotlib, headless Agg backend)."""

from __future__ import annotations

import multiprocessing
import signal
import sys
from pathlib import Path
from typing import Sequence, cast

import numpy as np


def pyplot():
    """matplotlib.pyplot on the headless Agg backend (imported on first use: matplotlib is slow to import)."""
    import matplotlib  # lazy: matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt  # lazy: matplotlib

    return plt



def moving_mean(x: Sequence[float] | np.ndarray, values: Sequence[float] | np.ndarray,
                window: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The learning-curve moving mean: ``(x[window-1:], mean of each window of values)``.

    ``window`` defaults to a twentieth of the points, between 1 and 2000.
    """
    x = np.asarray(x, dtype=float)
    values = np.asarray(values, dtype=float)
    win = int(window) if window is not None else int(max(1, min(len(x) // 20 or 1, 2000)))
    return x[win - 1:], np.convolve(values, np.ones(win) / win, mode="valid")


def heatmap(
    matrix: np.ndarray,
    row_labels: Sequence[str],
    col_labels: Sequence[str],
    path: Path,
    title: str = "",
    annotate: bool | None = None,
    cmap: str = "viridis",
    vmin: float | None = None,
    vmax: float | None = None,
    colorbar_label: str = "",
    mesh: bool | None = None,
) -> Path:
    """Write a labelled heatmap PNG. Cells are annotated with their values when the matrix is small.

    ``mesh=True`` draws the cells as a mesh (pcolormesh) instead of an image: the same picture, with far less
    memory for large figures (imshow resamples to a float canvas of the whole figure: ~140 MB at 101 x 101);
    the default (``None``) uses the mesh for matrices larger than 20 x 20.
    """
    matrix = np.asarray(matrix, dtype=float)
    frame = HeatmapFrame(matrix.shape, row_labels, col_labels, title=title, annotate=annotate, cmap=cmap,
                         vmin=vmin, vmax=vmax, colorbar_label=colorbar_label, mesh=mesh, values=matrix)
    return frame.save(matrix, path)


class HeatmapFrame:
    """A heatmap laid out before its values are known: figure, labels, colour bar and layout come first, and
    :meth:`save` fills the cells and writes the PNG (the part that needs the values, a single render).

    ``title`` is the frame's title; :meth:`save` may replace its text (one line of the same font, so the layout
    holds). ``values``, when already known, spare the colour scale's update.
    """

    def __init__(self, shape: tuple[int, int], row_labels: Sequence[str], col_labels: Sequence[str],
                 title: str = "", annotate: bool | None = None, cmap: str = "viridis",
                 vmin: float | None = None, vmax: float | None = None, colorbar_label: str = "",
                 mesh: bool | None = None, values: np.ndarray | None = None):
        self.plt = plt = pyplot()
        n_rows, n_cols = shape
        self.shape, self.vmin, self.vmax = (n_rows, n_cols), vmin, vmax
        self.annotate = n_rows * n_cols <= 120 if annotate is None else annotate
        self.mesh = max(n_rows, n_cols) > 20 if mesh is None else mesh
        matrix = np.zeros(shape) if values is None else values
        cell = 0.42 if max(n_rows, n_cols) <= 20 else 0.16
        width = max(4.0, 2.5 + cell * n_cols)
        height = max(3.0, 1.8 + cell * n_rows)
        self.fig, ax = plt.subplots(figsize=(width, height), dpi=110)
        self.ax = ax
        if self.mesh:
            self.cells = ax.pcolormesh(np.arange(n_cols + 1) - 0.5, np.arange(n_rows + 1) - 0.5, matrix,
                                       cmap=cmap, vmin=vmin, vmax=vmax)
            ax.set_xlim(-0.5, n_cols - 0.5)
            ax.set_ylim(n_rows - 0.5, -0.5)
        else:
            self.cells = ax.imshow(matrix, cmap=cmap, vmin=vmin, vmax=vmax, aspect="auto",
                                   interpolation="nearest")
        fontsize = 8 if max(n_rows, n_cols) <= 20 else 4
        if self.mesh:  # labels as plain texts: matplotlib's Tick objects cost half the drawing time at 101 x 101
            ax.set_xticks([])
            ax.set_yticks([])
            below, left = ax.get_xaxis_transform(), ax.get_yaxis_transform()
            for j, label in enumerate(col_labels):
                ax.text(j, -0.004, str(label), rotation=90, fontsize=fontsize, ha="center", va="top",
                        transform=below)
            for i, label in enumerate(row_labels):
                ax.text(-0.004, i, str(label), fontsize=fontsize, ha="right", va="center", transform=left)
        else:
            ax.set_xticks(range(n_cols))
            ax.set_xticklabels(col_labels, rotation=90, fontsize=fontsize)
            ax.set_yticks(range(n_rows))
            ax.set_yticklabels(row_labels, fontsize=fontsize)
        self._values_known = values is not None
        cb = self.fig.colorbar(self.cells, ax=ax, fraction=0.04, pad=0.02)
        if colorbar_label:
            cb.set_label(colorbar_label)
        self.title = ax.set_title(title, fontsize=10) if title else None
        self.fig.tight_layout()

    def save(self, matrix: np.ndarray, path: Path, title: str | None = None) -> Path:
        """Fill the cells with ``matrix`` (of the frame's shape), set ``title`` if given, write ``path``."""
        matrix = np.asarray(matrix, dtype=float)
        if matrix.shape != self.shape:
            raise ValueError(f"heatmap of shape {self.shape} given a matrix of shape {matrix.shape}")
        if not self._values_known:
            self.cells.set_array(matrix)
            if self.vmin is None or self.vmax is None:  # the scale the values would have set at creation
                self.cells.norm.vmin, self.cells.norm.vmax = self.vmin, self.vmax
                self.cells.autoscale_None()
                self.fig.tight_layout()  # the colour bar's tick labels, so the layout, follow the scale
        if self.annotate:
            finite = matrix[np.isfinite(matrix)]
            mid = (finite.max() + finite.min()) / 2 if finite.size else 0.0
            for i in range(self.shape[0]):
                for j in range(self.shape[1]):
                    v = matrix[i, j]
                    if np.isfinite(v) and v != 0:
                        self.ax.text(j, i, f"{v:.2g}", ha="center", va="center", fontsize=7,
                                     color="black" if v > mid else "white")
        if title is not None and self.title is not None:
            self.title.set_text(title)
        path = Path(path)
        self.fig.savefig(path)
        self.plt.close(self.fig)
        return path


def background_drawing_available() -> bool:
    """Whether :class:`BackgroundHeatmap` draws in a second process here: Linux's fork (elsewhere forking a
    process that has loaded GUI or system frameworks is not safe, and spawning one costs more than it saves)."""
    return sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()


class BackgroundHeatmap:
    """One heatmap drawn by a second process, so that its cost overlaps the caller's work.

    Started before the values are known, the process imports matplotlib and lays out a :class:`HeatmapFrame`
    (``HeatmapFrame``'s arguments) meanwhile; :meth:`save` hands it the values, and :meth:`wait` returns once
    the PNG is written. Where the process cannot be forked, or dies, the heatmap is drawn here instead, so the
    picture is always written; an error while drawing it is raised by :meth:`wait` as it would be in-process.
    """

    def __init__(self, shape: tuple[int, int], row_labels: Sequence[str], col_labels: Sequence[str],
                 **frame_options):
        self._frame_args = (cast("tuple[int, int]", tuple(shape)), list(row_labels), list(col_labels), frame_options)
        self._job: tuple[np.ndarray, Path, str | None] | None = None
        self._proc = self._conn = None
        if background_drawing_available():
            ctx = multiprocessing.get_context("fork")
            self._conn, child = ctx.Pipe()
            self._proc = ctx.Process(target=_draw_when_told, args=(child, self._frame_args), daemon=True)
            self._proc.start()
            child.close()

    @property
    def pid(self) -> int | None:
        """The drawing process's id while it runs (None: the heatmap is drawn in this process)."""
        return self._proc.pid if self._proc is not None and self._proc.is_alive() else None

    def save(self, matrix: np.ndarray, path: Path, title: str | None = None) -> None:
        """Hand over the values and the file to write (returns at once; :meth:`wait` for the file)."""
        self._job = (np.asarray(matrix, dtype=float), Path(path), title)
        if self._conn is not None:
            try:
                self._conn.send(self._job)
            except OSError:  # the process is gone: wait() draws here
                self.close()

    def wait(self) -> Path:
        """The written PNG's path, once it is written."""
        if self._job is None:
            raise RuntimeError("BackgroundHeatmap.wait() before save()")
        matrix, path, title = self._job
        if self._conn is not None:
            try:
                kind, detail = self._conn.recv()
            except (EOFError, OSError):
                kind, detail = "gone", ""
            self.close()
            if kind == "ok":
                return path
            if kind == "error":
                raise detail
        shape, rows, cols, options = self._frame_args
        return HeatmapFrame(shape, rows, cols, **options).save(matrix, path, title)

    def close(self) -> None:
        """Stop the process if it still runs (idempotent)."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if self._proc is not None:
            if self._proc.is_alive():
                self._proc.terminate()
            self._proc.join()
            self._proc = None

    def __enter__(self) -> "BackgroundHeatmap":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _draw_when_told(conn, frame_args) -> None:
    """The second process of :class:`BackgroundHeatmap`: lay out the frame, then draw what it is sent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C is the caller's to handle; it stops this process
    shape, rows, cols, options = frame_args
    try:
        frame = HeatmapFrame(shape, rows, cols, **options)
        matrix, path, title = conn.recv()
        frame.save(matrix, path, title)
        conn.send(("ok", ""))
    except EOFError:  # the caller went away without a job
        pass
    except Exception as exc:  # handed to the caller, which raises it
        conn.send(("error", exc))
    finally:
        conn.close()
