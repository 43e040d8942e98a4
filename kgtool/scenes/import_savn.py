"""The SAVN / MJOLNIR offline-data importer: one folder per scene with ``graph.json``, ``grid.json`` and
``visible_object_map.json`` (and, when present, its ``resnet18_featuremap.hdf5``)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Callable, cast

import numpy as np

from kgtool.errors import KgtoolError
from kgtool.jsonio import read_json
from kgtool.scenes.import_common import AGENT_Y, checked_scene, finite, json_object, room_name, size_of
from kgtool.scenes.model import Scene, SceneObject, make_object_id, parse_object_id
from kgtool.scenes.objects_bb import key_kind, read_boxes
from kgtool.scenes.sizes import DEFAULT_SIZES
from kgtool.scenes.typemap import TypeMapper
from kgtool.sim.world import parse_state_key
from kgtool.vocab import DEFAULT_ROOMS, floorplan_id, floorplan_number

SAVN_REQUIRED = ("graph.json", "grid.json", "visible_object_map.json")


def savn_scene_folders(path: Path) -> list[Path]:
    """The per-scene folders of a SAVN offline data folder (or the folder itself when it is one scene)."""
    path = Path(path)
    if not path.is_dir():
        raise KgtoolError(f"{path}: folder not found")
    if (path / "thor_v1_offline_data").is_dir():  # MJOLNIR's data/ folder
        path = path / "thor_v1_offline_data"
    if (path / "graph.json").exists() or (path / "grid.json").exists():
        return [path]
    subs = sorted((p for p in path.iterdir() if p.is_dir() and re.match(r"^FloorPlan\d+(_physics)?$", p.name)),
                  key=lambda p: floorplan_number(p.name))
    if not subs:
        raise KgtoolError(f"{path}: missing required files: no FloorPlan<N>/ folders with {', '.join(SAVN_REQUIRED)}")
    return subs


def import_savn(path: Path | str, mapper: TypeMapper | None = None,
                sizes: dict[str, tuple[float, float, float]] | None = None,
                floorplans: tuple[int, ...] = (), progress: Callable[[int], None] | None = None,
                warnings: list[str] | None = None) -> list[Scene]:
    """SAVN/MJOLNIR offline data: per scene ``graph.json`` (networkx node-link, node ids are state keys),
    ``grid.json`` (reachable positions ``{x, y, z}``), ``visible_object_map.json`` (objectId -> state keys),
    optionally MJOLNIR's ``objects_bb.json`` (state key -> {object type: flat boxes of its instances}, the
    release's layout, or {objectId: [x1, y1, x2, y2]}: :mod:`kgtool.scenes.objects_bb`), kgtool's
    ``metadata.json`` (exact object boxes) and ``resnet18_featuremap.hdf5`` (passed through: its path is
    recorded, the file is not read).

    The scene keeps the offline graph and visibility (``extras["offline"]``), so its World reproduces them
    exactly instead of recomputing visibility from boxes.
    """
    mapper = mapper or TypeMapper()
    sizes = sizes or DEFAULT_SIZES
    warnings = warnings if warnings is not None else []
    scenes = []
    for folder in savn_scene_folders(Path(path)):
        scene = _scene_folder(folder, mapper, sizes, floorplans, warnings)
        if scene is None:
            continue
        scenes.append(scene)
        if progress is not None:
            progress(1)
    if not scenes:
        raise KgtoolError(f"{path}: none of the requested floorplans is in this folder")
    return scenes


def _scene_folder(folder: Path, mapper: TypeMapper, sizes: dict[str, tuple[float, float, float]],
                  floorplans: tuple[int, ...], warnings: list[str]) -> Scene | None:
    """One scene folder as a Scene (None when its floorplan is not among ``floorplans``); its files are read
    and checked in a fixed order, so the first bad one is the one reported."""
    missing = [f for f in SAVN_REQUIRED if not (folder / f).is_file()]
    if missing:
        raise KgtoolError(f"{folder}: missing required file{'s' if len(missing) > 1 else ''} {', '.join(missing)}")
    meta = json_object(read_json(folder / "metadata.json"), f"{folder / 'metadata.json'}") \
        if (folder / "metadata.json").is_file() else {}
    fp_text = meta.get("floorplan", folder.name)
    try:
        fp = floorplan_number(fp_text if isinstance(fp_text, int) else str(fp_text))
    except KgtoolError:
        raise KgtoolError(f"{folder}: cannot tell the floorplan from the folder name "
                          "(expected FloorPlan<N>)") from None
    if floorplans and fp not in floorplans:
        return None
    room = meta.get("room_type")
    if not isinstance(room, str) or room not in DEFAULT_ROOMS:
        room = room_name(fp)
    nodes, edges = _read_graph(folder / "graph.json")
    grid_path = folder / "grid.json"
    reach, ys = _read_grid(grid_path)
    vpath, bpath = folder / "visible_object_map.json", folder / "objects_bb.json"
    vis, boxes = _read_visibility(vpath, bpath)
    objects, id_map, source_type = _objects(folder, meta, vis, boxes, bpath, mapper, sizes, room)
    visible = _visible(vpath, vis, id_map, nodes)
    box_map = None
    if boxes is not None:  # either layout: kgtool's {objectId: box} or the release's {type: flat boxes}
        box_map = read_boxes(bpath, boxes, id_map, source_type, vis, warnings)
    extras: dict[str, Any] = {
        "offline": {"visible": visible, "boxes": box_map, "edges": edges, "nodes": nodes},
        "floor_y": finite((meta.get("floor_y", round(float(np.median(ys)) - AGENT_Y, 4) if ys else 0.0),),
                           f"{folder / 'metadata.json'}: floor_y")[0],
    }
    for k in ("room_bounds", "occluders", "wall_height"):
        if k in meta:
            extras[k] = meta[k]
    feats = folder / "resnet18_featuremap.hdf5"
    if feats.is_file():
        extras["savn_features"] = str(feats.resolve())
    g = finite((meta.get("grid_size", 0.25),), f"{folder / 'metadata.json'}: grid_size")[0]  # a scrape's
    if not 0.01 <= g <= 10:  # own --grid-size records its lattice
        raise KgtoolError(f"{folder / 'metadata.json'}: grid_size {g} is not a lattice step in metres")
    reach = _with_graph_positions(reach, nodes, g, fp, warnings)
    return checked_scene(fp, room, reach, objects, "savn", grid_path, extras, g)


def _read_graph(gpath: Path) -> tuple[list[str], list[list]]:
    """graph.json's node ids (state keys) and its links as [source, target, action]."""
    graph = read_json(gpath)
    if not isinstance(graph, dict) or not isinstance(graph.get("nodes"), list):
        raise KgtoolError(f"{gpath}: not a networkx node-link graph (no list of \"nodes\")")
    links = graph.get("links", graph.get("edges", []))
    if not isinstance(links, list):
        raise KgtoolError(f"{gpath}: \"links\" is not a list")
    nodes = []
    for i, n in enumerate(graph["nodes"]):
        key = n.get("id") if isinstance(n, dict) else n
        try:
            parse_state_key(str(key))
        except KgtoolError:
            raise KgtoolError(f"{gpath}: node {i} id {key!r} is not a state key (x|z|rotation|horizon)") from None
        nodes.append(str(key))
    edges = []
    for i, e in enumerate(links):
        try:
            edges.append([str(e["source"]), str(e["target"]), e.get("action")])
        except (TypeError, KeyError):
            raise KgtoolError(f"{gpath}: link {i} has no source/target") from None
    return nodes, edges


