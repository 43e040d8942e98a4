"""Where episodes fail: how each episode ended, per room and target, and the policy's action mix over time.

Every episode falls in exactly one outcome (:data:`OUTCOMES`):

- ``success``: Done with the target visible (or, under ``--stop sampled+env``, the environment saw it);
- ``done, target seen`` / ``done, target never seen``: Done where the target is not visible, after the target
  had (or had never) been visible at some state of the episode;
- ``step limit, target seen`` / ``step limit, target never seen``: the step limit, likewise.

"Target seen, never stopped on" is the two ``target seen`` failures; "target never seen" the two others, split
by whether the agent saw one of the room's parents (``EpisodeResult.parents_seen``). Path length against
optimal, both in nodes as SPL counts them: ``length / optimal`` over the successes, and ``first sight /
optimal`` over the episodes that saw the target, first sight being the node at which the target was first
visible (1 = the start). The action mix is the share of each of the six actions among the actions taken at
steps 1-5, 6-10, 11-20, ... (:data:`STEP_BUCKETS`) by the episodes still running.

Everything here reads the runner's :class:`~kgtool.evaluate.runner.EpisodeTrace` (result, ``actions``,
``target_seen_step``); nothing is recomputed from the worlds.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from kgtool.actions import ACTIONS
from kgtool.evaluate.metrics import END_DONE_EARLY, END_LIMIT
from kgtool.figures import pyplot

SUCCESS = "success"
DONE_SEEN = "done, target seen"
DONE_UNSEEN = "done, target never seen"
LIMIT_SEEN = "step limit, target seen"
LIMIT_UNSEEN = "step limit, target never seen"
OUTCOMES: tuple[str, ...] = (SUCCESS, DONE_SEEN, DONE_UNSEEN, LIMIT_SEEN, LIMIT_UNSEEN)
#: inclusive step ranges of the action-mix table (step 1 = the first action)
STEP_BUCKETS: tuple[tuple[int, int], ...] = ((1, 5), (6, 10), (11, 20), (21, 40), (41, 70), (71, 100), (101, 200))


def outcome(trace: Any) -> str:
    """The outcome of one episode (one of :data:`OUTCOMES`)."""
    r = trace.result
    if r.success:
        return SUCCESS
    seen = trace.target_seen_step >= 0
    if r.ended_by == END_DONE_EARLY:
        return DONE_SEEN if seen else DONE_UNSEEN
    if r.ended_by == END_LIMIT:
        return LIMIT_SEEN if seen else LIMIT_UNSEEN
    raise ValueError(f"episode {r.episode_id}: a failure that ended by {r.ended_by!r}")


def breakdown(traces: Sequence[Any]) -> dict[str, Any]:
    """Outcome shares and path ratios of a group of episodes (fractions of its ``n`` episodes)."""
    n = len(traces)
    counts = {k: 0 for k in OUTCOMES}
    unseen_parent = 0
    succ_ratio: list[float] = []
    sight_ratio: list[float] = []
    for t in traces:
        k = outcome(t)
        counts[k] += 1
        r = t.result
        if k in (DONE_UNSEEN, LIMIT_UNSEEN) and r.parents_seen:
            unseen_parent += 1
        if r.success:
            succ_ratio.append(r.length / r.optimal_length)
        if t.target_seen_step >= 0:
            sight_ratio.append((t.target_seen_step + 1) / r.optimal_length)
    share = (lambda c: c / n) if n else (lambda c: float("nan"))
    unseen = counts[DONE_UNSEEN] + counts[LIMIT_UNSEEN]
    return {
        "n": n,
        "outcomes": {k: share(v) for k, v in counts.items()},
        "success": share(counts[SUCCESS]),
        "done_not_visible": share(counts[DONE_SEEN] + counts[DONE_UNSEEN]),
        "step_limit": share(counts[LIMIT_SEEN] + counts[LIMIT_UNSEEN]),
        "seen_not_stopped": share(counts[DONE_SEEN] + counts[LIMIT_SEEN]),
        "never_seen": share(unseen),
        "never_seen_parent_seen": share(unseen_parent),
        "never_seen_no_parent": share(unseen - unseen_parent),
        "success_length_ratio": float(np.mean(succ_ratio)) if succ_ratio else None,
        "first_sight_ratio": float(np.mean(sight_ratio)) if sight_ratio else None,
    }


def action_mix(traces: Sequence[Any], buckets: Sequence[tuple[int, int]] = STEP_BUCKETS) -> dict[str, Any]:
    """Per step bucket: actions taken, episodes still running, and each action's share of those actions."""
    counts = np.zeros((len(buckets), len(ACTIONS)), dtype=np.int64)
    running = np.zeros(len(buckets), dtype=np.int64)
    for t in traces:
        a = np.asarray(t.actions, dtype=np.int64)
        for b, (lo, hi) in enumerate(buckets):
            part = a[lo - 1:hi]
            if part.size:
                running[b] += 1
                counts[b] += np.bincount(part, minlength=len(ACTIONS))
    total = counts.sum(axis=1)
    rows = []
    for b, (lo, hi) in enumerate(buckets):
        if total[b]:
            rows.append({"steps": [lo, hi], "episodes": int(running[b]), "actions": int(total[b]),
                         "shares": {name: float(counts[b, i] / total[b]) for i, name in enumerate(ACTIONS)}})
    return {"buckets": rows}


