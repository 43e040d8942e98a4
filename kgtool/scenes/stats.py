"""Realism statistics of a scene set, per room type (``kgtool scenes stats``).

For each room type: how many floorplans, reachable cells per floorplan (median, min, max), object types per
floorplan, how often each of the room's targets and parents appears, and for every (target, parent) pair the
distance from each target instance to the nearest parent instance (centre to centre, metres; median and the
share within 1 m, the radius the paper's partial reward matrix counts), and the target visibility: per target,
the share of a floorplan's states from which some instance of it is visible (the set's default SimConfig),
averaged over the floorplans that have it, and per room the mean of those over its targets.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from kgtool.vocab import DEFAULT_ROOMS, RoomType


def _summ(values: list[float]) -> dict[str, float | int | None]:
    if not values:
        return {"n": 0, "median": None, "min": None, "max": None}
    a = np.asarray(values, dtype=float)
    return {"n": int(a.size), "median": float(np.median(a)), "min": float(a.min()), "max": float(a.max())}


def target_visibility(scene_set, room: RoomType) -> dict[str, Any]:
    """Per target of ``room``: the share of states from which it is visible, over the set's floorplans of that
    room type that have it (``n`` floorplans; ``mean``, ``min``, ``max``); and ``mean``, the mean of the
    per-target means over the targets present (None when none is)."""
    per: dict[str, list[float]] = {}
    for fp in scene_set.floorplans(room.name):
        scene = scene_set.scenes[fp]
        present = [t for t in room.targets if scene.objects_of_type(t)]
        if present:
            world = scene_set.world(fp)
            for t in present:
                per.setdefault(t, []).append(float(world.goal_mask(t).mean()))
    targets = {t: {"n": len(per[t]), "mean": float(np.mean(per[t])), "min": min(per[t]), "max": max(per[t])}
               for t in room.targets if t in per}
    means = [e["mean"] for e in targets.values()]
    return {"mean": float(np.mean(means)) if means else None, "targets": targets}


def scene_set_stats(scene_set, rooms: dict[str, RoomType] | None = None, visibility: bool = True) -> dict[str, Any]:
    """Statistics of a :class:`kgtool.scenes.store.SceneSet` (or anything with ``.scenes``; the target
    visibility, which needs ``floorplans`` and ``world``, only with ``visibility``)."""
    rooms = rooms or DEFAULT_ROOMS
    out: dict[str, Any] = {"n_scenes": len(scene_set.scenes), "rooms": {}}
    for room in rooms.values():
        scenes = [s for s in scene_set.scenes.values() if s.room_type == room.name]
        if not scenes:
            continue
        presence = {t: sum(1 for s in scenes if s.objects_of_type(t)) for t in (*room.targets, *room.parents)}
        pairs: dict[str, dict[str, Any]] = {}
        for t in room.targets:
            for p in room.parents:
                d: list[float] = []
                for s in scenes:
                    tc, pc = s.centers(t), s.centers(p)
                    if len(tc) and len(pc):
                        dist = np.sqrt(((tc[:, None, :] - pc[None, :, :]) ** 2).sum(-1)).min(axis=1)
                        d.extend(dist.tolist())
                pair = _summ(d)
                pair["within_1m"] = float(np.mean(np.asarray(d) <= 1.0)) if d else None
                pairs[f"{t}|{p}"] = pair
        entry: dict[str, Any] = {
            "floorplans": len(scenes),
            "reachable_cells": _summ([len(s.reachable) for s in scenes]),
            "types_per_scene": _summ([len(s.types) for s in scenes]),
            "objects_per_scene": _summ([len(s.objects) for s in scenes]),
            "presence": presence,
            "target_parent_distance": pairs,
        }
        if visibility:
            entry["target_visibility"] = target_visibility(scene_set, room)
        out["rooms"][room.name] = entry
    return out


def _fmt(entry: dict[str, Any] | None, digits: int = 0) -> str:
    if not entry or not entry.get("n"):
        return "-"
    f = f"{{:.{digits}f}}"
    return f"{f.format(entry['median'])} ({f.format(entry['min'])}-{f.format(entry['max'])})"


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.1f}"


def format_stats_table(named: dict[str, dict[str, Any]], rooms: dict[str, RoomType] | None = None,
                       distances: bool = True) -> str:
    """Side-by-side Markdown tables of several sets' statistics (``{set name: scene_set_stats(...)}``)."""
    rooms = rooms or DEFAULT_ROOMS
    names = list(named)
    lines = ["| room | measure | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    for room in rooms.values():
        per = [named[n]["rooms"].get(room.name) for n in names]
        if not any(per):
            continue
        lines.append(f"| {room.name} | floorplans | "
                     + " | ".join(str(p["floorplans"]) if p else "-" for p in per) + " |")
        lines.append(f"| {room.name} | reachable cells, median (range) | "
                     + " | ".join(_fmt(p["reachable_cells"]) if p else "-" for p in per) + " |")
        lines.append(f"| {room.name} | object types per scene | "
                     + " | ".join(_fmt(p["types_per_scene"]) if p else "-" for p in per) + " |")
        for t in (*room.targets, *room.parents):
            lines.append(f"| {room.name} | floorplans with {t} | "
                         + " | ".join(str(p["presence"].get(t, 0)) if p else "-" for p in per) + " |")
        vis = [p.get("target_visibility") if p else None for p in per]
        if any(vis):
            lines.append(f"| {room.name} | states seeing a target, mean over targets (%) | "
                         + " | ".join(_pct(v["mean"]) if v else "-" for v in vis) + " |")
            for t in room.targets:
                cells = [v["targets"].get(t) if v else None for v in vis]
                lines.append(f"| {room.name} | states seeing {t} (%) | "
                             + " | ".join(_pct(c["mean"]) if c else "-" for c in cells) + " |")
    if distances:
        lines += ["", "Distance from each target instance to the nearest parent instance (m): median (share <= 1 m)",
                  ""]
        lines += ["| room | target -> parent | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
        for room in rooms.values():
            per = [named[n]["rooms"].get(room.name) for n in names]
            if not any(per):
                continue
            for t in room.targets:
                for p in room.parents:
                    dist_cells = []
                    for st in per:
                        e = st["target_parent_distance"].get(f"{t}|{p}") if st else None
                        dist_cells.append("-" if not e or not e["n"] else f"{e['median']:.2f} ({e['within_1m']:.0%})")
                    lines.append(f"| {room.name} | {t} -> {p} | " + " | ".join(dist_cells) + " |")
    return "\n".join(lines)