def _read_grid(grid_path: Path) -> tuple[np.ndarray, list[float]]:
    """grid.json's reachable (x, z) positions as an n x 2 array, and the y of those that give one."""
    grid = read_json(grid_path)
    if not isinstance(grid, list):
        raise KgtoolError(f"{grid_path}: expected a list of positions {{x, y, z}}")
    pts, ys = [], []
    for i, p in enumerate(grid):
        if not isinstance(p, dict):
            raise KgtoolError(f"{grid_path}: position {i} is not an object {{x, y, z}}")
        x, z = finite((p.get("x"), p.get("z")), f"{grid_path}: position {i}")
        pts.append((x, z))
        if p.get("y") is not None:
            ys.append(finite((p["y"],), f"{grid_path}: position {i}")[0])
    return np.array(pts, dtype=np.float64).reshape(-1, 2), ys


def _read_visibility(vpath: Path, bpath: Path) -> tuple[dict, dict | None]:
    """visible_object_map.json, and objects_bb.json when the folder has one (None otherwise)."""
    vis = read_json(vpath)
    if not isinstance(vis, dict):
        raise KgtoolError(f"{vpath}: expected an object {{objectId: [state keys]}}")
    boxes = None
    if bpath.is_file():
        boxes = read_json(bpath)
        if not isinstance(boxes, dict):
            raise KgtoolError(f"{bpath}: expected an object "
                              "{state key: {object type or objectId: [x1, y1, x2, y2, ...]}}")
    return vis, boxes


