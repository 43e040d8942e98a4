"""Readers of real scene data: ALFRED layouts, AI2-THOR metadata dumps, SAVN/MJOLNIR offline folders.

Each returns a list of :class:`kgtool.scenes.model.Scene`. Problems with the input raise
:class:`KgtoolError` with one line naming the file and the item at fault. Types are mapped onto the
vocabulary with :class:`kgtool.scenes.typemap.TypeMapper` (what could not be mapped is counted in
``mapper.unmapped`` for the caller to report). Boxes come from the source when it has them, otherwise from
the size table :data:`kgtool.scenes.sizes.DEFAULT_SIZES` centred on the object's position.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, Callable

import numpy as np

from kgtool.errors import KgtoolError
from kgtool.jsonio import read_json, read_npy
from kgtool.scenes.model import Scene, SceneObject, make_object_id, parse_object_id
from kgtool.scenes.sizes import DEFAULT_SIZES
from kgtool.scenes.typemap import TypeMapper
from kgtool.vocab import DEFAULT_ROOMS, floorplan_number, room_of_floorplan

FORMATS = ("alfred", "thor-metadata", "savn")
AGENT_Y = 0.9009995  # iTHOR's standing agent centre above the floor
_FLOORPLAN_FILE = re.compile(r"^FloorPlan(\d+)(?:_physics)?-layout\.npy$")
_FALLBACK_SIZE = (0.3, 0.3, 0.3)


def _room_name(floorplan: int) -> str:
    try:
        return room_of_floorplan(floorplan).name
    except KgtoolError:
        raise KgtoolError(f"FloorPlan{floorplan}: unknown floorplan (not in any room type: kitchens 1-30, "
                          f"living rooms 201-230, bedrooms 301-330, bathrooms 401-430)") from None


def _size_of(t: str, sizes: dict[str, tuple[float, float, float]]) -> tuple[float, float, float]:
    return tuple(sizes.get(t, _FALLBACK_SIZE))  # type: ignore[return-value]


def _scene(floorplan: int, room: str, reachable: np.ndarray, objects: list[SceneObject], source: str,
           where: Path, extras: dict[str, Any], grid_size: float = 0.25) -> Scene:
    try:
        return Scene(floorplan, room, reachable, tuple(objects), source=source, extras=extras, grid_size=grid_size)
    except KgtoolError as exc:
        raise KgtoolError(f"{where}: {exc}") from None


def _dedupe(objects: list[SceneObject]) -> list[SceneObject]:
    seen, out = set(), []
    for o in objects:
        key = (o.type, tuple(round(c, 2) for c in o.center))
        if key in seen:
            continue
        ids = {x.object_id for x in out}
        if o.object_id in ids:
            continue
        seen.add(key)
        out.append(o)
    return out


def _finite(values, where: str, n: int | None = None) -> tuple[float, ...]:
    """``values`` as floats, all finite (and ``n`` of them when given); one error line otherwise."""
    try:
        vals = tuple(float(v) for v in values)
    except (TypeError, ValueError, OverflowError):
        raise KgtoolError(f"{where}: position is not numeric ({str(values)[:80]})") from None
    if not all(math.isfinite(v) for v in vals):
        raise KgtoolError(f"{where}: NaN or infinite position {str(values)[:80]}")
    if n is not None and len(vals) != n:
        raise KgtoolError(f"{where}: expected {n} numbers, got {len(vals)}")
    return vals


def _mapping(value: Any, where: str) -> dict:
    """A JSON object of a source file (``{}`` when absent); anything else is one error line."""
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise KgtoolError(f"{where}: expected a JSON object, got {type(value).__name__}")
    return value


# ============================================================================ ALFRED
def import_alfred(path: Path | str, mapper: TypeMapper | None = None,
                  sizes: dict[str, tuple[float, float, float]] | None = None,
                  floorplans: tuple[int, ...] = (), progress: Callable[[int], None] | None = None,
                  warnings: list[str] | None = None) -> list[Scene]:
    """ALFRED's data: ``layouts/FloorPlanN-layout.npy`` (reachable (x, z)), ``-objects.json`` (types present),
    ``-openable.json`` (receptacle objectIds -> agent pose), and ``trajectories/*.json`` whose
    ``scene.object_poses`` give pickupable objects' positions. ``path`` is the folder holding ``layouts/``
    (and ``trajectories/``) or the layouts folder itself.

    Types listed in ``-objects.json`` with no position in either file (ALFRED records none for
    non-pickupable, non-receptacle types such as Toaster or Painting) are counted in ``warnings``.
    """
    mapper = mapper or TypeMapper()
    sizes = sizes or DEFAULT_SIZES
    warnings = warnings if warnings is not None else []
    root = Path(path)
    if not root.exists():
        raise KgtoolError(f"{root}: folder not found")
    layouts = root / "layouts" if (root / "layouts").is_dir() else root
    trajectories = next((p for p in (root / "trajectories", root.parent / "trajectories") if p.is_dir()), None)
    files = sorted(layouts.glob("FloorPlan*-layout.npy"))
    if not files:
        raise KgtoolError(f"{layouts}: missing required files: no FloorPlan<N>-layout.npy (an ALFRED layouts folder)")
    poses_by_fp: dict[int, list[tuple[str, tuple[float, ...], Path, int]]] = {}
    agent_y: dict[int, float] = {}
    if trajectories is not None:
        for tf in sorted(trajectories.glob("*.json")):
            data = read_json(tf)
            scene = data.get("scene") if isinstance(data, dict) else None
            if not isinstance(scene, dict) or "object_poses" not in scene:
                raise KgtoolError(f"{tf}: not an ALFRED trajectory (no scene.object_poses)")
            fp_raw = scene.get("scene_num", scene.get("floor_plan"))
            try:
                fp = floorplan_number(fp_raw if isinstance(fp_raw, int) else str(fp_raw))
            except KgtoolError:
                raise KgtoolError(f"{tf}: scene.floor_plan {fp_raw!r} is not a floorplan id") from None
            init = _mapping(scene.get("init_action"), f"{tf}: scene.init_action")
            if "y" in init:
                agent_y[fp] = _finite((init["y"],), f"{tf}: scene.init_action.y")[0]
            if not isinstance(scene["object_poses"], list):
                raise KgtoolError(f"{tf}: scene.object_poses is not a list")
            for i, pose in enumerate(scene["object_poses"]):
                if not isinstance(pose, dict):
                    raise KgtoolError(f"{tf}: scene.object_poses[{i}] is not an object")
                name = str(pose.get("objectName", ""))
                otype = name.split("_")[0]
                if not otype or not otype[0].isalpha():
                    raise KgtoolError(f"{tf}: scene.object_poses[{i}]: objectName {name!r} does not start with a type")
                p = _mapping(pose.get("position"), f"{tf}: scene.object_poses[{i}].position")
                xyz = _finite((p.get("x"), p.get("y"), p.get("z")), f"{tf}: scene.object_poses[{i}] ({name})")
                poses_by_fp.setdefault(fp, []).append((otype, xyz, tf, i))
    else:
        warnings.append(f"{root}: no trajectories/ folder: pickupable objects have no positions")
    scenes = []
    for f in files:
        m = _FLOORPLAN_FILE.match(f.name)
        if not m:
            continue
        fp = int(m.group(1))
        if floorplans and fp not in floorplans:
            continue
        room = _room_name(fp)
        reach = read_npy(f, "reachable grid")
        if reach.ndim != 2 or reach.shape[1] != 2:
            raise KgtoolError(f"{f}: the reachable grid must be a (K, 2) array of (x, z), got shape {reach.shape}")
        objects_file = f.with_name(f"FloorPlan{fp}-objects.json")
        openable_file = f.with_name(f"FloorPlan{fp}-openable.json")
        for req in (objects_file, openable_file):
            if not req.is_file():
                raise KgtoolError(f"{layouts}: missing required file {req.name} for FloorPlan{fp}")
        present = read_json(objects_file)
        if not isinstance(present, list):
            raise KgtoolError(f"{objects_file}: expected a list of object types")
        openable = read_json(openable_file)
        if not isinstance(openable, dict):
            raise KgtoolError(f"{openable_file}: expected an object {{objectId: [x, z, rotation, horizon]}}")
        objects: list[SceneObject] = []
        positioned: set[str] = set()
        for oid in openable:
            try:
                src_type, center = parse_object_id(oid)
            except KgtoolError as exc:
                raise KgtoolError(f"{openable_file}: {exc}") from None
            parts = oid.split("|")
            kinds = [src_type] + ([parts[4]] if len(parts) > 4 and parts[4][:1].isalpha() else [])
            for j, k in enumerate(kinds):
                positioned.add(k)
                t = mapper(k, room)
                if t is not None:
                    out_id = "|".join(parts[:4]) if (j == 0 and t == src_type) else make_object_id(t, center)
                    objects.append(SceneObject(out_id, t, center, _size_of(t, sizes)))
        for otype, xyz, tf, i in poses_by_fp.get(fp, []):
            positioned.add(otype)
            t = mapper(otype, room)
            if t is None:
                continue
            size = _size_of(t, sizes)
            # ALFRED poses are the object's pivot (its bottom for most types): lift to the box centre
            center = (xyz[0], xyz[1] + size[1] / 2, xyz[2])
            objects.append(SceneObject(make_object_id(t, center), t, center, size))
        missing = sorted({str(t) for t in present} - positioned)
        if missing:
            mapped_missing = sorted({mapper.table.get(t, t) or t for t in missing})
            warnings.append(f"FloorPlan{fp}: {len(missing)} types listed without positions: {', '.join(mapped_missing)}")
        extras = {"agent_y": agent_y.get(fp, AGENT_Y), "floor_y": round(agent_y.get(fp, AGENT_Y) - AGENT_Y, 4),
                  "source_files": [f.name, objects_file.name, openable_file.name]}
        scenes.append(_scene(fp, room, reach, _dedupe(objects), "alfred", f, extras))
        if progress is not None:
            progress(1)
    if not scenes:
        raise KgtoolError(f"{layouts}: none of the requested floorplans is in this folder")
    return scenes


# ============================================================================ AI2-THOR metadata
def import_thor_metadata(path: Path | str, mapper: TypeMapper | None = None,
                         sizes: dict[str, tuple[float, float, float]] | None = None,
                         floorplan: int | None = None, layouts: Path | str | None = None,
                         warnings: list[str] | None = None) -> list[Scene]:
    """AI2-THOR ``event.metadata["objects"]`` dumps: ``{"<floorplan>": [objects...]}``, a plain list of
    objects (one scene; ``floorplan`` or a ``FloorPlanN`` file name says which), or a whole
    ``event.metadata`` object (``{"sceneName": ..., "objects": [...]}``).

    Boxes come from ``axisAlignedBoundingBox`` (``center``, ``size``) when present, else from the size table
    around ``position``. The metadata holds no reachable grid: it is taken from ``layouts`` (an ALFRED
    layouts folder with ``FloorPlanN-layout.npy``) when given, else from ``reachablePositions`` in the dump,
    else derived: lattice points on the ``Floor`` box clipped to the objects' extent, at least 0.2 m from
    every box that reaches between 5 cm and 1.8 m above the floor, largest connected part (an estimate).
    """
    mapper = mapper or TypeMapper()
    sizes = sizes or DEFAULT_SIZES
    warnings = warnings if warnings is not None else []
    path = Path(path)
    if path.is_dir():
        raise KgtoolError(f"{path}: expected a JSON file of AI2-THOR metadata, got a folder")
    data = read_json(path)
    groups: list[tuple[int, list, dict]] = []
    if isinstance(data, dict) and "objects" in data and isinstance(data["objects"], list):
        fp = floorplan if floorplan is not None else _floorplan_from(data.get("sceneName"), path)
        groups.append((fp, data["objects"], data))
    elif isinstance(data, dict):
        for key, objs in data.items():
            try:
                fp = floorplan_number(key)
            except KgtoolError:
                raise KgtoolError(f"{path}: key {key!r} is not a floorplan (expected \"6\" or \"FloorPlan6\")") from None
            if isinstance(objs, dict) and isinstance(objs.get("objects"), list):
                groups.append((fp, objs["objects"], objs))
            elif isinstance(objs, list):
                groups.append((fp, objs, {}))
            else:
                raise KgtoolError(f"{path}: floorplan {key}: expected a list of objects")
    elif isinstance(data, list):
        fp = floorplan if floorplan is not None else _floorplan_from(None, path)
        groups.append((fp, data, {}))
    else:
        raise KgtoolError(f"{path}: expected {{floorplan: [objects]}}, a list of objects or event.metadata")
    scenes = []
    for fp, objs, meta in groups:
        room = _room_name(fp)
        objects, floor_box, blocks = [], None, []
        for i, o in enumerate(objs):
            where = f"{path}: floorplan {fp}, object {i}"
            if not isinstance(o, dict):
                raise KgtoolError(f"{where}: not an object record")
            src_type = o.get("objectType")
            oid = o.get("objectId")
            if not isinstance(src_type, str) and isinstance(oid, str):
                src_type = oid.split("|")[0]
            if not isinstance(src_type, str) or not src_type:
                raise KgtoolError(f"{where}: no objectType")
            if isinstance(oid, str) and "|" in oid and src_type != "Floor":
                try:
                    parse_object_id(oid)
                except KgtoolError as exc:
                    raise KgtoolError(f"{where}: {exc}") from None
            box = _mapping(o.get("axisAlignedBoundingBox"), f"{where}: axisAlignedBoundingBox")
            if box.get("center") and box.get("size"):
                bc, bs = _mapping(box["center"], f"{where}: box center"), _mapping(box["size"], f"{where}: box size")
                c = _finite((bc.get("x"), bc.get("y"), bc.get("z")), where)
                s = _finite((bs.get("x"), bs.get("y"), bs.get("z")), where)
            else:
                p = _mapping(o.get("position"), f"{where}: position")
                c = _finite((p.get("x"), p.get("y"), p.get("z")), where)
                s = None
            if src_type == "Floor":
                if s is not None:
                    floor_box = (c, s)
                continue
            t = mapper(src_type, room)
            floor0 = floor_box[0][1] + floor_box[1][1] / 2 if floor_box is not None else 0.0
            if s is not None and c[1] - s[1] / 2 < floor0 + 1.8 and c[1] + s[1] / 2 > floor0 + 0.05:
                # anything between the ankles and the head of the agent's body blocks its footprint
                blocks.append((c[0] - s[0] / 2, c[0] + s[0] / 2, c[2] - s[2] / 2, c[2] + s[2] / 2))
            if t is None:
                continue
            size = s if s is not None else _size_of(t, sizes)
            center = c if s is not None else (c[0], c[1] + size[1] / 2, c[2])
            parents = o.get("parentReceptacles")
            parent = parents[0] if isinstance(parents, list) and parents and isinstance(parents[0], str) else None
            objects.append(SceneObject(oid if isinstance(oid, str) and t == src_type else make_object_id(t, center),
                                       t, tuple(center), tuple(size), parent))  # type: ignore[arg-type]
        extras: dict[str, Any] = {}
        if floor_box is not None:
            extras["floor_y"] = round(floor_box[0][1] + floor_box[1][1] / 2, 4)
        reach, how = None, None
        if layouts is not None:
            lf = Path(layouts) / f"FloorPlan{fp}-layout.npy"
            if not lf.is_file():
                raise KgtoolError(f"{layouts}: missing required file {lf.name} for FloorPlan{fp}")
            reach, how = read_npy(lf, "reachable grid"), f"layout {lf}"
        elif isinstance(meta.get("reachablePositions"), list):
            reach = np.array([_finite((q.get("x"), q.get("z")), f"{path}: reachablePositions")
                              for q in (_mapping(q, f"{path}: reachablePositions") for q in meta["reachablePositions"])
                              ]).reshape(-1, 2)
            how = "reachablePositions"
        else:
            reach, how = _derive_reachable(floor_box, objects, blocks), "derived from the floor and furniture boxes"
            warnings.append(f"FloorPlan{fp}: no reachable grid in the metadata; {how} ({len(reach)} cells)")
        extras["reachable_source"] = how
        scenes.append(_scene(fp, room, reach, _dedupe(objects), "thor-metadata", path, extras))
    return scenes


def _floorplan_from(scene_name, path: Path) -> int:
    for text in (scene_name, path.stem):
        if isinstance(text, str):
            m = re.search(r"FloorPlan(\d+)", text)
            if m:
                return int(m.group(1))
    raise KgtoolError(f"{path}: cannot tell which floorplan this is (no sceneName; pass --floorplan N)")


def _derive_reachable(floor_box, objects: list[SceneObject], blocks) -> np.ndarray:
    from kgtool.scenes.layout import largest_component

    g = 0.25
    if not objects and floor_box is None:
        return np.zeros((0, 2))
    ext = None
    if objects:  # furniture lines the walls: the objects' extent bounds the room better than the floor slab
        c = np.array([o.center for o in objects])
        s = np.array([o.size for o in objects])
        ext = ((c[:, 0] - s[:, 0] / 2).min(), (c[:, 0] + s[:, 0] / 2).max(),
               (c[:, 2] - s[:, 2] / 2).min(), (c[:, 2] + s[:, 2] / 2).max())
    if floor_box is not None:
        (cx, _, cz), (sx, _, sz) = floor_box
        x0, x1, z0, z1 = cx - sx / 2, cx + sx / 2, cz - sz / 2, cz + sz / 2
        if ext is not None and len(objects) >= 5:  # a handful of objects says nothing about the walls
            x0, x1, z0, z1 = max(x0, ext[0]), min(x1, ext[1]), max(z0, ext[2]), min(z1, ext[3])
    else:
        x0, x1, z0, z1 = ext  # type: ignore[misc]
    xs = np.arange(math.ceil((x0 + 0.2) / g), math.floor((x1 - 0.2) / g) + 1) * g
    zs = np.arange(math.ceil((z0 + 0.2) / g), math.floor((z1 - 0.2) / g) + 1) * g
    gx, gz = np.meshgrid(xs, zs, indexing="ij")
    ok = np.ones(gx.shape, dtype=bool)
    for xa, xb, za, zb in blocks:
        dx = np.maximum(np.maximum(xa - gx, gx - xb), 0)
        dz = np.maximum(np.maximum(za - gz, gz - zb), 0)
        ok &= np.hypot(dx, dz) >= 0.2
    return largest_component(ok, gx, gz)


# ============================================================================ SAVN offline folders
SAVN_REQUIRED = ("graph.json", "grid.json", "visible_object_map.json")


def savn_scene_folders(path: Path) -> list[Path]:
    """The per-scene folders of a SAVN offline data folder (or the folder itself when it is one scene)."""
    path = Path(path)
    if not path.is_dir():
        raise KgtoolError(f"{path}: folder not found")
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
    optionally MJOLNIR's ``objects_bb.json`` (state key -> {objectId: [x1, y1, x2, y2]}), kgtool's
    ``metadata.json`` (exact object boxes) and ``resnet18_featuremap.hdf5`` (passed through: its path is
    recorded, the file is not read).

    The scene keeps the offline graph and visibility (``extras["offline"]``), so its World reproduces them
    exactly instead of recomputing visibility from boxes.
    """
    from kgtool.sim.world import parse_state_key

    mapper = mapper or TypeMapper()
    sizes = sizes or DEFAULT_SIZES
    warnings = warnings if warnings is not None else []
    scenes = []
    for folder in savn_scene_folders(Path(path)):
        missing = [f for f in SAVN_REQUIRED if not (folder / f).is_file()]
        if missing:
            raise KgtoolError(f"{folder}: missing required file{'s' if len(missing) > 1 else ''} {', '.join(missing)}")
        meta = _mapping(read_json(folder / "metadata.json"), f"{folder / 'metadata.json'}") \
            if (folder / "metadata.json").is_file() else {}
        fp_text = meta.get("floorplan", folder.name)
        try:
            fp = floorplan_number(fp_text if isinstance(fp_text, int) else str(fp_text))
        except KgtoolError:
            raise KgtoolError(f"{folder}: cannot tell the floorplan from the folder name (expected FloorPlan<N>)") from None
        if floorplans and fp not in floorplans:
            continue
        room = meta.get("room_type")
        if not isinstance(room, str) or room not in DEFAULT_ROOMS:
            room = _room_name(fp)
        # graph
        gpath = folder / "graph.json"
        graph = read_json(gpath)
        if not isinstance(graph, dict) or "nodes" not in graph:
            raise KgtoolError(f"{gpath}: not a networkx node-link graph (no \"nodes\")")
        links = graph.get("links", graph.get("edges", []))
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
        # grid
        grid_path = folder / "grid.json"
        grid = read_json(grid_path)
        if not isinstance(grid, list):
            raise KgtoolError(f"{grid_path}: expected a list of positions {{x, y, z}}")
        pts, ys = [], []
        for i, p in enumerate(grid):
            if not isinstance(p, dict):
                raise KgtoolError(f"{grid_path}: position {i} is not an object {{x, y, z}}")
            x, z = _finite((p.get("x"), p.get("z")), f"{grid_path}: position {i}")
            pts.append((x, z))
            if p.get("y") is not None:
                ys.append(_finite((p["y"],), f"{grid_path}: position {i}")[0])
        reach = np.array(pts, dtype=np.float64).reshape(-1, 2)
        # objects and visibility
        vpath = folder / "visible_object_map.json"
        vis = read_json(vpath)
        if not isinstance(vis, dict):
            raise KgtoolError(f"{vpath}: expected an object {{objectId: [state keys]}}")
        boxes = None
        bpath = folder / "objects_bb.json"
        if bpath.is_file():
            boxes = read_json(bpath)
            if not isinstance(boxes, dict):
                raise KgtoolError(f"{bpath}: expected an object {{state key: {{objectId: [x1, y1, x2, y2]}}}}")
        objects: list[SceneObject] = []
        id_map: dict[str, str] = {}  # source objectId -> scene objectId
        known = {}
        for i, o in enumerate(meta.get("objects") if isinstance(meta.get("objects"), list) else []):
            if not isinstance(o, dict) or not isinstance(o.get("objectId"), str):
                raise KgtoolError(f"{folder / 'metadata.json'}: objects[{i}] is not an object with an objectId")
            known[o["objectId"]] = o
        # metadata order first (a kgtool export: the original object order), then any other ids
        all_ids = list(known) + list(vis) + [oid for per in (boxes or {}).values() if isinstance(per, dict) for oid in per]
        for oid in dict.fromkeys(all_ids):
            src = vpath if oid in vis else (bpath if boxes and any(oid in per for per in boxes.values()) else folder / "metadata.json")
            try:
                src_type, center = parse_object_id(oid)
            except KgtoolError as exc:
                raise KgtoolError(f"{src}: {exc}") from None
            if oid in known:
                rec = known[oid]
                otype = rec.get("objectType", src_type)
                if not isinstance(otype, str):
                    raise KgtoolError(f"{folder / 'metadata.json'}: {oid}: objectType is not a string")
                t = mapper(otype, room)
                if t is None:
                    continue
                center = _finite(rec.get("center"), f"{folder / 'metadata.json'}: {oid} center", 3)
                size = _finite(rec.get("size"), f"{folder / 'metadata.json'}: {oid} size", 3)
            else:
                t = mapper(src_type, room)
                if t is None:
                    continue
                size = _size_of(t, sizes)
            objects.append(SceneObject(oid if t == src_type else make_object_id(t, center), t, center, size))  # type: ignore[arg-type]
            id_map[oid] = objects[-1].object_id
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
        box_map = None
        if boxes is not None:
            box_map = {}
            for k, per in boxes.items():
                if not isinstance(per, dict):
                    raise KgtoolError(f"{bpath}: state {k!r}: expected {{objectId: [x1, y1, x2, y2]}}")
                row = {}
                for oid, b in per.items():
                    if oid in id_map:
                        row[id_map[oid]] = list(_finite(b, f"{bpath}: state {k}, {oid}", 4))
                box_map[str(k)] = row
        extras: dict[str, Any] = {
            "offline": {"visible": visible, "boxes": box_map, "edges": edges, "nodes": nodes},
            "floor_y": _finite((meta.get("floor_y", round(float(np.median(ys)) - AGENT_Y, 4) if ys else 0.0),),
                               f"{folder / 'metadata.json'}: floor_y")[0],
        }
        for k in ("room_bounds", "occluders", "wall_height"):
            if k in meta:
                extras[k] = meta[k]
        feats = folder / "resnet18_featuremap.hdf5"
        if feats.is_file():
            extras["savn_features"] = str(feats.resolve())
        g = _finite((meta.get("grid_size", 0.25),), f"{folder / 'metadata.json'}: grid_size")[0]  # a scrape's
        if not 0.01 <= g <= 10:  # own --grid-size records its lattice
            raise KgtoolError(f"{folder / 'metadata.json'}: grid_size {g} is not a lattice step in metres")
        cells = {(round(x / g), round(z / g)) for x, z in reach.tolist()}
        extra_cells = set()
        for key in nodes:
            x, z, _, _ = parse_state_key(key)
            c = (round(x / g), round(z / g))
            if c not in cells:
                extra_cells.add(c)
        if extra_cells:
            warnings.append(f"FloorPlan{fp}: {len(extra_cells)} graph positions not in grid.json were added")
            reach = np.concatenate([reach, np.array(sorted(extra_cells), dtype=float) * g])
        scenes.append(_scene(fp, room, reach, objects, "savn", grid_path, extras, g))
        if progress is not None:
            progress(1)
    if not scenes:
        raise KgtoolError(f"{path}: none of the requested floorplans is in this folder")
    return scenes
