"""Recording one floorplan from an AI2-THOR controller into SAVN/MJOLNIR's offline layout.

The recipe AI2-THOR's maintainers give for offline navigation data: ``GetReachablePositions``, then
``TeleportFull`` to every reachable position x rotation x horizon, recording ``event.metadata`` (objects with
``visible``, ``objectId``, ``axisAlignedBoundingBox``), the instance boxes and the frame. The state graph
is the one SAVN's ``ExhaustiveBFSController`` builds: from each state, the state each action would reach
(``MoveAhead`` one cell along the heading, the diagonal cell at 45-degree headings; rotations wrap; the
horizon stays within the recorded ones) when that state was recorded.

Files written into the floorplan's folder (see ``docs/scenes.md``): ``grid.json``, ``graph.json``,
``visible_object_map.json``, ``objects_bb.json``, ``metadata.json`` (kgtool's: objects with their boxes,
the scrape settings), ``state_metadata.json`` (SAVN's raw ``{state key: event.metadata}``, optional) and
``images.hdf5`` (one ``(H, W, 3)`` uint8 dataset per state key, optional).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from kgtool.errors import KgtoolError
from kgtool.jsonio import jsonable
from kgtool.sim.scene import AGENT_Y
from kgtool.sim.world import format_state_key
from kgtool.vocab import floorplan_id

MOVES = ("MoveAhead", "RotateLeft", "RotateRight", "LookUp", "LookDown")


class ControllerFailure(Exception):
    """The controller raised while recording a floorplan (wraps the original error, names the state)."""

    def __init__(self, floorplan: int, where: str, error: BaseException):
        super().__init__(f"{where}: {type(error).__name__}: "
                         f"{str(error).strip().splitlines()[0] if str(error).strip() else ''}")
        self.floorplan, self.where, self.error = floorplan, where, error


def next_state(x: float, z: float, rotation: int, horizon: int, action: str, grid: float, rotation_step: int,
               horizons: tuple[int, ...]) -> tuple[float, float, int, int] | None:
    """The pose ``action`` leads to on the lattice (None when it cannot change the pose)."""
    if action == "MoveAhead":
        rad = math.radians(rotation)
        return x + round(math.sin(rad)) * grid, z + round(math.cos(rad)) * grid, rotation, horizon
    if action == "RotateRight":
        return x, z, (rotation + rotation_step) % 360, horizon
    if action == "RotateLeft":
        return x, z, (rotation - rotation_step) % 360, horizon
    i = horizons.index(horizon)
    if action == "LookUp":
        return (x, z, rotation, horizons[i - 1]) if i > 0 else None
    if action == "LookDown":
        return (x, z, rotation, horizons[i + 1]) if i + 1 < len(horizons) else None
    raise ValueError(action)


def _call(controller, floorplan: int, where: str, **kwargs):
    try:
        return controller.step(**kwargs)
    except KgtoolError:
        raise
    except Exception as exc:  # any controller failure is reported with the state it hit
        raise ControllerFailure(floorplan, where, exc) from exc


def reachable_cells(event, floorplan: int, grid: float) -> tuple[list[tuple[float, float]], float]:
    """(x, z) of ``GetReachablePositions``'s answer, on the lattice, sorted; and the agent's y."""
    meta = event.metadata
    if not meta.get("lastActionSuccess", True):
        raise KgtoolError(f"{floorplan_id(floorplan)}: GetReachablePositions failed ({meta.get('errorMessage', '')})")
    pos = meta.get("actionReturn") or meta.get("reachablePositions") or []
    if not pos:
        raise KgtoolError(f"{floorplan_id(floorplan)}: the controller returned no reachable positions")
    cells, ys = set(), []
    for p in pos:
        x, z = float(p["x"]), float(p["z"])
        i, j = round(x / grid), round(z / grid)
        if abs(x / grid - i) > 1e-3 or abs(z / grid - j) > 1e-3:
            raise KgtoolError(f"{floorplan_id(floorplan)}: reachable position ({x:g}, {z:g}) is off the {grid:g} m "
                              f"lattice; pass the controller's gridSize as --grid-size")
        cells.add((i, j))
        ys.append(float(p.get("y", AGENT_Y)))
    return [(round(i * grid, 4), round(j * grid, 4)) for i, j in sorted(cells)], float(np.median(ys))


def record_floorplan(controller, floorplan: int, folder: Path, *, grid: float, rotation_step: int,
                     horizons: tuple[int, ...], state_metadata: bool = True, images: bool = False,
                     scene_info: dict[str, Any] | None = None,
                     on_state: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Drive ``controller`` over one floorplan and write its offline folder; returns counts.

    ``controller`` must already be reset to the floorplan. Raises :class:`ControllerFailure` when the
    controller raises (the folder is then incomplete: the caller discards it).
    """
    folder.mkdir(parents=True, exist_ok=True)
    ev = _call(controller, floorplan, "GetReachablePositions", action="GetReachablePositions")
    cells, agent_y = reachable_cells(ev, floorplan, grid)
    rotations = tuple(range(0, 360, rotation_step))
    poses = [(x, z, r, h) for x, z in cells for r in rotations for h in horizons]
    rec = _Recording()
    h5 = None
    meta_out = None
    try:
        if images:
            import h5py  # lazy: h5py

            h5 = h5py.File(folder / "images.hdf5", "w")
        if state_metadata:  # streamed: one line per state, so memory stays flat on large floorplans
            meta_out = open(folder / "state_metadata.json", "w", encoding="utf-8")
            meta_out.write("{")
        for n, (x, z, r, h) in enumerate(poses):
            key = format_state_key(x, z, r, h)
            ev = _call(controller, floorplan, f"TeleportFull to {key}", action="TeleportFull", x=x, y=agent_y, z=z,
                       rotation=dict(x=0, y=r, z=0), horizon=h, standing=True)
            if not _landed(ev.metadata, x, z, r, h):
                rec.failed.append(key)
            else:
                rec.add(key, ev)
                if meta_out is not None:
                    meta_out.write(("," if len(rec.keys) > 1 else "") + "\n" + json.dumps(key) + ":"
                                   + json.dumps(jsonable(ev.metadata), separators=(",", ":")))
                if h5 is not None and getattr(ev, "frame", None) is not None:
                    h5.create_dataset(key, data=np.asarray(ev.frame, dtype=np.uint8))
            if on_state is not None:
                on_state(n + 1, len(poses))
        if meta_out is not None:
            meta_out.write("\n}\n")
    finally:
        if h5 is not None:
            h5.close()
        if meta_out is not None:
            meta_out.close()
    if not rec.keys:
        raise KgtoolError(f"{floorplan_id(floorplan)}: every TeleportFull failed; "
                          f"is gridSize {grid:g} the controller's?")
    links = _links(rec.keys, grid, rotation_step, horizons)
    _write_folder(folder, floorplan, grid, cells, agent_y, rec, links, scene_info)
    return {"states": len(rec.keys), "failed_teleports": len(rec.failed), "links": len(links), "cells": len(cells),
            "objects": len(rec.objects), "visible_objects": len(rec.visible)}


