"""The paper's convergence claim (its figure of training and test SR against episodes): MJOLNIR's SR on
training floorplans and on unseen floorplans rise together, while Scene Priors reaches about 90 % on its
training floorplans and about 35 % on test ones.

Read from the evaluated runs' ``validation.csv`` (``kgtool train --train-sr-episodes N``: each validation also
plays a fixed list on the training floorplans; :func:`kgtool.train.curve.convergence_points`). Per model kind
(:func:`kgtool.evaluate.order.variant_key`), its runs (training seeds) are taken at the **last common
validation**: each run's last validation with both SRs at or before the earliest of the runs' final ones (the
same episode for runs validated on the same schedule). The **gap** is training-floorplan SR minus validation
SR, with the episodes of every run pooled (their successes and episodes summed) and a 95 % **Newcombe hybrid
score interval** (his method 10: Wilson intervals of the two rates combined), conditional on the trained
runs; the spread of the per-run gaps over seeds is reported beside it. Two models' gaps are compared by the
MOVER interval of their difference (:func:`difference_interval`, the same construction).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

from kgtool.evaluate import paper
from kgtool.evaluate.blocks import Block
from kgtool.evaluate.order import variant_key
from kgtool.train.accounting import wilson_interval
from kgtool.train.curve import convergence_points, read_run_curves

METHOD = ("Newcombe hybrid score interval (Wilson intervals of the two rates combined) over the episodes of "
          "the runs pooled")
HOW_TO = ("No convergence figure: no evaluated run measured its SR on training floorplans; train with "
          "`kgtool train --train-sr-episodes N` (e.g. 250) to get it.")

Interval = tuple[float, float, float]  # (value, low, high)


def newcombe_interval(k1: int, n1: int, k2: int, n2: int, z: float = 1.96) -> Interval:
    """p1 - p2 of two independent rates k1/n1 and k2/n2 with Newcombe's hybrid score 95 % interval."""
    p1, p2 = k1 / n1, k2 / n2
    l1, u1 = wilson_interval(p1, n1, z)
    l2, u2 = wilson_interval(p2, n2, z)
    d = p1 - p2
    return d, d - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2), d + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2)


def difference_interval(a: Interval, b: Interval) -> Interval:
    """a - b of two independent estimates, each with its interval, by MOVER (Zou and Donner 2008)."""
    (ma, la, ua), (mb, lb, ub) = a, b
    d = ma - mb
    return d, d - math.sqrt((ma - la) ** 2 + (ub - mb) ** 2), d + math.sqrt((ua - ma) ** 2 + (mb - lb) ** 2)


def run_point(points: Sequence[dict[str, float]], until: float) -> dict[str, Any] | None:
    """A run's last validation at or before episode ``until``, with its success counts (rates times episodes,
    rounded: validation.csv keeps 4 decimals, exact below 10,000 episodes); None when it has none."""
    kept = [p for p in points if p["episode"] <= until]
    if not kept:
        return None
    p = kept[-1]
    n_t, n_v = int(p["train_episodes"]), int(p["episodes"])
    return {"episode": int(p["episode"]), "train_sr": p["train_sr"], "train_episodes": n_t,
            "train_successes": int(round(p["train_sr"] * n_t)), "val_sr": p["sr"], "val_episodes": n_v,
            "val_successes": int(round(p["sr"] * n_v)), "gap": p["train_sr"] - p["sr"]}


