"""The pinhole camera of the navigation simulator: pose -> camera frame, projection, frustum, line of sight.

Conventions (AI2-THOR's, left-handed Unity world, metres):

* World axes: ``x`` and ``z`` span the floor, ``y`` points up.
* Rotation (yaw, degrees) turns about ``y``: rotation 0 faces ``+z``, 90 faces ``+x``, 180 faces ``-z``,
  270 faces ``-x`` (``RotateRight`` adds to it).
* Horizon (pitch, degrees) is positive when looking *down* (``LookDown`` adds 30), negative looking up.
* Camera frame: ``x`` to the right of the image, ``y`` up in the image, ``z`` forward (depth).
* Pixels: ``u`` from the left edge, ``v`` from the top edge, continuous, ``[0, W] x [0, H]``; the field of
  view is the vertical one (Unity's ``fieldOfView``); images are square by default, so it is also the
  horizontal one.

Everything works on arrays of points, so the renderer can project arbitrary 3-D geometry with
:func:`project_points` and the visibility code can test thousands of rays at once with
:func:`segments_blocked`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# The 12 edges of a box, as pairs of indices into box_corners' 8 corners.
BOX_EDGES = np.array(
    [[0, 1], [2, 3], [4, 5], [6, 7],  # along z
     [0, 2], [1, 3], [4, 6], [5, 7],  # along y
     [0, 4], [1, 5], [2, 6], [3, 7]],  # along x
    dtype=np.int64,
)


@dataclass(frozen=True)
class Camera:
    """Intrinsics of the simulated camera."""

    fov: float = 90.0  # vertical field of view in degrees (AI2-THOR's default fieldOfView)
    width: int = 300  # image width in pixels
    height: int = 300  # image height in pixels
    near: float = 0.05  # near clipping plane in metres; points closer than this are not in view

    @property
    def focal(self) -> float:
        """Focal length in pixels (from the vertical field of view)."""
        return (self.height / 2.0) / math.tan(math.radians(self.fov) / 2.0)

    @property
    def tan_half_x(self) -> float:
        """tan of half the horizontal field of view."""
        return (self.width / 2.0) / self.focal

    @property
    def tan_half_y(self) -> float:
        """tan of half the vertical field of view."""
        return math.tan(math.radians(self.fov) / 2.0)


def camera_basis(rotation: float, horizon: float) -> np.ndarray:
    """(3, 3) matrix whose rows are the camera's right, up and forward unit vectors in world coordinates."""
    yaw = math.radians(rotation)
    pitch = math.radians(horizon)
    sy, cy = math.sin(yaw), math.cos(yaw)
    sp, cp = math.sin(pitch), math.cos(pitch)
    right = (cy, 0.0, -sy)
    up = (sy * sp, cp, cy * sp)
    forward = (sy * cp, -sp, cy * cp)
    return np.array([right, up, forward], dtype=np.float64)


def camera_bases(rotations: np.ndarray, horizons: np.ndarray) -> np.ndarray:
    """(n, 3, 3) camera bases (rows right, up, forward) for arrays of rotations and horizons (degrees)."""
    yaw = np.radians(np.asarray(rotations, dtype=np.float64))
    pitch = np.radians(np.asarray(horizons, dtype=np.float64))
    sy, cy, sp, cp = np.sin(yaw), np.cos(yaw), np.sin(pitch), np.cos(pitch)
    zero = np.zeros_like(sy)
    right = np.stack([cy, zero, -sy], axis=-1)
    up = np.stack([sy * sp, cp, cy * sp], axis=-1)
    forward = np.stack([sy * cp, -sp, cy * cp], axis=-1)
    return np.stack([right, up, forward], axis=-2)


def world_to_camera(points: np.ndarray, position: np.ndarray, rotation: float, horizon: float) -> np.ndarray:
    """Points (..., 3) in world coordinates -> camera coordinates (x right, y up, z forward)."""
    basis = camera_basis(rotation, horizon)
    return (np.asarray(points, dtype=np.float64) - np.asarray(position, dtype=np.float64)) @ basis.T