def failure_summary(traces: Sequence[Any], room_order: Sequence[str]) -> dict[str, Any]:
    """``{model: {"overall", "rooms": {room}, "targets": {room: {target}}, "action_mix"}}`` of one stop rule."""
    by_model: dict[str, list[Any]] = {}
    for t in traces:
        by_model.setdefault(t.result.model, []).append(t)
    out: dict[str, Any] = {}
    for model, own in by_model.items():
        rooms: dict[str, Any] = {}
        targets: dict[str, dict[str, Any]] = {}
        for room in room_order:
            in_room = [t for t in own if t.result.room == room]
            if not in_room:
                continue
            rooms[room] = breakdown(in_room)
            names = sorted({t.result.target for t in in_room})
            targets[room] = {x: breakdown([t for t in in_room if t.result.target == x]) for x in names}
        out[model] = {"overall": breakdown(own), "rooms": rooms, "targets": targets, "action_mix": action_mix(own)}
    return out


def write_failures_csv(path: Path, traces_by_stop: Mapping[str, Sequence[Any]]) -> None:
    """One row per (stop, model, seed, episode): outcome, first sight, parents seen, the actions taken as
    digits in :data:`kgtool.actions.ACTIONS` order (0 MoveAhead ... 5 Done)."""
    fields = ["stop", "model", "seed", "episode_id", "room", "floorplan", "target", "optimal_length", "success",
              "ended_by", "length", "outcome", "target_seen_step", "parents_seen", "actions"]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for stop, traces in traces_by_stop.items():
            for t in traces:
                r = t.result
                w.writerow({"stop": stop, "model": r.model, "seed": r.seed, "episode_id": r.episode_id,
                            "room": r.room, "floorplan": r.floorplan, "target": r.target,
                            "optimal_length": r.optimal_length, "success": r.success, "ended_by": r.ended_by,
                            "length": r.length, "outcome": outcome(t), "target_seen_step": t.target_seen_step,
                            "parents_seen": len(r.parents_seen), "actions": "".join(str(a) for a in t.actions)})


def _pct(v: float | None) -> str:
    return "—" if v is None or v != v else f"{100 * v:.1f}"


def _ratio(v: float | None) -> str:
    return "—" if v is None else f"{v:.2f}"


HEADERS = ["n", "SR", "Done, target not visible", "step limit", "target seen, never stopped on",
           "never seen, a parent seen", "never seen, no parent seen", "success: length / optimal",
           "first sight / optimal"]


def _cells(b: dict[str, Any]) -> list[Any]:
    return [b["n"], _pct(b["success"]), _pct(b["done_not_visible"]), _pct(b["step_limit"]),
            _pct(b["seen_not_stopped"]), _pct(b["never_seen_parent_seen"]), _pct(b["never_seen_no_parent"]),
            _ratio(b["success_length_ratio"]), _ratio(b["first_sight_ratio"])]


def failure_blocks(summary: dict[str, Any], stop: str, room_title, mix_figure: str | None) -> list[tuple]:
    """The report section (blocks as in :mod:`kgtool.evaluate.blocks`)."""
    blocks: list[tuple] = [("h2", f"Where episodes fail (stop: {stop})"), ("p", (
        "Percent of the episodes of each row. A failure is Done where the target is not visible, or the step "
        "limit; *target seen, never stopped on*: failures in which the target was visible at some state; "
        "*never seen*: failures in which it never was, split by whether one of the room's parents was seen. "
        "Lengths in nodes: *length / optimal* over the successes, *first sight / optimal* over the episodes "
        "that saw the target (the node at which it was first visible, 1 = the start). Per episode: "
        "`failures.csv`."))]
    rows = []
    for model, parts in summary.items():
        rows.append([model, "all", "all"] + _cells(parts["overall"]))
        for room, b in parts["rooms"].items():
            rows.append([model, room_title(room), "all"] + _cells(b))
            for target, bt in parts["targets"][room].items():
                rows.append([model, room_title(room), target] + _cells(bt))
    blocks.append(("table", ["Model", "Room", "Target"] + HEADERS, rows))
    rows = []
    for model, parts in summary.items():
        for b in parts["action_mix"]["buckets"]:
            lo, hi = b["steps"]
            rows.append([model, f"{lo}-{hi}", b["episodes"], b["actions"]]
                        + [_pct(b["shares"][a]) for a in ACTIONS])
    blocks += [("h3", "Action mix along the episode (% of the actions taken in each step range)"),
               ("table", ["Model", "steps", "episodes running", "actions"] + list(ACTIONS), rows)]
    if mix_figure:
        blocks.append(("img", mix_figure, "Share of each action per step range, per model"))
    return blocks


def plot_action_mix(summary: dict[str, Any], path: Path) -> Path:
    """Stacked bars per model: the share of each action in each step range."""
    plt = pyplot()
    models = list(summary)
    fig, axes = plt.subplots(1, len(models), figsize=(4.2 * len(models), 3.6), dpi=100, squeeze=False)
    for ax, model in zip(axes[0], models):
        buckets = summary[model]["action_mix"]["buckets"]
        x = np.arange(len(buckets))
        bottom = np.zeros(len(buckets))
        for name in ACTIONS:
            v = np.array([100 * b["shares"][name] for b in buckets])
            ax.bar(x, v, 0.8, bottom=bottom, label=name)
            bottom += v
        ax.set_xticks(x)
        ax.set_xticklabels([f"{b['steps'][0]}-{b['steps'][1]}" for b in buckets], fontsize=7)
        ax.set_xlabel("steps", fontsize=8)
        ax.set_ylabel("% of actions", fontsize=8)
        ax.set_title(model, fontsize=9)
    axes[0][-1].legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
