"""A run's learning curve: read from its logs (``episodes.csv``, ``validation.csv``) and drawn as a PNG.

:func:`read_run_curves` is the one reader of those logs; the eval report's learning-curve figure reads runs
through it too (docs/interfaces.md).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from kgtool.figures import moving_mean, pyplot

Curve = tuple[list[float], list[float]]


def _read_columns(path: Path, x: str, ys: tuple[str, ...]) -> tuple[np.ndarray, ...] | None:
    """Columns ``x, *ys`` of a CSV log as float arrays sorted by ``x``; None when absent, unreadable or empty."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = [r for r in csv.DictReader(fh) if all(r.get(c) not in (None, "") for c in (x, *ys))]
        cols = [np.array([float(r[c]) for r in rows]) for c in (x, *ys)]
    except (OSError, ValueError, KeyError):
        return None
    if not cols[0].size:
        return None
    order = np.argsort(cols[0], kind="stable")
    return tuple(c[order] for c in cols)


def read_run_curves(run_dir: Path) -> dict[str, Curve] | None:
    """A run's curves against training episodes, from its logs; None when it has neither log.

    ``"val"``: validation SR in % (``validation.csv``: ``episode`` = training episodes so far, ``sr``);
    ``"train"``: moving mean of the training success in % and ``"reward"``: of the episode reward
    (``episodes.csv``: ``episode``, ``success``, ``reward``; the reward curve only when the column is there).
    """
    out: dict[str, Curve] = {}
    val = _read_columns(run_dir / "validation.csv", "episode", ("sr",))
    if val is not None:
        out["val"] = (val[0].tolist(), (100 * val[1]).tolist())
    train = _read_columns(run_dir / "episodes.csv", "episode", ("success",))
    if train is not None:
        xm, sm = moving_mean(*train)
        out["train"] = (xm.tolist(), (100 * sm).tolist())
        rewards = _read_columns(run_dir / "episodes.csv", "episode", ("reward",))
        if rewards is not None:
            xr, rm = moving_mean(*rewards)
            out["reward"] = (xr.tolist(), rm.tolist())
    return out or None


def learning_curve(run_dir: Path, out: Path, title: str = "") -> Path | None:
    """Success rate and reward (moving means) against episodes, with the validation SR, as a PNG at ``out``;
    None when the run has no training log yet."""
    curves = read_run_curves(run_dir)
    if curves is None or "train" not in curves:
        return None
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True, dpi=110)
    xm, sm = curves["train"]
    a1.plot(xm, sm, label="training (moving mean)", color="tab:blue")
    if "val" in curves:
        a1.plot(*curves["val"], "o-", color="tab:red", label="validation floorplans")
    a1.set_ylabel("success rate (%)")
    a1.legend(loc="best", fontsize=8)
    a1.grid(alpha=0.3)
    if "reward" in curves:
        a2.plot(*curves["reward"], color="tab:green")
    a2.set_ylabel("episode reward")
    a2.set_xlabel("training episodes")
    a2.grid(alpha=0.3)
    if title:
        a1.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out
