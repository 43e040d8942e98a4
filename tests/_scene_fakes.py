"""Hand-made scenes and scene sources for tests: objects and scenes built in a line, the reward tests' three
kitchens, and a minimal ALFRED folder (layouts/ and trajectories/) for the importers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from kgtool.scenes.model import Scene, SceneObject, make_object_id


def obj(t: str, x: float, y: float, z: float, tag: str = "") -> SceneObject:
    """An object of type ``t`` centred at (x, y, z), 10 cm on each side; ``tag`` makes its id unique."""
    return SceneObject(make_object_id(t, (x, y, z)) + tag, t, (x, y, z), (0.1, 0.1, 0.1))


def scene(fp: int, objects, room: str = "kitchen") -> Scene:
    """A scene of floorplan ``fp`` holding ``objects``, one reachable position at the origin."""
    return Scene(fp, room, np.array([[0.0, 0.0]]), tuple(objects), source="test")


def hand_scenes() -> dict[int, Scene]:
    """Kitchens 1 and 2 and living room 201, whose near-counts the reward tests compute by hand."""
    fp1 = scene(1, [
        obj("Mug", 0, 1, 0),            # Sink 0.5, CounterTop 0.9 and 0.8 (two instances of one type)
        obj("Sink", 0.5, 1, 0),
        obj("CounterTop", 0, 1, 0.9),
        obj("CounterTop", 0, 1, -0.8),
        obj("Fridge", 3, 1, 0),
        obj("Apple", 1.5, 1, 0),        # Sink exactly 1.0 away: near (<=)
        obj("Mug", 3, 0.2, 0.5),        # Fridge 0.943 in 3-D, 0.5 on the floor
        obj("Bread", 20, 0, 20),        # near nothing: an all-zero row
    ])
    fp2 = scene(2, [
        obj("Apple", 0, 0, 0),
        obj("Fridge", 0, 1.2, 0.3),     # 1.237 in 3-D (far), 0.3 on the floor (near)
        obj("Sink", 0.6, 0, 0),         # near in both
        obj("Mug", 10, 0, 10),          # a target near no parent
        obj("Tomato", 0, 0, 0.1),       # neither target nor parent
    ])
    fp201 = scene(201, [obj("Sofa", 0, 0, 0)], room="living_room")
    return {1: fp1, 2: fp2, 201: fp201}


def make_alfred(root: Path, fp: int = 1, layout=None, openable=None, poses=None) -> Path:
    """A minimal ALFRED folder at ``root`` for floorplan ``fp`` (a 5x5 grid, three openables, one pose)."""
    (root / "layouts").mkdir(parents=True, exist_ok=True)
    (root / "trajectories").mkdir(exist_ok=True)
    grid = np.array([[x * 0.25, z * 0.25] for x in range(-2, 3) for z in range(-2, 3)]) if layout is None else layout
    np.save(root / "layouts" / f"FloorPlan{fp}-layout.npy", grid)
    (root / "layouts" / f"FloorPlan{fp}-objects.json").write_text(json.dumps(["Cabinet", "Mug", "Toaster",
                                                                              "SideTable"]))
    op = {"Cabinet|+01.00|+00.50|+00.00": [0.5, 0.0, 90, 30], "SideTable|-01.00|+00.30|+00.00": [-0.5, 0, 270, 0],
          "Sink|+00.00|+00.90|+01.00|SinkBasin": [0, 0.5, 0, 30]} if openable is None else openable
    (root / "layouts" / f"FloorPlan{fp}-openable.json").write_text(json.dumps(op))
    ps = [{"objectName": "Mug_1a2b", "position": {"x": 0.0, "y": 0.9, "z": 0.9},
           "rotation": {"x": 0, "y": 0, "z": 0}}] \
        if poses is None else poses
    traj = {"scene": {"floor_plan": f"FloorPlan{fp}", "scene_num": fp, "object_poses": ps,
                      "init_action": {"x": 0, "y": 0.9009995, "z": 0}}}
    (root / "trajectories" / f"FloorPlan{fp}-traj_data.json").write_text(json.dumps(traj))
    return root
