"""What is visible from every state of a world, and the 2-D boxes (precomputed once per scene and config).

Visibility (AI2-THOR's rule, on boxes): an object is visible from a state when

1. its box lies within ``visibility_distance`` of the agent, measured on the floor plane from the agent's
   (x, z) to the nearest point of the box's footprint (AI2-THOR collects candidates with a vertical capsule
   of radius ``visibilityDistance`` around the agent), and
2. at least one of its visibility points (:func:`kgtool.sim.camera.sample_points`: the centre and a grid over
   the box surface) is inside the camera's view frustum, and the segment from the camera to that point
   passes through no other object's box (nor a wall box from ``scene.extras["occluders"]``). See-through
   types (:data:`SEE_THROUGH`) never block; an object whose centre is inside a closed container
   (:data:`CLOSED_CONTAINERS`: fridge, cabinet, drawer, ...) is hidden unless the camera is inside it too.

Its box is the projection of its whole 3-D box, clipped to the near plane and to the image.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from kgtool.actions import MOVE_AHEAD
from kgtool.errors import KgtoolError
from kgtool.sim import camera as cam
from kgtool.sim.config import format_state_key, parse_state_key

# Types whose boxes never block the line of sight (AI2-THOR's CanSeeThrough objects).
SEE_THROUGH = frozenset({"ShowerGlass", "ShowerDoor", "Window", "Glassbottle"})
# Closed receptacles: what is inside them (their box holds its centre) is hidden, as with closed doors.
CLOSED_CONTAINERS = frozenset({"Fridge", "Cabinet", "Drawer", "Microwave", "Safe", "Box"})


def compute_visibility(world: Any) -> None:
    """Fill ``world.visible_ptr/obj/box`` from the scene's boxes (the rule in the module docstring).

    One call per cell of the agent, each a few array operations over the points near it
    (benchmarks/scenes_generate.py times it against a naive per-state baseline)."""
    cfg = world.config
    n_obj = len(world.objects)
    S = world.n_states
    centers, sizes = world._object_arrays()
    box_min, box_max = centers - sizes / 2, centers + sizes / 2
    types = [o.type for o in world.objects]
    points, owner = _visibility_points(centers, sizes, cfg.sample_spacing)
    occ_min, occ_max, occ_obj = _occluders(world, types, sizes, box_min, box_max)
    bases = cam.camera_bases(
        np.repeat(np.array(cfg.rotations, dtype=np.float64), len(cfg.horizons)),
        np.tile(np.array(cfg.horizons, dtype=np.float64), len(cfg.rotations)),
    )  # (O, 3, 3), orientation o = rot_index * n_hor + hor_index
    g = _Geometry(
        points=points, owner=owner, box_min=box_min, box_max=box_max,
        container_of=_containers(types, centers, sizes, box_min, box_max),
        occ_min=occ_min, occ_max=occ_max, occ_obj=occ_obj,
        dist=(cam.horizontal_distance_to_boxes(world.cell_xz, box_min, box_max) if n_obj
              else np.zeros((len(world.cell_xz), 0))),
        occ_dist=cam.horizontal_distance_to_boxes(world.cell_xz, occ_min, occ_max) if len(occ_min) else None,
        bases_t=np.ascontiguousarray(bases.transpose(0, 2, 1)), n_orient=world.n_orientations, cy=world.camera_y,
    )
    out_state: list[np.ndarray] = []
    out_obj: list[np.ndarray] = []
    for k in range(len(world.cell_xz)):
        seen = _visible_from_cell(world, g, k)
        if seen is not None:
            out_state.append(seen[0])
            out_obj.append(seen[1])
    if out_state:
        st = np.concatenate(out_state).astype(np.int64)
        ob = np.concatenate(out_obj).astype(np.int32)
        order = np.lexsort((ob, st))
        st, ob = st[order], ob[order]
        corners = cam.box_corners(centers, sizes) if n_obj else np.zeros((0, 8, 3))
        bx = _boxes(world, st, ob, corners, g)
    else:
        st, ob, bx = np.zeros(0, np.int64), np.zeros(0, np.int32), np.zeros((0, 4), np.float32)
    world.visible_ptr = np.zeros(S + 1, dtype=np.int64)
    np.cumsum(np.bincount(st, minlength=S), out=world.visible_ptr[1:])
    world.visible_obj = ob
    world.visible_box = bx


@dataclass
class _Geometry:
    """The scene's arrays every cell's visibility test reads."""

    points: np.ndarray  # (P, 3) visibility points of every object
    owner: np.ndarray  # (P,) the object each point belongs to
    box_min: np.ndarray  # (N, 3) object boxes
    box_max: np.ndarray
    container_of: list[list[int]]  # per object, the closed containers that hold it
    occ_min: np.ndarray  # (M, 3) occluder boxes: opaque objects, then walls
    occ_max: np.ndarray
    occ_obj: np.ndarray  # (M,) the object of each occluder (-1: a wall)
    dist: np.ndarray  # (cells, N) floor-plane distance from each cell to each object's box
    occ_dist: np.ndarray | None  # (cells, M) the same to each occluder (None without occluders)
    bases_t: np.ndarray  # (O, 3, 3) camera bases, transposed, one per orientation
    n_orient: int
    cy: float  # the camera's height


def _visibility_points(centers: np.ndarray, sizes: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Every object's visibility points, concatenated, and the index of the object each belongs to."""
    pts_list, owner_list = [], []
    for i in range(len(centers)):
        p = cam.sample_points(centers[i], sizes[i], spacing=spacing)
        pts_list.append(p)
        owner_list.append(np.full(len(p), i, dtype=np.int64))
    points = np.concatenate(pts_list) if pts_list else np.zeros((0, 3))
    owner = np.concatenate(owner_list) if owner_list else np.zeros(0, dtype=np.int64)
    return points, owner