def pooled_gap(runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The gap of runs' points (:func:`run_point`) pooled: SRs over the summed episodes, the Newcombe interval."""
    kt, nt = sum(r["train_successes"] for r in runs), sum(r["train_episodes"] for r in runs)
    kv, nv = sum(r["val_successes"] for r in runs), sum(r["val_episodes"] for r in runs)
    gap, lo, hi = newcombe_interval(kt, nt, kv, nv)
    gaps = [r["gap"] for r in runs]
    return {"train_sr": kt / nt, "val_sr": kv / nv, "train_episodes": nt, "val_episodes": nv, "gap": gap,
            "gap_ci95": [lo, hi], "gap_min": min(gaps), "gap_max": max(gaps), "method": METHOD}


def model_convergence(kind: str, runs: Sequence[tuple[str, str, Sequence[dict[str, float]]]]) -> dict[str, Any] | None:
    """The ``convergence`` entry of one model kind from its runs ``(label, run ref, convergence points)``;
    None when none of them has a point."""
    runs = [r for r in runs if r[2]]
    if not runs:
        return None
    until = min(pts[-1]["episode"] for _, _, pts in runs)
    chosen = [{"label": label, "run": ref, **point} for label, ref, pts in runs
              if (point := run_point(pts, until)) is not None]
    return {"model": kind, "runs": chosen, "episode": int(until), **pooled_gap(chosen),
            "paper": paper.CONVERGENCE.get(kind, "—")}


def _group(models: Sequence[Any]) -> dict[str, list[Any]]:
    """Trained models by kind (variant key), in the order given."""
    out: dict[str, list[Any]] = {}
    for m in models:
        if m.run is not None:
            out.setdefault(variant_key(m.model_name, m.config if isinstance(m.config, dict) else None), []).append(m)
    return out


def convergence_section(models: Sequence[Any], figs: Path, figures: dict[str, str]
                        ) -> tuple[list[Block], dict[str, Any]]:
    """The report's "Convergence" section and ``results.json``'s ``convergence`` ({kind: entry}); draws
    ``figs/convergence.png`` (and names it in ``figures``) when a run has the training-floorplan columns."""
    entries: dict[str, Any] = {}
    curves: dict[str, list[dict[str, Any]]] = {}
    for kind, ms in _group(models).items():
        entry = model_convergence(kind, [(m.label, m.run.ref, convergence_points(Path(m.run.path))) for m in ms])
        if entry is None:
            continue
        entries[kind] = entry
        with_points = {r["label"] for r in entry["runs"]}
        curves[kind] = [c for m in ms if m.label in with_points and (c := read_run_curves(Path(m.run.path)))]
    blocks: list[Block] = [("h2", "Convergence: SR on training floorplans against validation floorplans")]
    if not entries:
        return blocks + [("p", HOW_TO)], entries
    from kgtool.evaluate.plots import plot_convergence  # lazy: matplotlib, only when there is a figure

    plot_convergence(curves, figs / "convergence.png")
    figures["convergence"] = "figures/convergence.png"
    rows = []
    for kind, e in entries.items():
        lo, hi = e["gap_ci95"]
        spread = (f"{100 * e['gap_min']:+.1f} to {100 * e['gap_max']:+.1f}" if len(e["runs"]) > 1 else "—")
        rows.append([kind, len(e["runs"]), f"{e['episode']:,}", f"{100 * e['train_sr']:.1f} ({e['train_episodes']})",
                     f"{100 * e['val_sr']:.1f} ({e['val_episodes']})",
                     f"{100 * e['gap']:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}]", spread, e["paper"]])
    headers = ["Model", "runs", "at episode", "SR training floorplans (episodes)",
               "SR validation floorplans (episodes)", "gap, pp [95 %]", "gap over seeds, pp", "paper"]
    return blocks + [
        ("table", headers, rows),
        ("p", "Each run is taken at the last common validation (its last one at or before the episode shown: "
              "the earliest of the runs' final validations); the SRs pool the runs' episodes. The gap is "
              "training minus validation SR with a " + METHOD + "; a large gap is a model that learns its "
              "training floorplans rather than what carries to new ones. The validation floorplans (17-20 of "
              "each room) stand in for the paper's test floorplans, which training never sees either."),
        ("img", figures["convergence"], "SR on training floorplans (dashed) and validation floorplans (solid) "
                                        "against training episodes and CPU-seconds; bands: min-max over seeds"),
    ], entries
