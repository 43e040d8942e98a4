"""The navigation world of one scene: states, moves, what is visible from each state, shortest paths.

A :class:`World` precomputes, once per scene and :class:`SimConfig`:

* the states, SAVN's keys ``"x|z|rotation|horizon"`` (x, z with two decimals), ordered by reachable cell
  (sorted by x then z), then rotation (0, 45, ..., 315), then horizon (``config.horizons`` order);
* the transition table ``(S, 6)`` in :data:`kgtool.actions.ACTIONS` order;
* the objects visible from every state and their 2-D boxes in the ``image_size`` x ``image_size`` image, as
  CSR arrays (``visible_ptr``, ``visible_obj``, ``visible_box``).

Moves: ``MoveAhead`` goes one grid cell (0.25 m) along the heading; at a diagonal heading (45, 135, ...) it
goes to the diagonal neighbour cell (x and z both change by 0.25 m, a 0.354 m step, as a grid-snapped agent
in the offline SAVN data does). A move whose target cell is not reachable fails and leaves the state
unchanged; so does ``LookUp`` at the first horizon, ``LookDown`` at the last, and ``Done``. Rotations wrap.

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

import json
import random as _random
from dataclasses import asdict, dataclass, field
from typing import Any, Sequence

import numpy as np

from kgtool.actions import ACTIONS, DONE, LOOK_DOWN, LOOK_UP, MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT
from kgtool.errors import KgtoolError
from kgtool.scenes.model import Scene, SceneObject
from kgtool.sim import camera as cam

# Types whose boxes never block the line of sight (AI2-THOR's CanSeeThrough objects).
SEE_THROUGH = frozenset({"ShowerGlass", "ShowerDoor", "Window", "Glassbottle"})
# Closed receptacles: what is inside them (their box holds its centre) is hidden, as with closed doors.
CLOSED_CONTAINERS = frozenset({"Fridge", "Cabinet", "Drawer", "Microwave", "Safe", "Box"})
SIM_VERSION = 1  # bump when the precomputation changes its results (invalidates stored arrays)


@dataclass(frozen=True)
class SimConfig:
    """Parameters of the simulator (camera, visibility, state lattice)."""

    visibility_distance: float = 1.5  # metres, floor-plane distance agent -> nearest point of the box (paper: 1.5; SAVN: 1.0)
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
        raise KgtoolError(f"{key!r} is not a state key (expected x|z|rotation|horizon, e.g. -1.25|1.75|225|0)") from None
    return x, z, int(rot) % 360, int(hor)


@dataclass
class _Cache:
    goal_matrix: np.ndarray | None = None
    distances: dict[str, np.ndarray] = field(default_factory=dict)
    type_features: dict[tuple[str, ...], np.ndarray] = field(default_factory=dict)
    reverse: tuple[np.ndarray, np.ndarray] | None = None


class World:
    """States, transitions and precomputed visibility of one scene (see the module docstring)."""

    def __init__(self, scene: Scene, config: SimConfig | None = None, *, _arrays: dict[str, np.ndarray] | None = None):
        self.scene = scene
        self.config = config or SimConfig()
        self.objects: tuple[SceneObject, ...] = tuple(scene.objects)
        self._cache = _Cache()
        self._build_states()
        offline = scene.extras.get("offline")
        if _arrays is not None:
            self._load_visibility(_arrays)
        elif offline:
            self._apply_offline(offline)
        else:
            self._compute_visibility()

    # ------------------------------------------------------------------ states and moves
    def _build_states(self) -> None:
        cfg, scene = self.config, self.scene
        g = scene.grid_size
        cells = np.round(scene.reachable / g).astype(np.int64)
        cells = np.unique(cells, axis=0)  # sorted by x then z, duplicates dropped
        self.cell_ij = cells
        self.cell_xz = cells.astype(np.float64) * g
        rots = np.array(cfg.rotations, dtype=np.int64)
        hors = np.array(cfg.horizons, dtype=np.int64)
        n_cells, n_rot, n_hor = len(cells), len(rots), len(hors)
        self.n_orientations = n_rot * n_hor
        S = n_cells * n_rot * n_hor
        idx = np.arange(S)
        self.state_cell = (idx // self.n_orientations).astype(np.int32)
        self.state_rot_index = ((idx // n_hor) % n_rot).astype(np.int32)
        self.state_hor_index = (idx % n_hor).astype(np.int32)
        self.state_rotation = rots[self.state_rot_index].astype(np.int32)
        self.state_horizon = hors[self.state_hor_index].astype(np.int32)
        self.states: list[str] = [
            format_state_key(self.cell_xz[c, 0], self.cell_xz[c, 1], r, h)
            for c, r, h in zip(self.state_cell.tolist(), self.state_rotation.tolist(), self.state_horizon.tolist())
        ]
        self.state_index: dict[str, int] = {k: i for i, k in enumerate(self.states)}

        # cell lookup table over the bounding box of the grid
        lo = cells.min(axis=0) - 1
        shape = cells.max(axis=0) - lo + 2
        table = np.full(tuple(shape), -1, dtype=np.int64)
        table[cells[:, 0] - lo[0], cells[:, 1] - lo[1]] = np.arange(n_cells)
        headings = np.radians(rots)
        dx = np.rint(np.sin(headings)).astype(np.int64)
        dz = np.rint(np.cos(headings)).astype(np.int64)
        ni = cells[:, None, 0] + dx[None] - lo[0]  # (cells, rot)
        nj = cells[:, None, 1] + dz[None] - lo[1]
        neighbour = table[ni, nj]  # -1 where unreachable (the table has a border of -1)

        trans = np.empty((S, len(ACTIONS)), dtype=np.int32)
        c, r, h = self.state_cell.astype(np.int64), self.state_rot_index.astype(np.int64), self.state_hor_index.astype(np.int64)

        def sid(cc, rr, hh):
            return (cc * n_rot + rr) * n_hor + hh

        nb = neighbour[c, r]
        trans[:, MOVE_AHEAD] = np.where(nb >= 0, sid(np.maximum(nb, 0), r, h), idx)
        trans[:, ROTATE_LEFT] = sid(c, (r - 1) % n_rot, h)
        trans[:, ROTATE_RIGHT] = sid(c, (r + 1) % n_rot, h)
        trans[:, LOOK_UP] = sid(c, r, np.maximum(h - 1, 0))
        trans[:, LOOK_DOWN] = sid(c, r, np.minimum(h + 1, n_hor - 1))
        trans[:, DONE] = idx
        self.transitions = trans
        start_h = int(np.argmin(np.abs(hors))) if 0 not in cfg.horizons else cfg.horizons.index(0)
        self.start_candidates = np.flatnonzero(self.state_hor_index == start_h).astype(np.int64)

    @property
    def n_states(self) -> int:
        return len(self.states)

    def step(self, state: int, action: int) -> int:
        """The state after taking ``action`` (index into ACTIONS) in ``state``."""
        return int(self.transitions[state, action])

    def pose(self, state: int) -> tuple[float, float, float, int, int]:
        """``(x, y_camera, z, rotation, horizon)`` of a state."""
        c = int(self.state_cell[state])
        return (float(self.cell_xz[c, 0]), self.camera_y, float(self.cell_xz[c, 1]),
                int(self.state_rotation[state]), int(self.state_horizon[state]))

    @property
    def camera_y(self) -> float:
        return float(self.scene.extras.get("floor_y", 0.0)) + self.config.camera_height

    def random_state(self, rng: Any = None) -> int:
        """A uniformly random start state: any reachable cell and rotation, horizon 0.

        ``rng``: a ``numpy.random.Generator``, a ``random.Random``, an int seed or None.
        """
        n = len(self.start_candidates)
        if isinstance(rng, np.random.Generator):
            i = int(rng.integers(n))
        elif isinstance(rng, _random.Random):
            i = rng.randrange(n)
        else:
            i = int(np.random.default_rng(rng).integers(n))
        return int(self.start_candidates[i])

    def start_states(self, rng: Any = None) -> int:
        """Same as :meth:`random_state` (the name the contract also lists)."""
        return self.random_state(rng)

    # ------------------------------------------------------------------ visibility
    def _object_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.objects:
            return np.zeros((0, 3)), np.zeros((0, 3))
        centers = np.array([o.center for o in self.objects], dtype=np.float64)
        sizes = np.array([o.size for o in self.objects], dtype=np.float64)
        return centers, sizes

    def _compute_visibility(self) -> None:
        cfg = self.config
        camera = cfg.camera
        n_obj = len(self.objects)
        S = self.n_states
        centers, sizes = self._object_arrays()
        box_min, box_max = centers - sizes / 2, centers + sizes / 2
        corners = cam.box_corners(centers, sizes) if n_obj else np.zeros((0, 8, 3))
        types = [o.type for o in self.objects]

        # visibility points of every object
        pts_list, owner_list = [], []
        for i in range(n_obj):
            p = cam.sample_points(centers[i], sizes[i], spacing=cfg.sample_spacing)
            pts_list.append(p)
            owner_list.append(np.full(len(p), i, dtype=np.int64))
        points = np.concatenate(pts_list) if pts_list else np.zeros((0, 3))
        owner = np.concatenate(owner_list) if owner_list else np.zeros(0, dtype=np.int64)

        # occluders: objects that are not see-through, plus wall boxes of the room shell
        occ_obj = np.array([i for i, t in enumerate(types)
                            if t not in SEE_THROUGH and max(sizes[i]) >= cfg.occluder_min_size], dtype=np.int64)
        occ_min, occ_max = box_min[occ_obj], box_max[occ_obj]
        walls = self.scene.extras.get("occluders") or []
        if walls:
            wc = np.array([w["center"] for w in walls], dtype=np.float64)
            ws = np.array([w["size"] for w in walls], dtype=np.float64)
            occ_min = np.concatenate([occ_min, wc - ws / 2])
            occ_max = np.concatenate([occ_max, wc + ws / 2])
            occ_obj = np.concatenate([occ_obj, np.full(len(wc), -1, dtype=np.int64)])

        # objects hidden inside closed containers: (object, container) pairs
        container_of: list[list[int]] = [[] for _ in range(n_obj)]
        vol = sizes.prod(axis=1) if n_obj else np.zeros(0)
        for j in range(n_obj):
            if types[j] not in CLOSED_CONTAINERS:
                continue
            inside = np.all((centers >= box_min[j]) & (centers <= box_max[j]), axis=1)
            for i in np.flatnonzero(inside):
                if i != j and types[i] not in CLOSED_CONTAINERS and vol[i] < vol[j]:
                    container_of[i].append(j)

        bases = cam.camera_bases(
            np.repeat(np.array(cfg.rotations, dtype=np.float64), len(cfg.horizons)),
            np.tile(np.array(cfg.horizons, dtype=np.float64), len(cfg.rotations)),
        )  # (O, 3, 3), orientation o = rot_index * n_hor + hor_index
        bases_t = np.ascontiguousarray(bases.transpose(0, 2, 1))
        h_min, h_max = min(cfg.horizons), max(cfg.horizons)
        O = self.n_orientations
        cy = self.camera_y
        dist = cam.horizontal_distance_to_boxes(self.cell_xz, box_min, box_max) if n_obj else np.zeros((len(self.cell_xz), 0))
        occ_dist = cam.horizontal_distance_to_boxes(self.cell_xz, occ_min, occ_max) if len(occ_min) else None

        out_state: list[np.ndarray] = []
        out_obj: list[np.ndarray] = []
        for k in range(len(self.cell_xz)):
            cand = np.flatnonzero(dist[k] <= cfg.visibility_distance)
            if cand.size == 0:
                continue
            origin = np.array([self.cell_xz[k, 0], cy, self.cell_xz[k, 1]])
            in_cand = np.zeros(n_obj, dtype=bool)
            in_cand[cand] = True
            sel = in_cand[owner]
            # points outside every frustum's vertical range (elevation beyond the pitch +- half the field of
            # view) can never be seen from this cell: drop them before the line-of-sight test
            rel_all = points[sel] - origin
            elev = np.degrees(np.arctan2(rel_all[:, 1], np.hypot(rel_all[:, 0], rel_all[:, 2])))
            sel[sel] = (elev < -h_min + cfg.fov / 2) & (elev > -h_max - cfg.fov / 2)
            q, q_owner = points[sel], owner[sel]
            if len(q) == 0:
                continue
            ok = np.ones(len(q), dtype=bool)
            # contents of closed containers: hidden unless the camera is inside the container
            for i in cand:
                for j in container_of[i]:
                    if not np.all((origin >= box_min[j]) & (origin <= box_max[j])):
                        ok[q_owner == i] = False
            if cfg.occlusion and occ_dist is not None and ok.any():
                reach = np.sqrt(((q[:, [0, 2]] - origin[[0, 2]]) ** 2).sum(axis=1)).max()
                near_occ = np.flatnonzero(occ_dist[k] <= reach)
                if near_occ.size:
                    idx_ok = np.flatnonzero(ok)
                    blocked = cam.segments_blocked(origin, q[idx_ok], occ_min[near_occ], occ_max[near_occ])
                    # an object never occludes itself
                    blocked &= occ_obj[near_occ][None, :] != q_owner[idx_ok][:, None]
                    ok[idx_ok[blocked.any(axis=1)]] = False
            if not ok.any():
                continue
            q, q_owner = q[ok], q_owner[ok]
            local = np.searchsorted(cand, q_owner)
            rel = q - origin
            cam_pts = np.matmul(rel[None], bases_t)  # (O, P, 3)
            inview = cam.in_frustum(cam_pts, camera)  # (O, P)
            vis = np.zeros((O, len(cand)), dtype=bool)
            oi, pi = np.nonzero(inview)
            vis[oi, local[pi]] = True
            vo, vc = np.nonzero(vis)
            if vo.size == 0:
                continue
            out_state.append(k * O + vo)
            out_obj.append(cand[vc])

        if out_state:
            st = np.concatenate(out_state).astype(np.int64)
            ob = np.concatenate(out_obj).astype(np.int32)
            order = np.lexsort((ob, st))
            st, ob = st[order], ob[order]
            # boxes of all visible (state, object) pairs at once: corners in each state's camera frame
            cell = st // O
            origins = np.stack([self.cell_xz[cell, 0], np.full(len(st), cy), self.cell_xz[cell, 1]], axis=1)
            bx = np.empty((len(st), 4), dtype=np.float32)
            for a in range(0, len(st), 65536):  # bounded memory for very large scenes
                b = slice(a, a + 65536)
                cc = np.matmul(corners[ob[b]] - origins[b, None, :], bases_t[st[b] % O])  # (n, 8, 3)
                bx[b] = cam.project_box_corners(cc, camera)[0]
        else:
            st, ob, bx = np.zeros(0, np.int64), np.zeros(0, np.int32), np.zeros((0, 4), np.float32)
        self.visible_ptr = np.zeros(S + 1, dtype=np.int64)
        np.cumsum(np.bincount(st, minlength=S), out=self.visible_ptr[1:])
        self.visible_obj = ob
        self.visible_box = bx

    def _apply_offline(self, offline: dict[str, Any]) -> None:
        """Use a scene's offline data (SAVN/MJOLNIR): its graph restricts moves, its visibility map and boxes
        replace the computed ones. Objects without stored boxes get the projection of their box."""
        sid = self.scene.scene_id
        nodes = offline.get("nodes") or []
        hs = sorted({parse_state_key(k)[3] for k in nodes})
        if hs and tuple(hs) != self.config.horizons:
            raise KgtoolError(f"{sid}: the offline data has horizons {tuple(hs)}, the simulator is configured for "
                              f"{self.config.horizons}; pass SimConfig(horizons={tuple(hs)})")
        rots = sorted({parse_state_key(k)[2] for k in nodes})
        if rots and any(r % self.config.rotation_step for r in rots):
            raise KgtoolError(f"{sid}: the offline data has rotations {rots}, not multiples of "
                              f"{self.config.rotation_step} degrees")
        index = self.state_index
        edges = offline.get("edges")
        if edges:
            allowed = {(index.get(a, -1), index.get(b, -1)) for a, b, *_ in edges}
            move = self.transitions[:, MOVE_AHEAD]
            idx = np.arange(self.n_states)
            ok = np.array([(int(s), int(t)) in allowed for s, t in zip(idx, move)]) | (move == idx)
            self.transitions[:, MOVE_AHEAD] = np.where(ok, move, idx)
        obj_index = {o.object_id: i for i, o in enumerate(self.objects)}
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
        S = self.n_states
        st = np.array([p[0] for p in pairs], dtype=np.int64)
        ob = np.array([p[1] for p in pairs], dtype=np.int32)
        bx = np.zeros((len(pairs), 4), dtype=np.float32)
        stored = offline.get("boxes") or {}
        missing = []
        for j, (s, i) in enumerate(pairs):
            b = (stored.get(self.states[s]) or {}).get(self.objects[i].object_id)
            if b is None:
                missing.append(j)
            else:
                bx[j] = b
        if missing:  # no stored box: project the object's 3-D box from that state (all at once)
            m = np.array(missing)
            centers, sizes = self._object_arrays()
            corners = cam.box_corners(centers, sizes)
            cell = self.state_cell[st[m]]
            origins = np.stack([self.cell_xz[cell, 0], np.full(len(m), self.camera_y), self.cell_xz[cell, 1]], axis=1)
            bases = cam.camera_bases(self.state_rotation[st[m]], self.state_horizon[st[m]])
            cc = np.matmul(corners[ob[m]] - origins[:, None, :], bases.transpose(0, 2, 1))
            bx[m] = cam.project_box_corners(cc, self.config.camera)[0]
        self.visible_ptr = np.zeros(S + 1, dtype=np.int64)
        np.cumsum(np.bincount(st, minlength=S), out=self.visible_ptr[1:])
        self.visible_obj, self.visible_box = ob, bx

    # ------------------------------------------------------------------ queries
    def visible(self, s: int) -> list[tuple[SceneObject, tuple[float, float, float, float]]]:
        """The objects visible from state ``s`` with their image boxes ``(x1, y1, x2, y2)``."""
        a, b = int(self.visible_ptr[s]), int(self.visible_ptr[s + 1])
        objs = self.objects
        return [(objs[i], tuple(box))  # type: ignore[misc]
                for i, box in zip(self.visible_obj[a:b].tolist(), self.visible_box[a:b].tolist())]

    def visible_types(self, s: int) -> list[str]:
        """Sorted distinct types visible from state ``s``."""
        a, b = int(self.visible_ptr[s]), int(self.visible_ptr[s + 1])
        return sorted({self.objects[int(i)].type for i in self.visible_obj[a:b]})

    @property
    def types(self) -> list[str]:
        """Sorted object types present in the scene."""
        return sorted({o.type for o in self.objects})

    def _goal_matrix(self) -> np.ndarray:
        """bool (S, T) over self.types: some instance of type t visible from state s."""
        if self._cache.goal_matrix is None:
            tindex = {t: i for i, t in enumerate(self.types)}
            obj_type = np.array([tindex[o.type] for o in self.objects], dtype=np.int64)
            state_of = np.repeat(np.arange(self.n_states), np.diff(self.visible_ptr))
            mat = np.zeros((self.n_states, len(tindex)), dtype=bool)
            if len(state_of):
                mat[state_of, obj_type[self.visible_obj]] = True
            self._cache.goal_matrix = mat
        return self._cache.goal_matrix

    def goal_mask(self, object_type: str) -> np.ndarray:
        """bool (S,): some instance of ``object_type`` is visible (all False when the scene has none)."""
        types = self.types
        if object_type not in types:
            return np.zeros(self.n_states, dtype=bool)
        return self._goal_matrix()[:, types.index(object_type)].copy()

    def _reverse_graph(self) -> tuple[np.ndarray, np.ndarray]:
        """CSR (ptr, preds) of the reversed state graph (self-loops dropped)."""
        if self._cache.reverse is None:
            S = self.n_states
            src = np.repeat(np.arange(S, dtype=np.int64), self.transitions.shape[1])
            dst = self.transitions.reshape(-1).astype(np.int64)
            keep = src != dst
            src, dst = src[keep], dst[keep]
            order = np.argsort(dst, kind="stable")
            ptr = np.zeros(S + 1, dtype=np.int64)
            np.cumsum(np.bincount(dst, minlength=S), out=ptr[1:])
            self._cache.reverse = (ptr, src[order])
        return self._cache.reverse

    def distances_from_goals(self, goal: np.ndarray) -> np.ndarray:
        """int32 (S,): path length in nodes to the nearest state of a goal mask (1 at a goal, -1 unreachable)."""
        ptr, preds = self._reverse_graph()
        dist = np.full(self.n_states, -1, dtype=np.int32)
        frontier = np.flatnonzero(goal)
        dist[frontier] = 1
        d = 1
        while frontier.size:
            d += 1
            starts, ends = ptr[frontier], ptr[frontier + 1]
            lengths = ends - starts
            total = int(lengths.sum())
            if total == 0:
                break
            offsets = np.repeat(starts - np.concatenate([[0], np.cumsum(lengths)[:-1]]), lengths)
            cand = preds[np.arange(total) + offsets]
            cand = np.unique(cand[dist[cand] < 0])
            dist[cand] = d
            frontier = cand
        return dist

    def distance_to(self, object_type: str) -> np.ndarray:
        """int32 (S,): shortest path length in nodes from each state to a state where the type is visible.

        1 at a goal state, (number of actions) + 1 elsewhere, -1 when no goal state can be reached. One
        reverse breadth-first search from the goal set, cached per type.
        """
        cached = self._cache.distances.get(object_type)
        if cached is None:
            cached = self.distances_from_goals(self.goal_mask(object_type))
            self._cache.distances[object_type] = cached
        return cached

    def type_features(self, types: Sequence[str]) -> np.ndarray:
        """float32 (S, V, 4): per state and type ``[visible, cx, cy, area]`` of the largest visible instance.

        ``cx, cy`` are the box centre divided by the image size, ``area`` the box area divided by the image
        area; zeros for types not visible. Cached per ``types`` tuple.
        """
        key = tuple(types)
        cached = self._cache.type_features.get(key)
        if cached is not None:
            return cached
        V = len(key)
        tindex = {t: i for i, t in enumerate(key)}
        out = np.zeros((self.n_states, V, 4), dtype=np.float32)
        if len(self.visible_obj):
            obj_v = np.array([tindex.get(o.type, -1) for o in self.objects], dtype=np.int64)
            state_of = np.repeat(np.arange(self.n_states, dtype=np.int64), np.diff(self.visible_ptr))
            v = obj_v[self.visible_obj]
            keep = v >= 0
            st, v, bx = state_of[keep], v[keep], self.visible_box[keep].astype(np.float64)
            size = float(self.config.image_size)
            area = (bx[:, 2] - bx[:, 0]) * (bx[:, 3] - bx[:, 1])
            flat = st * V + v
            order = np.lexsort((area, flat))  # by cell, then area ascending: the last of a group is largest
            flat, bx, area = flat[order], bx[order], area[order]
            last = np.ones(len(flat), dtype=bool)
            last[:-1] = flat[1:] != flat[:-1]
            flat, bx, area = flat[last], bx[last], area[last]
            rows = out.reshape(-1, 4)
            rows[flat, 0] = 1.0
            rows[flat, 1] = (bx[:, 0] + bx[:, 2]) / 2 / size
            rows[flat, 2] = (bx[:, 1] + bx[:, 3]) / 2 / size
            rows[flat, 3] = area / (size * size)
        self._cache.type_features[key] = out
        return out

    # ------------------------------------------------------------------ storage
    def arrays(self) -> dict[str, np.ndarray]:
        """The precomputed arrays (for an ``.npz`` in the scenes artifact)."""
        return {
            "config_key": np.array(self.config.key()),
            "n_states": np.array(self.n_states),
            "transitions": self.transitions,
            "visible_ptr": self.visible_ptr,
            "visible_obj": self.visible_obj,
            "visible_box": self.visible_box,
        }

    @classmethod
    def from_arrays(cls, scene: Scene, config: SimConfig | None, arrays: dict[str, np.ndarray]) -> "World":
        """A World from stored arrays; recomputes when they were made with another configuration."""
        config = config or SimConfig()
        if str(arrays["config_key"]) != config.key():
            return cls(scene, config)
        return cls(scene, config, _arrays=arrays)

    def _load_visibility(self, arrays: dict[str, np.ndarray]) -> None:
        if int(arrays["n_states"]) != self.n_states:
            raise KgtoolError(f"{self.scene.scene_id}: stored simulator arrays do not match the scene "
                              f"({int(arrays['n_states'])} states stored, {self.n_states} expected)")
        self.transitions = np.asarray(arrays["transitions"], dtype=np.int32)
        self.visible_ptr = np.asarray(arrays["visible_ptr"], dtype=np.int64)
        self.visible_obj = np.asarray(arrays["visible_obj"], dtype=np.int32)
        self.visible_box = np.asarray(arrays["visible_box"], dtype=np.float32)

    def __repr__(self) -> str:
        return (f"World({self.scene.scene_id}, {len(self.cell_xz)} cells, {self.n_states} states, "
                f"{len(self.objects)} objects, {len(self.visible_obj)} visible pairs)")
