"""Egocentric RGB frames of simulator scenes: the room shell and the objects as shaded boxes.

The frame of a state is drawn with the simulator's own camera (:mod:`kgtool.sim.camera`: the same pose
convention, the same pinhole intrinsics, the same pixel grid), so an object the simulator reports visible at
box ``(x1, y1, x2, y2)`` is drawn inside that box.

Method: one ray per pixel centre. The room shell (floor, four walls, ceiling) is the inside of an
axis-aligned box, so every ray's exit point is found in closed form. Each object box is first projected with
:func:`kgtool.sim.camera.project_box_corners`; only the rays inside that image rectangle are slab-tested
against it, and a depth buffer keeps the nearest hit. The work per frame is therefore proportional to the
area the objects cover, not to pixels x objects.

Shading: a per-type base colour (stable across scenes and runs, derived from the type name), times a factor
per face orientation (tops brightest), times a mild falloff with distance; the floor carries a 0.5 m checker
so that moves change the image even in empty parts of a room.
"""

from __future__ import annotations

import colorsys
import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from kgtool.errors import KgtoolError
from kgtool.figures import pyplot
from kgtool.scenes.model import Scene
from kgtool.sim.camera import Camera, box_corners, camera_basis, project_box_corners
from kgtool.sim.world import SEE_THROUGH

#: Smallest frame the renderer draws (pixels per side).
MIN_RESOLUTION = 8
DEFAULT_RESOLUTION = 300
WALL_HEIGHT = 2.6  # metres, when the scene does not say
SHELL_MARGIN = 0.35  # metres between the outermost reachable cell centre and a wall, when not given

FLOOR_RGB = np.array([0.55, 0.47, 0.38])
WALL_RGB = np.array([0.86, 0.84, 0.78])
CEILING_RGB = np.array([0.95, 0.95, 0.95])
# Face shading: index = 2 * axis + (1 if the face normal points to +axis); x faces, y faces, z faces.
FACE_SHADE = np.array([0.78, 0.78, 0.50, 1.00, 0.64, 0.64])
SHELL_ID = -1


def type_colour(object_type: str) -> np.ndarray:
    """A stable RGB colour in [0, 1] for an object type (hue from a hash of the name)."""
    digest = hashlib.sha256(object_type.encode()).digest()
    hue = digest[0] / 255.0
    sat = 0.55 + 0.4 * digest[1] / 255.0
    val = 0.55 + 0.4 * digest[2] / 255.0
    return np.array(colorsys.hsv_to_rgb(hue, sat, val))


@dataclass(frozen=True)
class Pose:
    """Camera pose: agent position on the floor, yaw and pitch in degrees, camera height in metres."""

    x: float
    z: float
    rotation: float
    horizon: float
    height: float  # camera y in world coordinates (floor height + camera height)

    @classmethod
    def from_state_key(cls, key: str, camera_height: float) -> "Pose":
        """Parse a SAVN state key ``"x|z|rotation|horizon"``."""
        parts = key.split("|")
        if len(parts) != 4:
            raise KgtoolError(f"state key {key!r} is not x|z|rotation|horizon")
        try:
            x, z, rot, hor = (float(p) for p in parts)
        except ValueError:
            raise KgtoolError(f"state key {key!r} is not x|z|rotation|horizon") from None
        return cls(x, z, rot, hor, camera_height)


