"""The report's figures: learning curves, convergence (training against validation floorplans), SR/SPL bars
per room and model, top-down trajectory maps (matplotlib through :func:`kgtool.figures.pyplot`, imported on
first use)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from kgtool.evaluate.blocks import room_title
from kgtool.evaluate.metrics import Metric, Summary
from kgtool.figures import pyplot
from kgtool.vocab import floorplan_id


def plot_learning_curves(curves: dict[str, dict[str, tuple[list[float], list[float]]]], path: Path) -> Path:
    """Validation SR (solid, markers) and training SR (dashed moving mean) against training episodes."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=110)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (label, parts) in enumerate(curves.items()):
        c = colors[k % len(colors)]
        if "val" in parts:
            ax.plot(*parts["val"], "o-", markersize=3, color=c, label=f"{label} (validation)")
        if "train" in parts:
            ax.plot(*parts["train"], "--", color=c, alpha=0.6, linewidth=1, label=f"{label} (training, moving mean)")
    ax.set_xlabel("training episodes")
    ax.set_ylabel("SR (%)")
    ax.set_title("Learning curves (cf. the paper's Figure 3)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def seed_band(series: Sequence[tuple[Sequence[float], Sequence[float]]]
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Runs' curves (x, y) on one grid: the x values of every run within the range all of them cover, each
    run interpolated there; ``(x, mean, min, max)`` over the runs; None when they share no range."""
    runs = [(np.asarray(x, float), np.asarray(y, float)) for x, y in series if len(x)]
    if not runs:
        return None
    lo, hi = max(x[0] for x, _ in runs), min(x[-1] for x, _ in runs)
    grid = np.unique(np.concatenate([x[(x >= lo) & (x <= hi)] for x, _ in runs]))
    if not grid.size:
        return None
    ys = np.vstack([np.interp(grid, x, y) for x, y in runs])
    return grid, ys.mean(axis=0), ys.min(axis=0), ys.max(axis=0)


def plot_convergence(curves: dict[str, list[dict[str, tuple[list[float], list[float]]]]], path: Path) -> Path:
    """Per model kind, SR on training floorplans (dashed) and on validation floorplans (solid) against training
    episodes (left) and CPU-seconds (right); ``curves``: {kind: its runs' :func:`kgtool.train.curve.read_run_curves`}.
    Several runs (seeds) of a kind: their mean line in a band from their minimum to their maximum. One legend
    under both panels (a colour per model, a line style per floorplan set), so it never hides a curve."""
    from matplotlib.lines import Line2D  # lazy: matplotlib, loaded only to draw (as pyplot)

    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.6), dpi=110)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    handles: dict[str, Line2D] = {}
    for ax, suffix, xlabel in zip(axes, ("", "_cpu"), ("training episodes", "CPU-seconds (training and validation)")):
        drawn = False
        for k, (kind, runs) in enumerate(curves.items()):
            color = colors[k % len(colors)]
            for key, style in (("train_floorplans", "--"), ("val", "-")):
                series = [r[key + suffix] for r in runs if key + suffix in r]
                band = seed_band(series)
                if band is None:
                    continue
                x, mean, low, high = band
                ax.plot(x, mean, style, marker="o", markersize=2.5, color=color)
                if len(series) > 1:
                    ax.fill_between(x, low, high, color=color, alpha=0.15, linewidth=0)
                if kind not in handles:
                    seeds = f" ({len(runs)} runs: mean, min-max band)" if len(runs) > 1 else ""
                    handles[kind] = Line2D([], [], color=color, marker="o", markersize=3, label=kind + seeds)
                drawn = True
        if not drawn:
            ax.text(0.5, 0.5, "no CPU-seconds recorded (Ray backend)" if suffix else "no curves", ha="center",
                    va="center", transform=ax.transAxes, fontsize=8)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("SR (%)")
        ax.grid(alpha=0.3)
    fig.suptitle("Convergence: SR on training and on validation floorplans (bands: min-max over seeds)", fontsize=10)
    if handles:
        styles = [Line2D([], [], color="black", linestyle="--", label="training floorplans"),
                  Line2D([], [], color="black", linestyle="-", label="validation floorplans")]
        items = [*handles.values(), *styles]
        ncol = min(4, len(items))
        fig.legend(handles=items, loc="lower center", ncol=ncol, fontsize=7, frameon=False)
        rows = -(-len(items) // ncol)
        fig.tight_layout(rect=(0.0, 0.05 * rows + 0.02, 1.0, 1.0))
    else:
        fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_room_bars(agg: dict[str, Any], rooms: Sequence[str], path: Path) -> Path:
    """SR and SPL (L>=1) per room type and model, with the 95 % intervals as error bars."""
    plt = pyplot()
    models = list(agg)
    groups = list(rooms) + ["overall"]
    width = min(14.0, max(7.0, 2.0 + 0.6 * len(groups) * max(1, len(models))))
    fig, axes = plt.subplots(1, 2, figsize=(width, 3.8), dpi=110)
    width = 0.8 / max(1, len(models))
    x = np.arange(len(groups))
    for ax, metric in zip(axes, ("sr", "spl")):
        for k, model in enumerate(models):
            vals, lo, hi = [], [], []
            for g in groups:
                s: Summary = agg[model]["overall"][1] if g == "overall" else agg[model]["rooms"][g][1]
                m: Metric = getattr(s, metric)
                v = 0.0 if math.isnan(m.value) else 100 * m.value
                vals.append(v)
                lo.append(0.0 if math.isnan(m.ci_low) else v - 100 * m.ci_low)
                hi.append(0.0 if math.isnan(m.ci_high) else 100 * m.ci_high - v)
            ax.bar(x + (k - (len(models) - 1) / 2) * width, vals, width, yerr=[lo, hi], capsize=2, label=model)
        ax.set_xticks(x)
        ax.set_xticklabels([room_title(g) for g in groups], fontsize=8)
        ax.set_ylabel(f"{metric.upper()} (%)")
        ax.set_title(f"{metric.upper()}, L>=1, 95 % bootstrap intervals", fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_trajectories(picked: Sequence[tuple[Any, Any]], scene_set, parents: dict[str, Sequence[str]],
                      path: Path, title: str) -> Path:
    """Top-down maps: reachable grid, the agent's path (start o, end x), target instances (*), the room's
    parents (squares; filled = seen during the episode)."""
    plt = pyplot()
    n = len(picked)
    cols = min(3, n)
    rows_n = math.ceil(n / cols)
    fig, axes = plt.subplots(rows_n, cols, figsize=(4.2 * cols, 4.2 * rows_n), dpi=100, squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    for ax, (trace, world) in zip(axes.ravel(), picked):
        r = trace.result
        scene = scene_set.scenes[r.floorplan]
        ax.scatter(scene.reachable[:, 0], scene.reachable[:, 1], s=6, marker="s", color="#dddddd", zorder=1)
        room_parents = set(parents.get(r.room, ()))
        seen = set(r.parents_seen)
        labelled: set[str] = set()
        for o in scene.objects:
            x, _, z = o.center
            if o.type == r.target:
                ax.scatter([x], [z], s=160, marker="*", color="crimson", edgecolor="black", zorder=4)
            elif o.type in room_parents:
                filled = o.type in seen
                ax.scatter([x], [z], s=50, marker="s", zorder=3, edgecolor="tab:blue",
                           facecolor="tab:blue" if filled else "none")
                if o.type not in labelled:  # one label per type (burners, drawers come in rows)
                    labelled.add(o.type)
                    ax.annotate(o.type, (x, z), fontsize=6, color="tab:blue", xytext=(3, 3),
                                textcoords="offset points")
        pts = np.array([[world.pose(s)[0], world.pose(s)[2]] for s in trace.states])
        ax.plot(pts[:, 0], pts[:, 1], "-", color="tab:orange", linewidth=1.5, zorder=2)
        ax.scatter(pts[:1, 0], pts[:1, 1], s=50, marker="o", color="green", zorder=5)
        ax.scatter(pts[-1:, 0], pts[-1:, 1], s=60, marker="x", color="black", zorder=5)
        _, _, _, rot, _ = world.pose(trace.states[-1])
        ax.arrow(pts[-1, 0], pts[-1, 1], 0.2 * math.sin(math.radians(rot)), 0.2 * math.cos(math.radians(rot)),
                 head_width=0.08, color="black", zorder=5)
        verdict = "success" if r.success else f"failure ({r.ended_by})"
        ax.set_title(f"{floorplan_id(r.floorplan)}, {r.target}: {verdict}\n"
                     f"length {r.length}, optimal {r.optimal_length}", fontsize=8)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=6)
        ax.set_xlabel("x (m)", fontsize=7)
        ax.set_ylabel("z (m)", fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def pick_trajectories(traces: Sequence[Any], label: str, k: int) -> list[Any]:
    """Up to ``k`` successes and ``k`` failures of one model, spread over rooms, deterministic."""
    own = [t for t in traces if t.result.model == label]
    chosen: list[Any] = []
    for want in (True, False):
        pool = sorted((t for t in own if t.result.success == want), key=lambda t: t.result.episode_id)
        by_room: dict[str, list[Any]] = {}
        for t in pool:
            by_room.setdefault(t.result.room, []).append(t)
        picked: list[Any] = []
        while len(picked) < k and any(by_room.values()):
            for room in list(by_room):
                if by_room[room] and len(picked) < k:
                    picked.append(by_room[room].pop(0))
        chosen += picked
    return chosen
