"""The simulator's configuration (camera, visibility, state lattice) and SAVN's state keys."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

import numpy as np

from kgtool.errors import KgtoolError
from kgtool.sim import camera as cam

SIM_VERSION = 1  # bump when the precomputation changes its results (invalidates stored arrays)


@dataclass(frozen=True)
class SimConfig:
    """Parameters of the simulator (camera, visibility, state lattice)."""

    # metres, floor-plane distance agent -> nearest point of the box (paper: 1.5; SAVN: 1.0)
    visibility_distance: float = 1.5
    image_size: int = 300  # side of the square image, in pixels, that boxes are given in
    fov: float = 90.0  # vertical (= horizontal) field of view, degrees; AI2-THOR's default fieldOfView
    camera_height: float = 1.5756  # camera above the floor, metres (iTHOR: agent centre 0.901 + camera 0.675)
    horizons: tuple[int, ...] = (0, 30)  # camera pitch values, degrees, ascending; positive looks down
    rotation_step: int = 45  # degrees per RotateLeft/RotateRight (45 or 90)
    sample_spacing: float = 0.25  # metres between an object's visibility points
    near: float = 0.05  # near clipping plane, metres
    occlusion: bool = True  # line-of-sight test against other boxes (False: frustum and distance only)
    occluder_min_size: float = 0.15  # metres: boxes whose largest side is smaller never block the view

    def __post_init__(self) -> None:
        if not (self.visibility_distance > 0):
            raise KgtoolError(f"visibility distance must be positive, got {self.visibility_distance}")
        if self.image_size < 1:
            raise KgtoolError(f"image size must be at least 1 pixel, got {self.image_size}")
        if not (0 < self.fov < 180):
            raise KgtoolError(f"field of view must be between 0 and 180 degrees, got {self.fov}")
        hs = tuple(int(h) for h in self.horizons)
        if not hs or list(hs) != sorted(set(hs)) or any(abs(h) >= 90 for h in hs):
            raise KgtoolError(f"horizons must be distinct ascending angles within (-90, 90), got {self.horizons}")
        object.__setattr__(self, "horizons", hs)
        if self.rotation_step not in (45, 90):
            raise KgtoolError(f"rotation step must be 45 or 90 degrees, got {self.rotation_step}")

    @property
    def rotations(self) -> tuple[int, ...]:
        return tuple(range(0, 360, self.rotation_step))

    @property
    def camera(self) -> cam.Camera:
        return cam.Camera(fov=self.fov, width=self.image_size, height=self.image_size, near=self.near)

    def key(self) -> str:
        """Canonical text of the configuration (with the simulator version), for caches and artifacts."""
        cached = self.__dict__.get("_key")
        if cached is None:
            cached = json.dumps({**asdict(self), "sim_version": SIM_VERSION}, sort_keys=True)
            object.__setattr__(self, "_key", cached)
        return cached


def format_state_key(x: float, z: float, rotation: int, horizon: int) -> str:
    """SAVN's state key: ``"-1.25|1.75|225|0"``."""
    x = 0.0 if abs(x) < 5e-3 else x
    z = 0.0 if abs(z) < 5e-3 else z
    return f"{x:.2f}|{z:.2f}|{int(rotation)}|{int(horizon)}"


def parse_state_key(key: str) -> tuple[float, float, int, int]:
    """``"-1.25|1.75|225|0"`` -> ``(-1.25, 1.75, 225, 0)``; KgtoolError when it is not a state key."""
    parts = str(key).split("|")
    try:
        if len(parts) != 4:
            raise ValueError
        x, z = float(parts[0]), float(parts[1])
        rot, hor = float(parts[2]), float(parts[3])
        if not (np.isfinite([x, z, rot, hor]).all() and rot == int(rot) and hor == int(hor)):
            raise ValueError
    except ValueError:
        raise KgtoolError(f"{key!r} is not a state key "
                          "(expected x|z|rotation|horizon, e.g. -1.25|1.75|225|0)") from None
    return x, z, int(rot) % 360, int(hor)
