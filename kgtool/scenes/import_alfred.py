"""The ALFRED importer: iTHOR floorplans from ALFRED's layouts (reachable grid, object types, openable
receptacles) and trajectories (the positions of pickupable objects)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Callable

from kgtool.errors import KgtoolError
from kgtool.jsonio import read_json, read_npy
from kgtool.scenes.import_common import AGENT_Y, checked_scene, dedupe, finite, json_object, room_name, size_of
from kgtool.scenes.model import Scene, SceneObject, make_object_id, parse_object_id
from kgtool.scenes.sizes import DEFAULT_SIZES
from kgtool.scenes.typemap import TypeMapper
from kgtool.vocab import floorplan_id, floorplan_number

_FLOORPLAN_FILE = re.compile(r"^FloorPlan(\d+)(?:_physics)?-layout\.npy$")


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
    if trajectories is not None:
        poses_by_fp, agent_y = _trajectory_poses(trajectories)
    else:
        poses_by_fp, agent_y = {}, {}
        warnings.append(f"{root}: no trajectories/ folder: pickupable objects have no positions")
    scenes = []
    for f in files:
        m = _FLOORPLAN_FILE.match(f.name)
        if not m:
            continue
        fp = int(m.group(1))
        if floorplans and fp not in floorplans:
            continue
        scenes.append(_layout_scene(f, fp, layouts, poses_by_fp.get(fp, []), agent_y, mapper, sizes, warnings))
        if progress is not None:
            progress(1)
    if not scenes:
        raise KgtoolError(f"{layouts}: none of the requested floorplans is in this folder")
    return scenes


_Pose = tuple[str, tuple[float, ...], Path, int]  # (type, position, trajectory file, index in its object_poses)


def _trajectory_poses(trajectories: Path) -> tuple[dict[int, list[_Pose]], dict[int, float]]:
    """Every trajectory's object poses by floorplan, and the agent's y per floorplan where one gives it."""
    poses_by_fp: dict[int, list[_Pose]] = {}
    agent_y: dict[int, float] = {}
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
        init = json_object(scene.get("init_action"), f"{tf}: scene.init_action")
        if "y" in init:
            agent_y[fp] = finite((init["y"],), f"{tf}: scene.init_action.y")[0]
        if not isinstance(scene["object_poses"], list):
            raise KgtoolError(f"{tf}: scene.object_poses is not a list")
        for i, pose in enumerate(scene["object_poses"]):
            if not isinstance(pose, dict):
                raise KgtoolError(f"{tf}: scene.object_poses[{i}] is not an object")
            name = str(pose.get("objectName", ""))
            otype = name.split("_")[0]
            if not otype or not otype[0].isalpha():
                raise KgtoolError(f"{tf}: scene.object_poses[{i}]: objectName {name!r} does not start with a type")
            p = json_object(pose.get("position"), f"{tf}: scene.object_poses[{i}].position")
            xyz = finite((p.get("x"), p.get("y"), p.get("z")), f"{tf}: scene.object_poses[{i}] ({name})")
            poses_by_fp.setdefault(fp, []).append((otype, xyz, tf, i))
    return poses_by_fp, agent_y


def _layout_scene(f: Path, fp: int, layouts: Path, poses: list[_Pose], agent_y: dict[int, float],
                  mapper: TypeMapper, sizes: dict[str, tuple[float, float, float]], warnings: list[str]) -> Scene:
    """One floorplan's scene from its three layout files and its objects' trajectory poses; the types listed
    without a position are counted in ``warnings``."""
    room = room_name(fp)
    reach = read_npy(f, "reachable grid")
    if reach.ndim != 2 or reach.shape[1] != 2:
        raise KgtoolError(f"{f}: the reachable grid must be a (K, 2) array of (x, z), got shape {reach.shape}")
    objects_file = f.with_name(f"{floorplan_id(fp)}-objects.json")
    openable_file = f.with_name(f"{floorplan_id(fp)}-openable.json")
    for req in (objects_file, openable_file):
        if not req.is_file():
            raise KgtoolError(f"{layouts}: missing required file {req.name} for {floorplan_id(fp)}")
    present = read_json(objects_file)
    if not isinstance(present, list):
        raise KgtoolError(f"{objects_file}: expected a list of object types")
    openable = read_json(openable_file)
    if not isinstance(openable, dict):
        raise KgtoolError(f"{openable_file}: expected an object {{objectId: [x, z, rotation, horizon]}}")
    positioned: set[str] = set()
    objects = _receptacles(openable, openable_file, room, mapper, sizes, positioned)
    for otype, xyz, _tf, _i in poses:
        positioned.add(otype)
        t = mapper(otype, room)
        if t is None:
            continue
        size = size_of(t, sizes)
        # ALFRED poses are the object's pivot (its bottom for most types): lift to the box centre
        center = (xyz[0], xyz[1] + size[1] / 2, xyz[2])
        objects.append(SceneObject(make_object_id(t, center), t, center, size))
    missing = sorted({str(t) for t in present} - positioned)
    if missing:
        mapped_missing = sorted({mapper.table.get(t, t) or t for t in missing})
        warnings.append(f"{floorplan_id(fp)}: {len(missing)} types listed without positions: "
                        f"{', '.join(mapped_missing)}")
    extras = {"agent_y": agent_y.get(fp, AGENT_Y), "floor_y": round(agent_y.get(fp, AGENT_Y) - AGENT_Y, 4),
              "source_files": [f.name, objects_file.name, openable_file.name]}
    return checked_scene(fp, room, reach, dedupe(objects), "alfred", f, extras)


def _receptacles(openable: dict, openable_file: Path, room: str, mapper: TypeMapper,
                 sizes: dict[str, tuple[float, float, float]], positioned: set[str]) -> list[SceneObject]:
    """The openable receptacles (and the type a fifth id field names) as objects; adds their types to
    ``positioned``."""
    objects: list[SceneObject] = []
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
                objects.append(SceneObject(out_id, t, center, size_of(t, sizes)))
    return objects
