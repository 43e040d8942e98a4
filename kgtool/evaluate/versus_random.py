"""Is each model better than Random? The paired difference of success rates on the same episodes.

Random (the paper's baseline, ``--random``) runs the very episodes every model runs, so the per-episode
difference of success, averaged over seeds, with its paired bootstrap 95 % interval, says whether a model does
better than chance here: a model is *better than Random* only when that interval lies above 0.
"""

from __future__ import annotations

from typing import Any, Sequence

from kgtool.evaluate.blocks import Block, fmt
from kgtool.evaluate.metrics import paired_difference
from kgtool.evaluate.models import RANDOM_LABEL


def versus_random(traces: Sequence[Any], stop: str, cfg: Any) -> tuple[list[Block], list[dict[str, Any]]]:
    """The report's blocks and rows ``{"model", "SR L>=1 minus Random", "better_than_random"}``, one row per
    model other than Random; nothing when Random was not evaluated (or is alone)."""
    results_by: dict[str, list[Any]] = {}
    for t in traces:
        results_by.setdefault(t.result.model, []).append(t.result)
    if RANDOM_LABEL not in results_by or len(results_by) < 2:
        return [], []
    rows: list[dict[str, Any]] = []
    cells = []
    for label, results in results_by.items():
        if label == RANDOM_LABEL:
            continue
        d = paired_difference(results, results_by[RANDOM_LABEL], "success", 1, n_resamples=cfg.bootstrap,
                              seed=cfg.seed)
        better = bool(d.ci_low > 0)  # NaN (no common episode) compares False: not shown to be better
        rows.append({"model": label, "SR L>=1 minus Random": d.to_dict(), "better_than_random": better})
        cells.append([label, fmt(d), "yes" if better else "**no**"])
    blocks: list[Block] = [
        ("h2", f"Against Random (stop: {stop})"),
        ("table", ["Model", "SR − Random, L>=1", "Better than Random"], cells),
        ("p", "The success rate minus Random's on the same episodes, in percentage points, with its paired "
              "bootstrap 95 % interval: a model is better than Random only when the interval lies above 0.")]
    weak = [r["model"] for r in rows if not r["better_than_random"]]
    if weak:
        blocks.append(("p", f"**Not better than Random** on the paired interval: {', '.join(weak)}."))
    return blocks, rows


def not_better_lines(rows: Sequence[dict[str, Any]]) -> list[str]:
    """The lines ``kgtool eval`` prints under its table for the models not better than Random."""
    out = []
    for r in rows:
        if not r.get("better_than_random", True):
            d = r["SR L>=1 minus Random"]
            lo, hi = d["ci95"]
            out.append(f"  not better than Random: {r['model']} (SR L>=1 {100 * d['value']:+.1f} points against "
                       f"Random on the same episodes, paired 95 % interval [{100 * lo:+.1f}, {100 * hi:+.1f}])")
    return out
