"""A stand-in for AI2-THOR's ``ai2thor.controller.Controller`` that answers from kgtool scenes.

It answers the calls ``kgtool scenes scrape`` makes, with AI2-THOR 5.x's signatures and event layout, from a
kgtool :class:`~kgtool.scenes.model.Scene` through the simulator (:class:`~kgtool.sim.world.World`), so the
scraper can be run and tested without a Unity build::

    ctrl = ThorDouble(scene_set.scenes, scene="FloorPlan1", gridSize=0.25, fieldOfView=90,
                      visibilityDistance=1.5, width=300, height=300, renderInstanceSegmentation=True)
    ev = ctrl.step(action="GetReachablePositions")      # ev.metadata["actionReturn"]: [{x, y, z}, ...]
    ev = ctrl.step(action="TeleportFull", x=0.5, y=0.901, z=1.0, rotation=dict(x=0, y=90, z=0),
                   horizon=30, standing=True)
    ev.metadata["objects"]           # every object: objectId, objectType, visible, axisAlignedBoundingBox, ...
    ev.instance_detections2D         # {objectId: array([x1, y1, x2, y2])} of the visible objects
    ev.frame                         # uint8 (height, width, 3): blank, or what ``frame_fn`` draws
    ctrl.reset(scene="FloorPlan2"); ctrl.stop()

Supported actions: ``GetReachablePositions``, ``TeleportFull`` (and ``Teleport``), ``GetScenesInBuild``,
``Pass``. Others fail the way AI2-THOR reports an invalid action (``ValueError``). Scene names follow
AI2-THOR: ``FloorPlanN`` is normalised to ``FloorPlanN_physics``, and a scene not in the set raises
``ValueError`` naming the scenes available, as the real controller does.

Metadata follows AI2-THOR's ``event.metadata`` JSON schema (every required key, the right types).
Differences from the real thing, by construction: an object's ``visible`` is the simulator's (box-based,
see ``docs/scenes.md``), ``instance_detections2D`` holds the projected boxes of the *visible* objects only
(AI2-THOR's hold every object with pixels in the frame), object ``position`` is the bottom centre of its box,
and nothing moves, opens or breaks.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from kgtool.sim.scene import AGENT_Y, Scene
from kgtool.sim.world import SimConfig, World, format_state_key
from kgtool.vocab import floorplan_id


@dataclass
class DoubleEvent:
    """What ``Controller.step`` returns: ``metadata``, ``frame``, ``instance_detections2D``."""

    metadata: dict[str, Any]
    frame: np.ndarray | None = None
    instance_detections2D: dict[str, np.ndarray] | None = None


def _xyz(x: float, y: float, z: float) -> dict[str, float]:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _corners(center, size) -> list[list[float]]:
    c, h = np.asarray(center, dtype=float), np.asarray(size, dtype=float) / 2
    return [[float(c[0] + sx * h[0]), float(c[1] + sy * h[1]), float(c[2] + sz * h[2])]
            for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)]


class ThorDouble:
    """Answers AI2-THOR Controller calls from kgtool scenes (see the module docstring).

    ``scenes``: ``{floorplan: Scene}`` (e.g. ``SceneSet.scenes``). The keyword arguments are AI2-THOR's
    initialisation parameters; the double reads ``scene``, ``gridSize``, ``fieldOfView``,
    ``visibilityDistance``, ``width`` / ``height``, ``rotateStepDegrees`` and ignores the rest. ``horizons``
    (default (0, 30)) are the camera pitches the double's worlds precompute: ``TeleportFull`` to another
    horizon fails, as a teleport to an unreachable position does. ``frame_fn(world, state) -> (H, W, 3)``
    draws frames (default: black frames).
    """

    def __init__(self, scenes: Mapping[int, Scene], *, scene: str | None = None, gridSize: float = 0.25,
                 fieldOfView: float = 90.0, visibilityDistance: float = 1.5, width: int = 300, height: int = 300,
                 rotateStepDegrees: int = 45, horizons: tuple[int, ...] = (0, 30),
                 frame_fn: Callable[[World, int], np.ndarray] | None = None, **_ignored: Any):
        self.scenes = {int(k): v for k, v in scenes.items()}
        self.grid_size = float(gridSize)
        self.width, self.height = int(width), int(height)
        if self.width != self.height:
            raise ValueError("the simulator double renders square images only (width == height)")
        self.config = SimConfig(visibility_distance=float(visibilityDistance), fov=float(fieldOfView),
                                image_size=self.width, horizons=tuple(horizons),
                                rotation_step=int(rotateStepDegrees))
        self.frame_fn = frame_fn
        self._worlds: dict[int, World] = {}
        self.world: World | None = None
        self.state: int | None = None
        self.last_event: DoubleEvent | None = None
        self.steps = 0
        if scene is not None:
            self.reset(scene)

    # ----- AI2-THOR's controller surface -----
    @property
    def scenes_in_build(self) -> set[str]:
        return {f"{floorplan_id(fp)}_physics" for fp in self.scenes}

    @staticmethod
    def normalize_scene(scene: str) -> str:
        text = str(scene)
        if text.startswith("FloorPlan") and text[len("FloorPlan"):].isdigit():
            return text + "_physics"
        return text

    def reset(self, scene: str | None = None, **_init: Any) -> DoubleEvent:
        """Load a scene (``FloorPlanN`` or ``FloorPlanN_physics``); ValueError when it is not in the set."""
        if scene is None:
            if self.world is None:
                raise ValueError("no scene loaded yet: pass scene=")
            scene = self.world.scene.scene_id
        name = self.normalize_scene(scene)
        if name not in self.scenes_in_build:
            raise ValueError(f"Scene '{name}' not contained in build (scene names are case sensitive). "
                             "Please choose one of the following scene names: "
                             f"{', '.join(sorted(self.scenes_in_build))}")
        fp = int(name[len("FloorPlan"):].split("_")[0])
        w = self._worlds.get(fp)
        if w is None:
            w = self._worlds[fp] = World(self.scenes[fp], self.config)
        self.world = w
        self.state = int(w.start_candidates[0])
        self.last_event = self._event("Initialize", True)
        return self.last_event

    def step(self, action: str | dict | None = None, **args: Any) -> DoubleEvent:
        """Run one action (AI2-THOR's ``step(action="...", **args)`` or ``step(dict(action=..., ...))``)."""
        if isinstance(action, dict):
            args = {**action, **args}
            action = args.pop("action", None)
        self.steps += 1
        if action == "GetScenesInBuild":
            return self._event(action, True, action_return=sorted(self.scenes_in_build))
        if self.world is None:
            raise ValueError("no scene loaded: call reset(scene=...) first")
        if action == "Pass":
            return self._event(action, True)
        if action == "GetReachablePositions":
            y = self._agent_y()
            pos = [_xyz(x, y, z) for x, z in self.world.cell_xz.tolist()]
            return self._event(action, True, action_return=pos)
        if action in ("TeleportFull", "Teleport"):
            return self._teleport(action, args)
        raise ValueError(f"Invalid action {action!r} for the simulator double (it answers GetReachablePositions, "
                         f"TeleportFull, Teleport, GetScenesInBuild, Pass)")

    def stop(self) -> None:
        """Nothing to shut down (AI2-THOR stops its Unity process here)."""
        self.world = None

    # ----- internals -----
    def _agent_y(self) -> float:
        assert self.world is not None
        return float(self.world.scene.extras.get("floor_y", 0.0)) + AGENT_Y

    def _teleport(self, action: str, args: dict[str, Any]) -> DoubleEvent:
        w = self.world
        assert w is not None and self.state is not None
        x0, _, z0, r0, h0 = w.pose(self.state)
        x = float(args.get("x", x0))
        z = float(args.get("z", z0))
        rot = args.get("rotation", r0)
        r = float(rot.get("y", r0)) if isinstance(rot, dict) else float(rot)
        h = float(args.get("horizon", h0))
        if not (math.isclose(r, round(r)) and math.isclose(h, round(h))):
            return self._event(action, False, error=f"rotation {r} / horizon {h} is not on the double's lattice")
        key = format_state_key(round(x / self.grid_size) * self.grid_size, round(z / self.grid_size) * self.grid_size,
                               int(round(r)) % 360, int(round(h)))
        s = w.state_index.get(key)
        off = (abs(x / self.grid_size - round(x / self.grid_size)) > 1e-3
               or abs(z / self.grid_size - round(z / self.grid_size)) > 1e-3)
        if s is None or off:
            return self._event(action, False, error=f"Teleport failed: {key} is not a reachable pose")
        self.state = s
        return self._event(action, True)

    def _event(self, action: str, success: bool, action_return: Any = None, error: str = "") -> DoubleEvent:
        w = self.world
        meta = _base_metadata(self.width, self.height, self.config.fov)
        meta.update(lastAction=str(action), lastActionSuccess=bool(success), errorMessage=error,
                    actionReturn=action_return)
        frame, det = None, None
        if w is not None and self.state is not None:
            s = self.state
            x, cam_y, z, r, h = w.pose(s)
            y = self._agent_y()
            meta["sceneName"] = f"{w.scene.scene_id}_physics"
            meta["agent"] = {"name": "agent", "position": _xyz(x, y, z), "rotation": _xyz(0, r, 0),
                             "cameraHorizon": float(h), "isStanding": True, "inHighFrictionArea": False}
            meta["cameraPosition"] = _xyz(x, cam_y, z)
            visible = {o.object_id: box for o, box in w.visible(s)}
            meta["objects"] = [_object_record(o, o.object_id in visible, (x, cam_y, z)) for o in w.objects]
            meta["sceneBounds"] = _scene_bounds(w.scene)
            det = {oid: np.asarray(b, dtype=np.float64) for oid, b in visible.items()}
            frame = (np.asarray(self.frame_fn(w, s), dtype=np.uint8) if self.frame_fn is not None
                     else np.zeros((self.height, self.width, 3), dtype=np.uint8))
        ev = DoubleEvent(meta, frame, det)
        self.last_event = ev
        return ev


def _base_metadata(width: int, height: int, fov: float) -> dict[str, Any]:
    zero = _xyz(0, 0, 0)
    return {
        "objects": [], "isSceneAtRest": True,
        "agent": {"name": "agent", "position": zero, "rotation": zero, "cameraHorizon": 0.0,
                  "isStanding": True, "inHighFrictionArea": False},
        "heldObjectPose": {"position": zero, "rotation": zero, "localPosition": zero, "localRotation": zero},
        "fov": float(fov), "cameraPosition": zero, "cameraOrthSize": 0.0, "thirdPartyCameras": [],
        "collided": False, "collidedObjects": [], "inventoryObjects": [], "sceneName": "", "lastAction": "",
        "errorMessage": "", "errorCode": None, "lastActionSuccess": True, "screenWidth": int(width),
        "screenHeight": int(height), "agentId": 0, "colors": None, "colorBounds": None, "flatSurfacesOnGrid": [],
        "distances": [], "normals": [], "isOpenableGrid": [], "segmentedObjectIds": [], "objectIdsInBox": [],
        "actionIntReturn": 0, "actionFloatReturn": 0.0, "actionStringsReturn": [], "actionFloatsReturn": [],
        "actionVector3sReturn": [], "visibleRange": None, "actionReturn": None, "currentTime": 0.0,
        "sceneBounds": {"cornerPoints": _corners((0, 0, 0), (0, 0, 0)), "center": zero, "size": zero},
    }


_FLAGS = ("obstructed", "toggleable", "isToggled", "breakable", "isBroken", "canFillWithLiquid",
          "isFilledWithLiquid", "dirtyable", "isDirty", "canBeUsedUp", "isUsedUp", "cookable", "isCooked",
          "isHeatSource", "isColdSource", "sliceable", "isSliced", "openable", "isOpen", "pickupable",
          "isPickedUp", "moveable", "isMoving")


def _object_record(o, visible: bool, camera: tuple[float, float, float]) -> dict[str, Any]:
    c, s = o.center, o.size
    rec: dict[str, Any] = {
        "name": o.object_id.split("|")[0] + "_" + format(zlib.crc32(o.object_id.encode()), "08x"),
        "position": _xyz(c[0], c[1] - s[1] / 2, c[2]), "rotation": _xyz(0, 0, 0), "visible": bool(visible),
        "receptacle": False, "fillLiquid": None, "ObjectTemperature": "RoomTemp", "mass": 0.0,
        "salientMaterials": None, "receptacleObjectIds": None,
        "distance": float(math.dist(camera, c)), "objectType": o.type, "objectId": o.object_id,
        "parentReceptacles": [o.receptacle] if o.receptacle else None,
        "axisAlignedBoundingBox": {"cornerPoints": _corners(c, s), "center": _xyz(*c), "size": _xyz(*s)},
        "objectOrientedBoundingBox": None,
    }
    rec.update({k: False for k in _FLAGS})
    return rec


def _scene_bounds(scene: Scene) -> dict[str, Any]:
    if scene.objects:
        c = np.array([o.center for o in scene.objects])
        s = np.array([o.size for o in scene.objects]) / 2
        lo, hi = (c - s).min(axis=0), (c + s).max(axis=0)
    else:
        lo = hi = np.zeros(3)
    center, size = (lo + hi) / 2, hi - lo
    return {"cornerPoints": _corners(center, size), "center": _xyz(*center), "size": _xyz(*size)}
