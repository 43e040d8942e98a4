"""A run's learning curve: read from its logs (``episodes.csv``, ``validation.csv``) and drawn as a PNG.

:func:`read_run_curves` (and :func:`convergence_points`, the training-floorplan validations with their episode
counts) are the one reader of those logs; the eval report's learning-curve and convergence figures read runs
through them too (docs/interfaces.md).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from kgtool.figures import moving_mean, pyplot

Curve = tuple[list[float], list[float]]


def _read_rows(path: Path) -> list[dict[str, str]] | None:
    """The rows of a CSV log; None when it is absent or unreadable."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            return list(csv.DictReader(fh))
    except (OSError, UnicodeDecodeError, csv.Error):
        return None


def _columns(rows: list[dict[str, str]] | None, x: str, y: str) -> tuple[np.ndarray, np.ndarray] | None:
    """Columns ``x`` and ``y`` of the rows holding both, as float arrays sorted by ``x``; None when none does
    or a value is not a number."""
    if rows is None:
        return None
    kept = [r for r in rows if r.get(x) not in (None, "") and r.get(y) not in (None, "")]
    try:
        xs = np.array([float(r[x]) for r in kept])
        ys = np.array([float(r[y]) for r in kept])
    except ValueError:
        return None
    if not xs.size:
        return None
    order = np.argsort(xs, kind="stable")
    return xs[order], ys[order]


def read_run_curves(run_dir: Path) -> dict[str, Curve] | None:
    """A run's curves against training episodes, from its logs; None when it has neither log.

    ``"val"``: validation SR in % (``validation.csv``: ``episode`` = training episodes so far, ``sr``);
    ``"train_floorplans"``: the SR in % on training floorplans at each validation (``train_sr``, written with
    ``kgtool train --train-sr-episodes``); ``"val_cpu"`` / ``"train_floorplans_cpu"``: the same two against the
    run's CPU seconds so far (``cpu_s``; local backend only);
    ``"train"``: moving mean of the training success in % and ``"reward"``: of the episode reward
    (``episodes.csv``: ``episode``, ``success``, ``reward``; the reward curve only when the column is there).
    """
    out: dict[str, Curve] = {}
    val_rows = _read_rows(run_dir / "validation.csv")
    for key, x, y in (("val", "episode", "sr"), ("train_floorplans", "episode", "train_sr"),
                      ("val_cpu", "cpu_s", "sr"), ("train_floorplans_cpu", "cpu_s", "train_sr")):
        xy = _columns(val_rows, x, y)
        if xy is not None:
            out[key] = (xy[0].tolist(), (100 * xy[1]).tolist())
    episodes = _read_rows(run_dir / "episodes.csv")  # read once for both curves: it holds every episode
    train = _columns(episodes, "episode", "success")
    if train is not None:
        xm, sm = moving_mean(*train)
        out["train"] = (xm.tolist(), (100 * sm).tolist())
        rewards = _columns(episodes, "episode", "reward")
        if rewards is not None:
            xr, rm = moving_mean(*rewards)
            out["reward"] = (xr.tolist(), rm.tolist())
    return out or None


def convergence_points(run_dir: Path) -> list[dict[str, float]]:
    """The validations of a run that also measured the SR on training floorplans, sorted by episode: each
    ``{"episode", "sr", "episodes", "train_sr", "train_episodes"}`` (rates in [0, 1], counts of episodes);
    ``[]`` for a run without those columns (one from before ``--train-sr-episodes``, or trained without it)."""
    keys = ("episode", "sr", "episodes", "train_sr", "train_episodes")
    out = []
    for r in _read_rows(run_dir / "validation.csv") or []:
        try:
            point = {k: float(r[k]) for k in keys if r.get(k) not in (None, "")}
        except ValueError:
            continue
        if len(point) == len(keys) and point["episodes"] > 0 and point["train_episodes"] > 0:
            out.append(point)
    return sorted(out, key=lambda p: p["episode"])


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
    if "train_floorplans" in curves:
        a1.plot(*curves["train_floorplans"], "s--", color="tab:purple", label="training floorplans (fixed list)")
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
