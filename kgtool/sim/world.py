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

Visibility is computed by :mod:`kgtool.sim.visibility`; :class:`SimConfig` and the state keys are
:mod:`kgtool.sim.config`'s.
"""

from __future__ import annotations

import random as _random
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from kgtool.actions import ACTIONS, DONE, LOOK_DOWN, LOOK_UP, MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT
from kgtool.errors import KgtoolError
from kgtool.sim.config import SIM_VERSION, SimConfig, format_state_key, parse_state_key
from kgtool.sim.scene import Scene, SceneObject
from kgtool.sim.visibility import CLOSED_CONTAINERS, SEE_THROUGH, apply_offline, compute_visibility

__all__ = ["CLOSED_CONTAINERS", "SEE_THROUGH", "SIM_VERSION", "SimConfig", "World", "format_state_key",
           "parse_state_key"]

#: how several visible instances of one type make the type's [visible, cx, cy, area] (World.type_features)
BOX_RULES = ("largest", "release")


@dataclass
class _Cache:
    goal_matrix: np.ndarray | None = None
    distances: dict[str, np.ndarray] = field(default_factory=dict)
    type_features: dict[tuple[tuple[str, ...], str], np.ndarray] = field(default_factory=dict)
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
        c, r, h = (self.state_cell.astype(np.int64), self.state_rot_index.astype(np.int64),
                   self.state_hor_index.astype(np.int64))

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
        compute_visibility(self)

    def _apply_offline(self, offline: dict[str, Any]) -> None:
        """Use a scene's offline data (SAVN/MJOLNIR): its graph restricts moves, its visibility map and boxes
        replace the computed ones (:func:`kgtool.sim.visibility.apply_offline`)."""
        apply_offline(self, offline)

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

    def type_features(self, types: Sequence[str], box_rule: str = "largest") -> np.ndarray:
        """float32 (S, V, 4): per state and type ``[visible, cx, cy, area]``, normalised by the image size
        (``cx, cy`` by its side, ``area`` by its area); zeros for types not visible. Cached per
        (``types``, ``box_rule``).

        Several visible instances of a type are summarised by ``box_rule`` (:data:`BOX_RULES`):
        ``largest`` (kgtool's): the centre and area of the instance with the largest box; ``release``
        (cassieqiuyd/MJOLNIR's ``list_from_raw_obj``): the mean of the instances' box centres and the area
        of the box enclosing them all. With one instance the two agree.
        """
        if box_rule not in BOX_RULES:
            raise KgtoolError(f"unknown box rule {box_rule!r}; use one of: {', '.join(BOX_RULES)}")
        key = (tuple(types), box_rule)
        cached = self._cache.type_features.get(key)
        if cached is not None:
            return cached
        V = len(key[0])
        tindex = {t: i for i, t in enumerate(key[0])}
        out = np.zeros((self.n_states, V, 4), dtype=np.float32)
        if len(self.visible_obj):
            obj_v = np.array([tindex.get(o.type, -1) for o in self.objects], dtype=np.int64)
            state_of = np.repeat(np.arange(self.n_states, dtype=np.int64), np.diff(self.visible_ptr))
            v = obj_v[self.visible_obj]
            keep = v >= 0
            st, v, bx = state_of[keep], v[keep], self.visible_box[keep].astype(np.float64)
            size = float(self.config.image_size)
            flat = st * V + v
            rows = out.reshape(-1, 4)
            if box_rule == "largest":
                area = (bx[:, 2] - bx[:, 0]) * (bx[:, 3] - bx[:, 1])
                order = np.lexsort((area, flat))  # by cell, then area ascending: the last of a group is largest
                flat, bx, area = flat[order], bx[order], area[order]
                last = np.ones(len(flat), dtype=bool)
                last[:-1] = flat[1:] != flat[:-1]
                flat, bx, area = flat[last], bx[last], area[last]
                rows[flat, 0] = 1.0
                rows[flat, 1] = (bx[:, 0] + bx[:, 2]) / 2 / size
                rows[flat, 2] = (bx[:, 1] + bx[:, 3]) / 2 / size
                rows[flat, 3] = area / (size * size)
            else:
                cells, inv, count = np.unique(flat, return_inverse=True, return_counts=True)
                cx = np.bincount(inv, (bx[:, 0] + bx[:, 2]) / 2) / count
                cy = np.bincount(inv, (bx[:, 1] + bx[:, 3]) / 2) / count
                lo = np.full((len(cells), 2), np.inf)
                hi = np.full((len(cells), 2), -np.inf)
                np.minimum.at(lo, inv, bx[:, :2])
                np.maximum.at(hi, inv, bx[:, 2:])
                rows[cells, 0] = 1.0
                rows[cells, 1] = cx / size
                rows[cells, 2] = cy / size
                rows[cells, 3] = np.abs(hi[:, 0] - lo[:, 0]) * np.abs(hi[:, 1] - lo[:, 1]) / (size * size)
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
