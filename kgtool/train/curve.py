"""The learning curve of a run (training success and reward, validation SR, against episodes) as a PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def learning_curve(run_dir: Path, out: Path, title: str = "") -> Path | None:
    """success rate and reward (moving averages) against episodes, with the validation SR; a PNG."""
    from kgtool.figures import moving_mean, pyplot

    ep_path = run_dir / "episodes.csv"
    if not ep_path.is_file():
        return None
    data = np.genfromtxt(ep_path, delimiter=",", names=True, dtype=None, encoding="utf-8")
    if data.size == 0:
        return None
    data = np.atleast_1d(data)
    x = data["episode"].astype(float)
    s = data["success"].astype(float)
    r = data["reward"].astype(float)
    xm, sm = moving_mean(x, s)
    _, rm = moving_mean(x, r)
    win = len(x) - len(xm) + 1
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True, dpi=110)
    a1.plot(xm, 100 * sm, label=f"training (moving mean of {win})", color="tab:blue")
    val_path = run_dir / "validation.csv"
    if val_path.is_file():
        v = np.atleast_1d(np.genfromtxt(val_path, delimiter=",", names=True, dtype=None, encoding="utf-8"))
        if v.size:
            a1.plot(v["episode"].astype(float), 100 * v["sr"].astype(float), "o-", color="tab:red",
                    label="validation floorplans")
    a1.set_ylabel("success rate (%)")
    a1.legend(loc="best", fontsize=8)
    a1.grid(alpha=0.3)
    a2.plot(xm, rm, color="tab:green")
    a2.set_ylabel("episode reward")
    a2.set_xlabel("training episodes")
    a2.grid(alpha=0.3)
    if title:
        a1.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out
