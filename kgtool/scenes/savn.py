"""Export of a scene set in SAVN/MJOLNIR's offline-data layout (``kgtool scenes export --format savn``).

Per floorplan, a folder ``FloorPlanN/`` with:

* ``graph.json``: the state graph in networkx node-link form (``{"directed": true, "multigraph": false,
  "graph": {}, "nodes": [{"id": "x|z|rotation|horizon"}], "links": [{"source", "target", "action"}]}``),
  one link per action that changes the state (failed moves and Done are self-loops and left out);
* ``grid.json``: the reachable positions ``[{"x", "y", "z"}]``, ``y`` the agent's height as in iTHOR;
* ``visible_object_map.json``: ``{objectId: [state keys from which it is visible]}``;
* ``objects_bb.json``: ``{state key: {objectId: [x1, y1, x2, y2]}}`` (pixels of the 300x300 image), for
  the states where something is visible; the MJOLNIR export (:mod:`kgtool.evaluate.release_export`) writes
  the released MJOLNIR's layout instead (type keys, flat box lists, every state);
* ``metadata.json`` (kgtool's addition): floorplan, room type, objects with their exact boxes, the simulator
  configuration, so that importing the export back gives identical objects;
* ``resnet18_featuremap.hdf5``: linked (or copied) unchanged when the scene came from SAVN data with one.

The whole export is one artifact (stage ``savn``), written atomically.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any, Callable

from kgtool.actions import ACTIONS
from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.scenes.objects_bb import release_boxes
from kgtool.sim.scene import AGENT_Y
from kgtool.sim.world import SimConfig, World

EXPORT_STAGE = "savn"


def write_savn_scene(world: World, folder: Path, box_layout: str = "objectId", features: bool = True) -> dict[str, Any]:
    """Write one World in the SAVN offline layout into ``folder``; returns counts.

    ``box_layout``: ``objectId`` (kgtool's ``objects_bb.json``, the states where something is visible) or
    ``release`` (the released MJOLNIR's: type keys, flat box lists, every state; :mod:`kgtool.scenes.objects_bb`).
    ``features``: pass the scene's own SAVN ``resnet18_featuremap.hdf5`` through when it has one.
    """
    if box_layout not in ("objectId", "release"):
        raise KgtoolError(f"unknown objects_bb.json layout {box_layout!r}; use objectId or release")
    folder.mkdir(parents=True, exist_ok=True)
    scene = world.scene
    states = world.states
    links = []
    for s in range(world.n_states):
        row = world.transitions[s]
        for a, t in enumerate(row.tolist()):
            if t != s:
                links.append({"source": states[s], "target": states[t], "action": ACTIONS[a]})
    graph = {"directed": True, "multigraph": False, "graph": {"scene": scene.scene_id},
             "nodes": [{"id": k} for k in states], "links": links}
    (folder / "graph.json").write_text(json.dumps(graph, separators=(",", ":")), encoding="utf-8")
    agent_y = round(float(scene.extras.get("floor_y", 0.0)) + AGENT_Y, 4)
    grid = [{"x": round(float(x), 2), "y": agent_y, "z": round(float(z), 2)} for x, z in world.cell_xz.tolist()]
    (folder / "grid.json").write_text(json.dumps(grid), encoding="utf-8")
    vis: dict[str, list[str]] = {o.object_id: [] for o in world.objects}
    boxes: dict[str, dict[str, list[float]]] = {}
    ptr, obj, box = world.visible_ptr, world.visible_obj, world.visible_box
    for s in range(world.n_states):
        a, b = int(ptr[s]), int(ptr[s + 1])
        if a == b:
            continue
        row = {}
        for j in range(a, b):
            oid = world.objects[int(obj[j])].object_id
            vis[oid].append(states[s])
            row[oid] = [round(float(v), 3) for v in box[j]]
        boxes[states[s]] = row
    vis = {k: v for k, v in vis.items() if v}
    (folder / "visible_object_map.json").write_text(json.dumps(vis, separators=(",", ":")), encoding="utf-8")
    if box_layout == "release":
        boxes = release_boxes(world)  # type: ignore[assignment]
    (folder / "objects_bb.json").write_text(json.dumps(boxes, separators=(",", ":")), encoding="utf-8")
    meta = {"floorplan": scene.floorplan, "scene": scene.scene_id, "room_type": scene.room_type,
            "source": scene.source, "floor_y": float(scene.extras.get("floor_y", 0.0)),
            "objects": [{"objectId": o.object_id, "objectType": o.type, "center": list(o.center),
                         "size": list(o.size)} for o in scene.objects],
            "sim_config": json.loads(world.config.key())}
    for k in ("room_bounds", "occluders", "wall_height"):
        if k in scene.extras:
            meta[k] = scene.extras[k]
    (folder / "metadata.json").write_text(json.dumps(meta, indent=1), encoding="utf-8")
    feats = scene.extras.get("savn_features") if features else None
    if feats and Path(feats).is_file():
        target = folder / "resnet18_featuremap.hdf5"
        try:
            os.link(feats, target)  # no copy of a multi-GB file when on the same file system
        except OSError:
            shutil.copyfile(feats, target)
    return {"states": world.n_states, "links": len(links), "visible_objects": len(vis)}


def export_savn(store: ArtifactStore, scene_set, config: SimConfig | None = None, floorplans: tuple[int, ...] = (),
                name: str | None = None, force: bool = False,
                progress: Callable[[int], None] | None = None) -> tuple[Artifact, bool]:
    """Export (part of) a scene set as SAVN offline data; returns (artifact, reused)."""
    config = config or SimConfig()
    plans = list(floorplans) or scene_set.floorplans()
    for fp in plans:
        scene_set.scene(fp)  # unknown floorplan -> one clear line, before anything is written
    src = scene_set.artifact
    name = name or (src.name if src is not None else "scenes")
    build = store.begin(EXPORT_STAGE, name, params={"floorplans": plans, "sim_config": json.loads(config.key())},
                        upstream=[src] if src is not None else [])
    if build.existing is not None and not force:
        return build.existing, True
    with build as workdir:
        counts = {}
        for fp in plans:
            w = scene_set.world(fp, config)
            counts[w.scene.scene_id] = write_savn_scene(w, workdir / w.scene.scene_id)
            if progress is not None:
                progress(1)
        build.extra["scenes"] = counts
    if build.artifact is None:
        raise KgtoolError("export failed")
    return build.artifact, False
