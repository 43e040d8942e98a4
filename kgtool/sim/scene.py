"""The one scene model every source (built-in, ALFRED, AI2-THOR metadata, SAVN offline) is turned into: what
the simulator (``kgtool.sim.world``) runs on. The scenes stage builds and stores these (``kgtool.scenes``, which
also names them ``kgtool.scenes.model``).

Coordinates are AI2-THOR's: x and z on the floor plane, y up, metres. The reachable grid holds agent (x, z)
positions on the 0.25 m lattice.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Iterable, cast

import numpy as np

from kgtool.errors import KgtoolError
from kgtool.vocab import floorplan_id

GRID_SIZE = 0.25
AGENT_Y = 0.9009995  # iTHOR's standing agent centre above the floor (metres)
_OBJECT_ID = re.compile(r"^(?P<type>[A-Za-z][A-Za-z0-9_]*)\|(?P<x>[+-]?\d+(?:\.\d+)?)\|(?P<y>[+-]?\d+(?:\.\d+)?)\|"
                        r"(?P<z>[+-]?\d+(?:\.\d+)?)(?:\|.*)?$")


def make_object_id(object_type: str, center: Iterable[float]) -> str:
    """iTHOR-style id ``Type|+x.xx|+y.yy|+z.zz`` (signs always written, two decimals)."""
    x, y, z = center
    return f"{object_type}|{x:+.2f}|{y:+.2f}|{z:+.2f}"


def parse_object_id(object_id: str) -> tuple[str, tuple[float, float, float]]:
    """``"Mug|+1.20|+0.90|-0.35"`` -> ``("Mug", (1.2, 0.9, -0.35))``. Extra ``|...`` parts are ignored."""
    m = _OBJECT_ID.match(object_id.strip())
    if not m:
        raise KgtoolError(f"objectId {object_id!r} does not parse (expected Type|+x.xx|+y.yy|+z.zz)")
    return m["type"], (float(m["x"]), float(m["y"]), float(m["z"]))


@dataclass(frozen=True)
class SceneObject:
    """One object instance: id, type, 3-D centre and axis-aligned box size (x, y, z extents)."""

    object_id: str
    type: str
    center: tuple[float, float, float]
    size: tuple[float, float, float]
    receptacle: str | None = None  # objectId of what it stands on or in, when known

    def __post_init__(self) -> None:
        if len(self.center) != 3 or len(self.size) != 3:
            raise KgtoolError(f"object {self.object_id}: centre and size need 3 values")
        if not all(math.isfinite(v) for v in (*self.center, *self.size)):
            raise KgtoolError(f"object {self.object_id}: non-finite position or size")
        if any(v < 0 for v in self.size):
            raise KgtoolError(f"object {self.object_id}: negative size")

    def to_dict(self) -> dict[str, Any]:
        d = {"objectId": self.object_id, "objectType": self.type, "center": list(self.center),
             "size": list(self.size)}
        if self.receptacle:
            d["receptacle"] = self.receptacle
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "SceneObject":
        try:
            # any length: __post_init__ refuses a centre or size that is not 3 values
            return cls(d["objectId"], d["objectType"],
                       cast("tuple[float, float, float]", tuple(float(v) for v in d["center"])),
                       cast("tuple[float, float, float]", tuple(float(v) for v in d["size"])), d.get("receptacle"))
        except (KeyError, TypeError, ValueError) as exc:
            raise KgtoolError(f"object record {str(d)[:80]} is malformed ({exc})") from None


@dataclass
class Scene:
    """A floorplan: id, room type, reachable agent positions and objects."""

    floorplan: int
    room_type: str
    reachable: np.ndarray  # float64 (K, 2): agent (x, z) on the GRID_SIZE lattice
    objects: tuple[SceneObject, ...]
    source: str = "builtin"
    grid_size: float = GRID_SIZE
    extras: dict[str, Any] = field(default_factory=dict)  # e.g. room bounds, wall heights, agent height

    def __post_init__(self) -> None:
        self.reachable = np.asarray(self.reachable, dtype=np.float64).reshape(-1, 2)
        if len(self.reachable) == 0:
            raise KgtoolError(f"{self.scene_id}: the reachable grid is empty")
        if not np.all(np.isfinite(self.reachable)):
            raise KgtoolError(f"{self.scene_id}: the reachable grid has NaN or infinite positions")
        steps = self.reachable / self.grid_size
        off = np.abs(steps - np.round(steps)) > 1e-3
        if off.any():
            bad = self.reachable[np.argmax(off.any(axis=1))]
            raise KgtoolError(
                f"{self.scene_id}: reachable position ({bad[0]:g}, {bad[1]:g}) is off the {self.grid_size} m lattice"
            )
        self.objects = tuple(self.objects)

    @property
    def scene_id(self) -> str:
        return floorplan_id(self.floorplan)

    @property
    def types(self) -> list[str]:
        """Sorted object types present."""
        return sorted({o.type for o in self.objects})

    def objects_of_type(self, object_type: str) -> list[SceneObject]:
        return [o for o in self.objects if o.type == object_type]

    def centers(self, object_type: str) -> np.ndarray:
        """(n, 3) centres of every instance of a type (n may be 0)."""
        objs = self.objects_of_type(object_type)
        return np.array([o.center for o in objs], dtype=np.float64).reshape(-1, 3)

    def to_dict(self) -> dict[str, Any]:
        return {
            "floorplan": self.floorplan,
            "scene": self.scene_id,
            "room_type": self.room_type,
            "source": self.source,
            "grid_size": self.grid_size,
            "reachable": self.reachable.round(4).tolist(),
            "objects": [o.to_dict() for o in self.objects],
            "extras": self.extras,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Scene":
        try:
            return cls(
                int(d["floorplan"]), d["room_type"], np.asarray(d["reachable"], dtype=np.float64),
                tuple(SceneObject.from_dict(o) for o in d["objects"]), d.get("source", "unknown"),
                float(d.get("grid_size", GRID_SIZE)), dict(d.get("extras") or {}),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise KgtoolError(f"scene record is malformed ({exc})") from None