def _landed(meta: dict[str, Any], x: float, z: float, r: int, h: int) -> bool:
    """Whether a TeleportFull succeeded at the pose asked for (one that lands elsewhere, snapped or blocked, is
    not this state)."""
    agent = meta.get("agent") or {}
    ok = bool(meta.get("lastActionSuccess"))
    if ok and agent:
        p, rot = agent.get("position") or {}, (agent.get("rotation") or {}).get("y", r)
        ok = (abs(float(p.get("x", x)) - x) < 0.01 and abs(float(p.get("z", z)) - z) < 0.01
              and round(float(rot)) % 360 == r and round(float(agent.get("cameraHorizon", h))) == h)
    return ok


@dataclass
class _Recording:
    """What the recorded states saw: objects (first record of each), visibility, boxes, the states themselves
    and the teleports that failed."""

    objects: dict[str, dict[str, Any] | None] = field(default_factory=dict)
    visible: dict[str, list[str]] = field(default_factory=dict)
    boxes: dict[str, dict[str, list[float]]] = field(default_factory=dict)
    keys: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)

    def add(self, key: str, ev) -> None:
        """Record state ``key`` from its event: the objects it sees and their instance boxes."""
        self.keys.append(key)
        det = getattr(ev, "instance_detections2D", None) or {}
        row: dict[str, list[float]] = {}
        for o in ev.metadata.get("objects") or []:
            oid = o.get("objectId")
            if not isinstance(oid, str):
                continue
            if oid not in self.objects:
                self.objects[oid] = _object_info(o)  # None without a box: the importer's size table
            if o.get("visible"):
                self.visible.setdefault(oid, []).append(key)
                if oid in det:
                    row[oid] = [round(float(v), 3) for v in np.asarray(det[oid]).reshape(-1)[:4]]
        if row:
            self.boxes[key] = row