def _occluders(world: Any, types: list[str], sizes: np.ndarray, box_min: np.ndarray,
               box_max: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The boxes that block the line of sight: objects that are not see-through (and not too small), plus the
    room shell's wall boxes; with the object of each (-1 for a wall)."""
    cfg = world.config
    occ_obj = np.array([i for i, t in enumerate(types)
                        if t not in SEE_THROUGH and max(sizes[i]) >= cfg.occluder_min_size], dtype=np.int64)
    occ_min, occ_max = box_min[occ_obj], box_max[occ_obj]
    walls = world.scene.extras.get("occluders") or []
    if walls:
        wc = np.array([w["center"] for w in walls], dtype=np.float64)
        ws = np.array([w["size"] for w in walls], dtype=np.float64)
        occ_min = np.concatenate([occ_min, wc - ws / 2])
        occ_max = np.concatenate([occ_max, wc + ws / 2])
        occ_obj = np.concatenate([occ_obj, np.full(len(wc), -1, dtype=np.int64)])
    return occ_min, occ_max, occ_obj


def _containers(types: list[str], centers: np.ndarray, sizes: np.ndarray, box_min: np.ndarray,
                box_max: np.ndarray) -> list[list[int]]:
    """Per object, the closed containers whose box holds its centre (and which are larger than it)."""
    n_obj = len(types)
    container_of: list[list[int]] = [[] for _ in range(n_obj)]
    vol = sizes.prod(axis=1) if n_obj else np.zeros(0)
    for j in range(n_obj):
        if types[j] not in CLOSED_CONTAINERS:
            continue
        inside = np.all((centers >= box_min[j]) & (centers <= box_max[j]), axis=1)
        for inner in np.flatnonzero(inside):
            if inner != j and types[inner] not in CLOSED_CONTAINERS and vol[inner] < vol[j]:
                container_of[inner].append(j)
    return container_of


def _visible_from_cell(world: Any, g: _Geometry, k: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(state, object) pairs visible from cell ``k``'s orientations, as two arrays; None when there are none."""
    cfg = world.config
    cand = np.flatnonzero(g.dist[k] <= cfg.visibility_distance)
    if cand.size == 0:
        return None
    origin = np.array([world.cell_xz[k, 0], g.cy, world.cell_xz[k, 1]])
    in_cand = np.zeros(len(g.dist[k]), dtype=bool)
    in_cand[cand] = True
    sel = in_cand[g.owner]
    # points outside every frustum's vertical range (elevation beyond the pitch +- half the field of
    # view) can never be seen from this cell: drop them before the line-of-sight test
    rel_all = g.points[sel] - origin
    elev = np.degrees(np.arctan2(rel_all[:, 1], np.hypot(rel_all[:, 0], rel_all[:, 2])))
    h_min, h_max = min(cfg.horizons), max(cfg.horizons)
    sel[sel] = (elev < -h_min + cfg.fov / 2) & (elev > -h_max - cfg.fov / 2)
    q, q_owner = g.points[sel], g.owner[sel]
    if len(q) == 0:
        return None
    ok = np.ones(len(q), dtype=bool)
    # contents of closed containers: hidden unless the camera is inside the container
    for ci in cand:
        for j in g.container_of[ci]:
            if not np.all((origin >= g.box_min[j]) & (origin <= g.box_max[j])):
                ok[q_owner == ci] = False
    if cfg.occlusion and g.occ_dist is not None and ok.any():
        reach = np.sqrt(((q[:, [0, 2]] - origin[[0, 2]]) ** 2).sum(axis=1)).max()
        near_occ = np.flatnonzero(g.occ_dist[k] <= reach)
        if near_occ.size:
            idx_ok = np.flatnonzero(ok)
            blocked = cam.segments_blocked(origin, q[idx_ok], g.occ_min[near_occ], g.occ_max[near_occ])
            # an object never occludes itself
            blocked &= g.occ_obj[near_occ][None, :] != q_owner[idx_ok][:, None]
            ok[idx_ok[blocked.any(axis=1)]] = False
    if not ok.any():
        return None
    q, q_owner = q[ok], q_owner[ok]
    local = np.searchsorted(cand, q_owner)
    rel = q - origin
    cam_pts = np.matmul(rel[None], g.bases_t)  # (O, P, 3)
    inview = cam.in_frustum(cam_pts, cfg.camera)  # (O, P)
    vis = np.zeros((g.n_orient, len(cand)), dtype=bool)
    oi, pi = np.nonzero(inview)
    vis[oi, local[pi]] = True
    vo, vc = np.nonzero(vis)
    if vo.size == 0:
        return None
    return k * g.n_orient + vo, cand[vc]


def _boxes(world: Any, st: np.ndarray, ob: np.ndarray, corners: np.ndarray, g: _Geometry) -> np.ndarray:
    """The image boxes of all visible (state, object) pairs at once: corners in each state's camera frame,
    projected and clipped."""
    cell = st // g.n_orient
    origins = np.stack([world.cell_xz[cell, 0], np.full(len(st), g.cy), world.cell_xz[cell, 1]], axis=1)
    bx = np.empty((len(st), 4), dtype=np.float32)
    for a in range(0, len(st), 65536):  # bounded memory for very large scenes
        b = slice(a, a + 65536)
        cc = np.matmul(corners[ob[b]] - origins[b, None, :], g.bases_t[st[b] % g.n_orient])  # (n, 8, 3)
        bx[b] = cam.project_box_corners(cc, world.config.camera)[0]
    return bx


def apply_offline(world: Any, offline: dict[str, Any]) -> None:
    """Use a scene's offline data (SAVN/MJOLNIR): its graph restricts moves, its visibility map and boxes
    replace the computed ones. Objects without stored boxes get the projection of their box."""
    sid = world.scene.scene_id
    nodes = offline.get("nodes") or []
    hs = sorted({parse_state_key(k)[3] for k in nodes})
    if hs and tuple(hs) != world.config.horizons:
        raise KgtoolError(f"{sid}: the offline data has horizons {tuple(hs)}, the simulator is configured for "
                          f"{world.config.horizons}; pass SimConfig(horizons={tuple(hs)})")
    rots = sorted({parse_state_key(k)[2] for k in nodes})
    if rots and any(r % world.config.rotation_step for r in rots):
        raise KgtoolError(f"{sid}: the offline data has rotations {rots}, not multiples of "
                          f"{world.config.rotation_step} degrees")
    index = world.state_index
    edges = offline.get("edges")
    if edges:
        allowed = {(index.get(a, -1), index.get(b, -1)) for a, b, *_ in edges}
        move = world.transitions[:, MOVE_AHEAD]
        idx = np.arange(world.n_states)
        ok = np.array([(int(s), int(t)) in allowed for s, t in zip(idx, move)]) | (move == idx)
        world.transitions[:, MOVE_AHEAD] = np.where(ok, move, idx)
    obj_index = {o.object_id: i for i, o in enumerate(world.objects)}
    pairs: list[tuple[int, int]] = []
    for oid, keys in (offline.get("visible") or {}).items():
        i = obj_index.get(oid)
        if i is None:
            continue
        for k in keys:
            s = index.get(k)
            if s is None:
                s = index.get(format_state_key(*parse_state_key(k)))
            if s is not None:
                pairs.append((s, i))
    pairs = sorted(set(pairs))
    S = world.n_states
    st = np.array([p[0] for p in pairs], dtype=np.int64)
    ob = np.array([p[1] for p in pairs], dtype=np.int32)
    bx = np.zeros((len(pairs), 4), dtype=np.float32)
    stored = offline.get("boxes") or {}
    missing = []
    for j, (s, i) in enumerate(pairs):
        b = (stored.get(world.states[s]) or {}).get(world.objects[i].object_id)
        if b is None:
            missing.append(j)
        else:
            bx[j] = b
    if missing:  # no stored box: project the object's 3-D box from that state (all at once)
        m = np.array(missing)
        centers, sizes = world._object_arrays()
        corners = cam.box_corners(centers, sizes)
        cell = world.state_cell[st[m]]
        origins = np.stack([world.cell_xz[cell, 0], np.full(len(m), world.camera_y), world.cell_xz[cell, 1]], axis=1)
        bases = cam.camera_bases(world.state_rotation[st[m]], world.state_horizon[st[m]])
        cc = np.matmul(corners[ob[m]] - origins[:, None, :], bases.transpose(0, 2, 1))
        bx[m] = cam.project_box_corners(cc, world.config.camera)[0]
    world.visible_ptr = np.zeros(S + 1, dtype=np.int64)
    np.cumsum(np.bincount(st, minlength=S), out=world.visible_ptr[1:])
    world.visible_obj, world.visible_box = ob, bx

# ------------------------------------------------------------------ queries
