"""Plots shared by the stages (matplotlib, headless Agg backend)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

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
    plt = pyplot()
    matrix = np.asarray(matrix, dtype=float)
    n_rows, n_cols = matrix.shape
    if annotate is None:
        annotate = n_rows * n_cols <= 120
    if mesh is None:
        mesh = max(n_rows, n_cols) > 20
    cell = 0.42 if max(n_rows, n_cols) <= 20 else 0.16
    width = max(4.0, 2.5 + cell * n_cols)
    height = max(3.0, 1.8 + cell * n_rows)
    fig, ax = plt.subplots(figsize=(width, height), dpi=110)
    if mesh:
        im = ax.pcolormesh(np.arange(n_cols + 1) - 0.5, np.arange(n_rows + 1) - 0.5, matrix, cmap=cmap,
                           vmin=vmin, vmax=vmax)
        ax.set_xlim(-0.5, n_cols - 0.5)
        ax.set_ylim(n_rows - 0.5, -0.5)
    else:
        im = ax.imshow(matrix, cmap=cmap, vmin=vmin, vmax=vmax, aspect="auto", interpolation="nearest")
    fontsize = 8 if max(n_rows, n_cols) <= 20 else 4
    if mesh:  # labels as plain texts: matplotlib's Tick objects cost half the drawing time at 101 x 101
        ax.set_xticks([])
        ax.set_yticks([])
        below, left = ax.get_xaxis_transform(), ax.get_yaxis_transform()
        for j, label in enumerate(col_labels):
            ax.text(j, -0.004, str(label), rotation=90, fontsize=fontsize, ha="center", va="top", transform=below)
        for i, label in enumerate(row_labels):
            ax.text(-0.004, i, str(label), fontsize=fontsize, ha="right", va="center", transform=left)
    else:
        ax.set_xticks(range(n_cols))
        ax.set_xticklabels(col_labels, rotation=90, fontsize=fontsize)
        ax.set_yticks(range(n_rows))
        ax.set_yticklabels(row_labels, fontsize=fontsize)
    if annotate:
        finite = matrix[np.isfinite(matrix)]
        mid = (finite.max() + finite.min()) / 2 if finite.size else 0.0
        for i in range(n_rows):
            for j in range(n_cols):
                v = matrix[i, j]
                if np.isfinite(v) and v != 0:
                    ax.text(j, i, f"{v:.2g}", ha="center", va="center", fontsize=7,
                            color="black" if v > mid else "white")
    cb = fig.colorbar(im, ax=ax, fraction=0.04, pad=0.02)
    if colorbar_label:
        cb.set_label(colorbar_label)
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
