"""The AI2-THOR metadata importer: ``event.metadata["objects"]`` dumps (one scene, or ``{floorplan: objects}``),
the reachable grid from an ALFRED layouts folder or derived from the floor box and the objects."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from kgtool.errors import KgtoolError
from kgtool.jsonio import read_json, read_npy
from kgtool.scenes.import_common import checked_scene, dedupe, finite, json_object, room_name, size_of
from kgtool.scenes.layout import largest_component
from kgtool.scenes.model import Scene, SceneObject, make_object_id, parse_object_id
from kgtool.scenes.sizes import DEFAULT_SIZES
from kgtool.scenes.typemap import TypeMapper
from kgtool.vocab import floorplan_id, floorplan_number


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
    scenes = []
    for fp, objs, meta in _groups(read_json(path), path, floorplan):
        room = room_name(fp)
        objects, floor_box, blocks = _objects(objs, path, fp, room, mapper, sizes)
        extras: dict[str, Any] = {}
        if floor_box is not None:
            extras["floor_y"] = round(floor_box[0][1] + floor_box[1][1] / 2, 4)
        reach, how = None, None
        if layouts is not None:
            lf = Path(layouts) / f"{floorplan_id(fp)}-layout.npy"
            if not lf.is_file():
                raise KgtoolError(f"{layouts}: missing required file {lf.name} for {floorplan_id(fp)}")
            reach, how = read_npy(lf, "reachable grid"), f"layout {lf}"
        elif isinstance(meta.get("reachablePositions"), list):
            reach = np.array([finite((q.get("x"), q.get("z")), f"{path}: reachablePositions")
                              for q in (json_object(q, f"{path}: reachablePositions")
                                        for q in meta["reachablePositions"])
                              ]).reshape(-1, 2)
            how = "reachablePositions"
        else:
            reach, how = _derive_reachable(floor_box, objects, blocks), "derived from the floor and furniture boxes"
            warnings.append(f"{floorplan_id(fp)}: no reachable grid in the metadata; {how} ({len(reach)} cells)")
        extras["reachable_source"] = how
        scenes.append(checked_scene(fp, room, reach, dedupe(objects), "thor-metadata", path, extras))
    return scenes


def _groups(data: Any, path: Path, floorplan: int | None) -> list[tuple[int, list, dict]]:
    """(floorplan, object records, the scene's metadata) for each scene the dump holds, in any of its three
    layouts."""
    groups: list[tuple[int, list, dict]] = []
    if isinstance(data, dict) and "objects" in data and isinstance(data["objects"], list):
        fp = floorplan if floorplan is not None else _floorplan_from(data.get("sceneName"), path)
        groups.append((fp, data["objects"], data))
    elif isinstance(data, dict):
        for key, objs in data.items():
            try:
                fp = floorplan_number(key)
            except KgtoolError:
                raise KgtoolError(f"{path}: key {key!r} is not a floorplan "
                                  "(expected \"6\" or \"FloorPlan6\")") from None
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
    return groups


def _objects(objs: list, path: Path, fp: int, room: str, mapper: TypeMapper,
             sizes: dict[str, tuple[float, float, float]]) -> tuple[list[SceneObject], Any, list]:
    """One scene's objects of the vocabulary, its Floor box (None without one) and the footprints that block
    the agent (boxes between its ankles and its head, whatever their type)."""
    objects: list[SceneObject] = []
    floor_box = None
    blocks = []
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
        c, s = _box(o, where)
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
        size = s if s is not None else size_of(t, sizes)
        center = c if s is not None else (c[0], c[1] + size[1] / 2, c[2])
        parents = o.get("parentReceptacles")
        parent = parents[0] if isinstance(parents, list) and parents and isinstance(parents[0], str) else None
        objects.append(SceneObject(oid if isinstance(oid, str) and t == src_type else make_object_id(t, center),
                                   t, tuple(center), tuple(size), parent))  # type: ignore[arg-type]
    return objects, floor_box, blocks


def _box(o: dict, where: str) -> tuple[tuple[float, ...], tuple[float, ...] | None]:
    """An object record's box centre and size from ``axisAlignedBoundingBox``; without one, its ``position``
    and no size."""
    box = json_object(o.get("axisAlignedBoundingBox"), f"{where}: axisAlignedBoundingBox")
    if box.get("center") and box.get("size"):
        bc, bs = (json_object(box["center"], f"{where}: box center"),
                  json_object(box["size"], f"{where}: box size"))
        return (finite((bc.get("x"), bc.get("y"), bc.get("z")), where),
                finite((bs.get("x"), bs.get("y"), bs.get("z")), where))
    p = json_object(o.get("position"), f"{where}: position")
    return finite((p.get("x"), p.get("y"), p.get("z")), where), None


def _floorplan_from(scene_name, path: Path) -> int:
    for text in (scene_name, path.stem):
        if isinstance(text, str):
            m = re.search(r"FloorPlan(\d+)", text)
            if m:
                return int(m.group(1))
    raise KgtoolError(f"{path}: cannot tell which floorplan this is (no sceneName; pass --floorplan N)")


def _derive_reachable(floor_box, objects: list[SceneObject], blocks) -> np.ndarray:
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