def _links(keys: list[str], grid: float, rotation_step: int, horizons: tuple[int, ...]) -> list[dict[str, str]]:
    """The state graph's links: from each recorded state, the recorded state each action leads to."""
    node_set = set(keys)
    links = []
    for key in keys:
        x, z, r, h = _parse(key)
        for action in MOVES:
            nxt = next_state(x, z, r, h, action, grid, rotation_step, horizons)
            if nxt is None:
                continue
            target = format_state_key(*nxt)
            if target != key and target in node_set:
                links.append({"source": key, "target": target, "action": action})
    return links


def _write_folder(folder: Path, floorplan: int, grid: float, cells: list[tuple[float, float]], agent_y: float,
                  rec: _Recording, links: list[dict[str, str]], scene_info: dict[str, Any] | None) -> None:
    """graph.json, grid.json, visible_object_map.json, objects_bb.json and metadata.json."""
    scene_id = floorplan_id(floorplan)
    graph = {"directed": True, "multigraph": False, "graph": {"scene": scene_id},
             "nodes": [{"id": k} for k in rec.keys], "links": links}
    _write(folder / "graph.json", graph)
    _write(folder / "grid.json", [{"x": x, "y": round(agent_y, 4), "z": z} for x, z in cells])
    _write(folder / "visible_object_map.json", {oid: rec.visible[oid] for oid in rec.objects if oid in rec.visible})
    _write(folder / "objects_bb.json", rec.boxes)
    info = {"floorplan": floorplan, "scene": scene_id, "floor_y": round(agent_y - AGENT_Y, 4), "grid_size": grid,
            "objects": [o for o in rec.objects.values() if o is not None], **(scene_info or {})}
    (folder / "metadata.json").write_text(json.dumps(info, indent=1), encoding="utf-8")


def _object_info(o: dict[str, Any]) -> dict[str, Any] | None:
    box = o.get("axisAlignedBoundingBox") or {}
    c, s = box.get("center"), box.get("size")
    if not (c and s):
        return None
    center, size = [float(c[k]) for k in "xyz"], [float(s[k]) for k in "xyz"]
    rec = {"objectId": o["objectId"], "objectType": o.get("objectType") or o["objectId"].split("|")[0],
           "center": center, "size": size}
    parents = o.get("parentReceptacles") or []
    if parents:
        rec["receptacle"] = parents[0]
    return rec


def _parse(key: str) -> tuple[float, float, int, int]:
    x, z, r, h = key.split("|")
    return float(x), float(z), int(r), int(h)


def _write(path: Path, data: Any) -> None:
    path.write_text(json.dumps(data, separators=(",", ":")), encoding="utf-8")