def room_shell(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) corners of the room's inside box: from ``scene.extras['room_bounds']`` (the built-in
    generator's ``[x_min, x_max, z_min, z_max]``) or ``scene.extras['bounds']`` (``{"x": [..], "z": [..]}``)
    when the scene gives them, else the reachable grid plus a margin; widened to enclose every object. The
    floor is at ``extras['floor_y']`` (0), the height ``extras['wall_height']`` (2.6 m)."""
    ex = scene.extras or {}
    lo_xz = hi_xz = None
    rb, bounds = ex.get("room_bounds"), ex.get("bounds")
    if isinstance(rb, (list, tuple)) and len(rb) == 4:
        lo_xz = np.array([rb[0], rb[2]], float)
        hi_xz = np.array([rb[1], rb[3]], float)
    elif isinstance(bounds, dict) and "x" in bounds and "z" in bounds:
        lo_xz = np.array([min(bounds["x"]), min(bounds["z"])], float)
        hi_xz = np.array([max(bounds["x"]), max(bounds["z"])], float)
    if lo_xz is None or hi_xz is None:  # both or neither
        lo_xz = scene.reachable.min(axis=0) - SHELL_MARGIN
        hi_xz = scene.reachable.max(axis=0) + SHELL_MARGIN
    floor_y = float(ex.get("floor_y", 0.0))
    height = float(ex.get("wall_height") or WALL_HEIGHT)
    if scene.objects:
        c = np.array([o.center for o in scene.objects])
        s = np.array([o.size for o in scene.objects]) / 2
        lo_xz = np.minimum(lo_xz, (c - s)[:, [0, 2]].min(axis=0) - 0.01)
        hi_xz = np.maximum(hi_xz, (c + s)[:, [0, 2]].max(axis=0) + 0.01)
        height = max(height, float((c + s)[:, 1].max()) - floor_y + 0.05)
    lo = np.array([lo_xz[0], floor_y, lo_xz[1]])
    hi = np.array([hi_xz[0], floor_y + height, hi_xz[1]])
    return lo, hi


class Renderer:
    """Draws frames of one scene at one resolution; reuse it for every state of that scene."""

    def __init__(self, scene: Scene, resolution: int = DEFAULT_RESOLUTION, fov: float = 90.0,
                 camera_y: float = 1.5756, near: float = 0.05):
        if int(resolution) < MIN_RESOLUTION:
            raise KgtoolError(f"resolution {resolution} is below the renderer's minimum of {MIN_RESOLUTION} px")
        self.scene = scene
        self.camera = Camera(fov=fov, width=int(resolution), height=int(resolution), near=near)
        self.camera_y = float(camera_y)
        r = int(resolution)
        f = self.camera.focal
        u = (np.arange(r) + 0.5 - r / 2.0) / f
        v = -(np.arange(r) + 0.5 - r / 2.0) / f
        cam_dirs = np.stack(np.broadcast_arrays(u[None, :], v[:, None], np.ones((r, r))), axis=-1)
        self._cam_dirs_flat = cam_dirs.reshape(-1, 3).astype(np.float32)
        self._dir_norm = np.linalg.norm(self._cam_dirs_flat, axis=1)
        self.shell_lo, self.shell_hi = room_shell(scene)
        objs = scene.objects
        self.n_objects = len(objs)
        centers = [o.center for o in objs]
        sizes = [o.size for o in objs]
        walls = (scene.extras or {}).get("occluders") or []
        for w in walls:  # wall boxes of the shell (the simulator's occluders), drawn in the wall colour
            centers.append(tuple(w["center"]))
            sizes.append(tuple(w["size"]))
        self._centers = np.array(centers, float).reshape(-1, 3)
        self._sizes = np.array(sizes, float).reshape(-1, 3)
        self._lo = self._centers - self._sizes / 2
        self._hi = self._centers + self._sizes / 2
        self._corners = box_corners(self._centers, self._sizes) if len(centers) else np.zeros((0, 8, 3))
        # wall boxes that lie outside the shell's inside box are hidden by the shell itself: never test them
        outside = np.any((self._lo >= self.shell_hi - 1e-6) | (self._hi <= self.shell_lo + 1e-6), axis=1)
        self._skip = np.zeros(len(self._lo), dtype=bool)
        self._skip[self.n_objects:] = outside[self.n_objects:]
        self._see_through = np.array([o.type in SEE_THROUGH for o in objs] + [False] * len(walls), dtype=bool)
        colours = np.array([type_colour(o.type) for o in objs] + [WALL_RGB] * len(walls)).reshape(-1, 3)
        shell_palette = np.array([FLOOR_RGB, FLOOR_RGB * 0.85, WALL_RGB * 0.92, WALL_RGB * 0.8, CEILING_RGB])
        box_palette = (colours[:, None, :] * FACE_SHADE[None, :, None]).reshape(-1, 3)
        self._palette = np.clip(np.concatenate([shell_palette, box_palette]), 0.0, 1.0).astype(np.float32)

    @classmethod
    def for_world(cls, world, resolution: int = DEFAULT_RESOLUTION) -> "Renderer":
        """A renderer with the simulator's camera of ``world`` (field of view, camera height, near plane)."""
        cfg = world.config
        return cls(world.scene, resolution, fov=cfg.fov, camera_y=world.camera_y, near=cfg.near)

    def pose_of_state(self, world, state: int) -> "Pose":
        x, y, z, rotation, horizon = world.pose(state)
        return Pose(x, z, rotation, horizon, y)

    @property
    def resolution(self) -> int:
        return self.camera.width

    def pose(self, state_key: str) -> Pose:
        return Pose.from_state_key(state_key, self.camera_y)

    def render(self, pose: Pose, return_ids: bool = False):
        """uint8 (R, R, 3) RGB frame of a pose; with ``return_ids`` also int32 (R, R) object index per pixel
        (index into ``scene.objects``, -1 for floor, walls and ceiling)."""
        r = self.resolution
        basis = camera_basis(pose.rotation, pose.horizon)
        origin = np.array([pose.x, pose.height, pose.z])
        dirs = self._cam_dirs_flat @ basis.astype(np.float32)  # (P, 3) world directions, camera-depth units
        # 1/direction per axis, with a tiny direction in place of 0: a ray parallel to a slab then gets huge
        # finite distances of the right sign instead of inf and 0 * inf = NaN
        safe = np.where(np.abs(dirs) < 1e-12, np.float32(1e-12), dirs)
        inv = 1.0 / safe
        inv_axes = tuple(np.ascontiguousarray(inv[:, a]) for a in range(3))
        # --- room shell: exit distance of the inside box along each axis (1-D arrays per axis) ---
        t_shell = []
        for ax_i in range(3):
            d = dirs[:, ax_i]
            hi_d = np.float32(self.shell_hi[ax_i] - origin[ax_i])
            lo_d = np.float32(self.shell_lo[ax_i] - origin[ax_i])
            t = np.where(d > 0, hi_d, lo_d) * inv_axes[ax_i]
            t[t < 0] = np.inf  # a camera outside the shell on this axis: no exit through it
            t_shell.append(t)
        tx, ty, tz = t_shell
        depth = np.minimum(np.minimum(tx, ty), tz)
        # material per pixel: 0 floor, 1 floor (dark checker square), 2 wall facing x, 3 wall facing z,
        # 4 ceiling, 5 + 6 k + face for box k
        material = np.where(ty <= np.minimum(tx, tz), np.where(dirs[:, 1] > 0, 4, 0),
                            np.where(tx <= tz, 2, 3)).astype(np.int32)
        floor = material == 0
        if floor.any():
            hx = origin[0] + dirs[floor, 0] * depth[floor]
            hz = origin[2] + dirs[floor, 2] * depth[floor]
            material[np.flatnonzero(floor)[(np.floor(hx / 0.5) + np.floor(hz / 0.5)) % 2 == 0]] = 1
        # --- objects: slab test inside each projected rectangle, nearest hit wins ---
        if len(self._corners):
            cam_corners = (self._corners - origin) @ basis.T
            rects, ok = project_box_corners(cam_corners, self.camera)
            inside = np.all((origin >= self._lo) & (origin <= self._hi), axis=1)
            near = self.camera.near
            drawable = ok & ~inside & ~self._skip
            for k in np.flatnonzero(drawable & ~self._see_through):
                pix, t_enter, ax = self._slab(k, rects[k], origin, inv_axes, near)
                hit = t_enter < depth[pix]
                if not hit.any():
                    continue
                ph = pix[hit]
                depth[ph] = t_enter[hit]
                axh = ax[hit]
                # the face entered faces the ray: its normal points against the ray on that axis
                material[ph] = 5 + 6 * k + 2 * axh + (dirs[ph, axh] < 0)
        falloff = np.float32(1.0) / (np.float32(1.0) + np.float32(0.06) * depth * self._dir_norm)
        rgb = self._palette[material] * falloff[:, None]
        if len(self._corners):
            # see-through boxes (glass, windows): never hide what is behind them, tint it
            for k in np.flatnonzero(drawable & self._see_through):
                pix, t_enter, ax = self._slab(k, rects[k], origin, inv_axes, self.camera.near)
                hit = t_enter < depth[pix]
                ph = pix[hit]
                tint = self._palette[5 + 6 * k + 2 * ax[hit] + (dirs[ph, ax[hit]] < 0)]
                rgb[ph] = 0.65 * rgb[ph] + 0.35 * tint
        frame = (rgb * np.float32(255.0) + np.float32(0.5)).astype(np.uint8).reshape(r, r, 3)  # rgb <= 1
        if return_ids:
            ids = np.where(material >= 5, (material - 5) // 6, SHELL_ID).astype(np.int32)
            ids[ids >= self.n_objects] = SHELL_ID  # wall boxes belong to the shell
            return frame, ids.reshape(r, r)
        return frame

    def _slab(self, k: int | np.integer, rect, origin, inv, near):
        """Rays inside box k's image rectangle that hit it: (pixel indices, entry distance, entry axis).

        ``inv`` is a tuple of three contiguous per-axis arrays of 1/direction (never infinite, see render).
        """
        r = self.resolution
        x1, y1, x2, y2 = rect
        c0, c1 = int(x1), min(r, int(np.ceil(x2)))
        r0, r1 = int(y1), min(r, int(np.ceil(y2)))
        if c1 <= c0 or r1 <= r0:
            return np.zeros(0, np.int64), np.zeros(0, np.float32), np.zeros(0, np.int64)
        if c0 == 0 and c1 == r:
            pix = np.arange(r0 * r, r1 * r)
        else:
            pix = (np.arange(r0, r1)[:, None] * r + np.arange(c0, c1)[None, :]).ravel()
        lo = (self._lo[k] - origin).astype(np.float32)
        hi = (self._hi[k] - origin).astype(np.float32)
        t_in = []
        t_out = None
        for axis in range(3):
            ia = inv[axis][pix]
            t1 = lo[axis] * ia
            t2 = hi[axis] * ia
            t_in.append(np.minimum(t1, t2))
            m = np.maximum(t1, t2)
            t_out = m if t_out is None else np.minimum(t_out, m)
        tx, ty, tz = t_in
        t_enter = np.maximum(np.maximum(tx, ty), tz)
        hit = (t_enter <= t_out) & (t_enter > near)
        ax = np.where(tz >= np.maximum(tx, ty), 2, np.where(ty >= tx, 1, 0))
        return pix[hit], t_enter[hit], ax[hit]

    def render_world_states(self, world, states: Sequence[int] | np.ndarray) -> np.ndarray:
        """uint8 (len(states), R, R, 3) frames of states (indices into ``world.states``)."""
        r = self.resolution
        out = np.empty((len(states), r, r, 3), dtype=np.uint8)
        for i, s in enumerate(states):
            out[i] = self.render(self.pose_of_state(world, int(s)))
        return out




def write_png(frame: np.ndarray, path: Path) -> Path:
    """Write a uint8 (H, W, 3) image to a PNG file (matplotlib's writer; no extra dependency)."""
    path = Path(path)
    if path.parent and not path.parent.exists():
        raise KgtoolError(f"{path.parent}: folder does not exist")
    pyplot().imsave(path, np.ascontiguousarray(frame))
    return path