def project_camera_points(cam_points: np.ndarray, camera: Camera) -> np.ndarray:
    """Camera-frame points (..., 3) -> pixels (..., 2) as (u, v). Points at or behind the camera give NaN."""
    p = np.asarray(cam_points, dtype=np.float64)
    z = p[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(z > 0, 1.0 / z, np.nan)
    f = camera.focal
    u = camera.width / 2.0 + f * p[..., 0] * inv
    v = camera.height / 2.0 - f * p[..., 1] * inv
    return np.stack([u, v], axis=-1)


def project_points(points: np.ndarray, position, rotation: float, horizon: float,
                   camera: Camera = Camera()) -> tuple[np.ndarray, np.ndarray]:
    """Project world points (..., 3) seen from a pose to pixels.

    Returns ``(uv, depth)``: ``uv`` (..., 2) pixel coordinates (NaN for points at or behind the camera, and
    possibly outside the image for points outside the frustum) and ``depth`` (...,) the distance along the
    viewing direction.
    """
    cam = world_to_camera(points, position, rotation, horizon)
    return project_camera_points(cam, camera), cam[..., 2]


def in_frustum(cam_points: np.ndarray, camera: Camera) -> np.ndarray:
    """Bool (...,): camera-frame points strictly inside the view frustum (in front of the near plane)."""
    p = np.asarray(cam_points, dtype=np.float64)
    z = p[..., 2]
    return ((z > camera.near) & (np.abs(p[..., 0]) < z * camera.tan_half_x)
            & (np.abs(p[..., 1]) < z * camera.tan_half_y))


def box_corners(center, size) -> np.ndarray:
    """(..., 8, 3) corners of axis-aligned boxes; corner k has bit 2 = +x, bit 1 = +y, bit 0 = +z."""
    c = np.asarray(center, dtype=np.float64)
    h = np.asarray(size, dtype=np.float64) / 2.0
    signs = np.array([[(k >> 2) & 1, (k >> 1) & 1, k & 1] for k in range(8)], dtype=np.float64) * 2 - 1
    return c[..., None, :] + signs * h[..., None, :]


def project_box_corners(cam_corners: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Image boxes of boxes given by their 8 corners in the camera frame, (n, 8, 3).

    The box is clipped against the near plane first (edges crossing it contribute their crossing point), so
    boxes partly behind the camera project correctly; the result is then clipped to the image. Returns
    ``(boxes, ok)``: float64 (n, 4) ``x1, y1, x2, y2`` and bool (n,) where the clipped box has positive area.
    """
    c = np.asarray(cam_corners, dtype=np.float64).reshape(-1, 8, 3)
    n = len(c)
    near = camera.near
    z = c[..., 2]
    front = z >= near  # (n, 8)
    a = c[:, BOX_EDGES[:, 0]]  # (n, 12, 3)
    b = c[:, BOX_EDGES[:, 1]]
    za, zb = a[..., 2], b[..., 2]
    crosses = (za - near) * (zb - near) < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(crosses, (near - za) / (zb - za), 0.0)
    cross_pts = a + t[..., None] * (b - a)
    cross_pts[..., 2] = near
    pts = np.concatenate([c, cross_pts], axis=1)  # (n, 20, 3)
    valid = np.concatenate([front, crosses], axis=1)
    uv = project_camera_points(np.where(valid[..., None], pts, 1.0), camera)
    inf = np.inf
    u_min = np.where(valid, uv[..., 0], inf).min(axis=1)
    v_min = np.where(valid, uv[..., 1], inf).min(axis=1)
    u_max = np.where(valid, uv[..., 0], -inf).max(axis=1)
    v_max = np.where(valid, uv[..., 1], -inf).max(axis=1)
    boxes = np.stack([
        np.clip(u_min, 0, camera.width), np.clip(v_min, 0, camera.height),
        np.clip(u_max, 0, camera.width), np.clip(v_max, 0, camera.height),
    ], axis=-1) if n else np.zeros((0, 4))
    ok = (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1]) & valid.any(axis=1) if n else np.zeros(0, bool)
    boxes[~ok] = 0.0
    return boxes, ok


def project_box(center, size, position, rotation: float, horizon: float,
                camera: Camera = Camera()) -> tuple[float, float, float, float] | None:
    """Image box ``(x1, y1, x2, y2)`` of one axis-aligned 3-D box seen from a pose, or None when off-image."""
    corners = world_to_camera(box_corners(center, size), position, rotation, horizon)
    boxes, ok = project_box_corners(corners[None], camera)
    if not ok[0]:
        return None
    return tuple(float(v) for v in boxes[0])  # type: ignore[return-value]


def sample_points(center, size, spacing: float = 0.25, shrink: float = 0.9, max_per_axis: int = 5) -> np.ndarray:
    """Visibility points of a box: its centre and a grid over its surface, pulled inwards by ``shrink``.

    Each axis gets ``ceil(extent / spacing) + 1`` positions (2 to ``max_per_axis``) spanning ``shrink`` of the
    extent; the points kept are the grid points on the (shrunken) surface plus the centre. A small box gives
    its 8 shrunken corners and its centre (9 points); a 3 m counter slab gives 31. Pulling the points
    in keeps them off the faces of the boxes they rest on.
    """
    c = np.asarray(center, dtype=np.float64)
    s = np.asarray(size, dtype=np.float64)
    axes = []
    for extent in s:
        k = int(min(max_per_axis, max(2, math.ceil(extent / spacing) + 1)))
        axes.append(np.linspace(-0.5, 0.5, k) * shrink * extent)
    gx, gy, gz = np.meshgrid(*axes, indexing="ij")
    on_surface = np.zeros(gx.shape, dtype=bool)
    on_surface[[0, -1], :, :] = True
    on_surface[:, [0, -1], :] = True
    on_surface[:, :, [0, -1]] = True
    offsets = np.stack([gx[on_surface], gy[on_surface], gz[on_surface]], axis=-1)
    return np.concatenate([c[None], c + offsets], axis=0)


def segments_blocked(origin: np.ndarray, points: np.ndarray, box_min: np.ndarray, box_max: np.ndarray,
                     eps: float = 1e-9) -> np.ndarray:
    """Bool (P, B): does the segment ``origin -> points[p]`` pass through box ``b`` (slab test)?

    A box blocks only when the segment enters *and* leaves it strictly between its two ends: a box that
    contains the origin (the camera) or the end point itself does not block here (the caller decides about
    closed containers with :func:`points_inside`).
    """
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    lo_all = np.asarray(box_min, dtype=np.float64).reshape(-1, 3)
    hi_all = np.asarray(box_max, dtype=np.float64).reshape(-1, 3)
    out = np.zeros((len(pts), len(lo_all)), dtype=bool)
    if out.size == 0:
        return out
    # broad phase: the segment's bounding box must overlap the box
    seg_lo, seg_hi = np.minimum(pts, o), np.maximum(pts, o)
    overlap = ((seg_lo[:, None, 0] <= hi_all[None, :, 0]) & (seg_hi[:, None, 0] >= lo_all[None, :, 0])
               & (seg_lo[:, None, 2] <= hi_all[None, :, 2]) & (seg_hi[:, None, 2] >= lo_all[None, :, 2])
               & (seg_lo[:, None, 1] <= hi_all[None, :, 1]) & (seg_hi[:, None, 1] >= lo_all[None, :, 1]))
    pi, bi = np.nonzero(overlap)
    if pi.size == 0:
        return out
    d = pts[pi] - o  # (n, 3)
    lo, hi = lo_all[bi], hi_all[bi]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (lo - o) * inv
        t2 = (hi - o) * inv
    # axis-parallel segments: inside the slab -> (-inf, inf); outside -> empty
    parallel = np.abs(d) < eps
    inside_slab = (o >= lo) & (o <= hi)
    tmin = np.where(parallel, np.where(inside_slab, -np.inf, np.inf), np.minimum(t1, t2))
    tmax = np.where(parallel, np.where(inside_slab, np.inf, -np.inf), np.maximum(t1, t2))
    t_enter = tmin.max(axis=-1)
    t_exit = tmax.min(axis=-1)
    out[pi, bi] = (t_enter < t_exit) & (t_enter > 0.0) & (t_exit < 1.0)
    return out


def points_inside(points: np.ndarray, box_min: np.ndarray, box_max: np.ndarray) -> np.ndarray:
    """Bool (P, B): point p lies inside (or on) box b."""
    p = np.asarray(points, dtype=np.float64)[:, None, :]
    return np.all((p >= box_min[None]) & (p <= box_max[None]), axis=-1)


def horizontal_distance_to_boxes(xz: np.ndarray, box_min: np.ndarray, box_max: np.ndarray) -> np.ndarray:
    """(K, B): distance on the floor plane from positions (K, 2) to the nearest point of each box's footprint.

    This is AI2-THOR's visibility range test: it collects the objects whose colliders overlap a vertical
    capsule of radius ``visibilityDistance`` around the agent.
    """
    p = np.asarray(xz, dtype=np.float64)[:, None, :]
    lo = np.asarray(box_min, dtype=np.float64)[None][..., [0, 2]]
    hi = np.asarray(box_max, dtype=np.float64)[None][..., [0, 2]]
    gap = np.maximum(np.maximum(lo - p, p - hi), 0.0)
    return np.sqrt((gap ** 2).sum(axis=-1))