def _objects(folder: Path, meta: dict, vis: dict, boxes: dict | None, bpath: Path, mapper: TypeMapper,
             sizes: dict[str, tuple[float, float, float]],
             room: str) -> tuple[list[SceneObject], dict[str, str], dict[str, str]]:
    """The scene's objects from every object id the files name (metadata.json's exact boxes where it has them,
    else the type's default size), with the source id -> scene id map and each source id's type."""
    vpath = folder / "visible_object_map.json"
    objects: list[SceneObject] = []
    id_map: dict[str, str] = {}  # source objectId -> scene objectId
    known = {}
    listed = meta.get("objects")
    for i, o in enumerate(listed if isinstance(listed, list) else []):
        if not isinstance(o, dict) or not isinstance(o.get("objectId"), str):
            raise KgtoolError(f"{folder / 'metadata.json'}: objects[{i}] is not an object with an objectId")
        known[o["objectId"]] = o
    # metadata order first (a kgtool export: the original object order), then any other ids
    all_ids = list(known) + list(vis) + [oid for per in (boxes or {}).values() if isinstance(per, dict)
                                         for oid in per
                                         if key_kind(str(oid)) == "objectId"]  # the release's type keys are no ids
    source_type: dict[str, str] = {}
    for oid in dict.fromkeys(all_ids):
        in_boxes = any(isinstance(per, dict) and oid in per for per in (boxes or {}).values())
        src = vpath if oid in vis else (bpath if in_boxes else folder / "metadata.json")
        try:
            src_type, center = parse_object_id(oid)
        except KgtoolError as exc:
            where = next((f"state {k}: " for k, per in (boxes or {}).items()
                          if isinstance(per, dict) and oid in per), "") if src == bpath else ""
            raise KgtoolError(f"{src}: {where}{exc}") from None
        if oid in known:
            rec = known[oid]
            otype = rec.get("objectType", src_type)
            if not isinstance(otype, str):
                raise KgtoolError(f"{folder / 'metadata.json'}: {oid}: objectType is not a string")
            t = mapper(otype, room)
            if t is None:
                continue
            center = cast("tuple[float, float, float]",  # finite checks the 3 values
                          finite(rec.get("center"), f"{folder / 'metadata.json'}: {oid} center", 3))
            size = finite(rec.get("size"), f"{folder / 'metadata.json'}: {oid} size", 3)
        else:
            t = mapper(src_type, room)
            if t is None:
                continue
            size = size_of(t, sizes)
        objects.append(SceneObject(oid if t == src_type else make_object_id(t, center), t, center, size))  # type: ignore[arg-type]
        id_map[oid] = objects[-1].object_id
        source_type[oid] = otype if oid in known else src_type
    return objects, id_map, source_type


def _visible(vpath: Path, vis: dict, id_map: dict[str, str], nodes: list[str]) -> dict[str, list[str]]:
    """Scene objectId -> the state keys it is visible from, for the objects kept; every key is checked."""
    node_set = set(nodes)
    visible = {}
    for oid, keys in vis.items():
        if oid not in id_map:
            continue
        if not isinstance(keys, list):
            raise KgtoolError(f"{vpath}: {oid}: expected a list of state keys")
        for k in keys:
            if str(k) not in node_set:
                try:
                    parse_state_key(str(k))
                except KgtoolError:
                    raise KgtoolError(f"{vpath}: {oid}: {k!r} is not a state key") from None
        visible[id_map[oid]] = [str(k) for k in keys]
    return visible


def _with_graph_positions(reach: np.ndarray, nodes: list[str], g: float, fp: int,
                          warnings: list[str]) -> np.ndarray:
    """The grid's positions plus those of graph nodes that grid.json lacks (with a warning)."""
    cells = {(round(x / g), round(z / g)) for x, z in reach.tolist()}
    extra_cells = set()
    for key in nodes:
        x, z, _, _ = parse_state_key(key)
        c = (round(x / g), round(z / g))
        if c not in cells:
            extra_cells.add(c)
    if extra_cells:
        warnings.append(f"{floorplan_id(fp)}: {len(extra_cells)} graph positions not in grid.json were added")
        reach = np.concatenate([reach, np.array(sorted(extra_cells), dtype=float) * g])
    return reach
