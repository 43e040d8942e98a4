"""The batched training environment: B episodes on precomputed worlds, stepped together.

Everything that does not change between steps is precomputed once per world (:class:`EnvWorld`): the
transitions, the per-state type features as one torch tensor (the observation is a gather), the visible
types, and for each valid target its goal mask and shortest-path distances. A step of B episodes is a few
numpy gathers and one call to the reward shaping of ``kgtool.rewards.shaping``.

A world here is anything with ``transitions`` (S, 6), ``type_features(types)``, ``goal_mask(type)``,
``distance_to(type)`` and ``start_candidates`` or ``random_state(rng)`` (``kgtool.sim.world.World``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import torch

from kgtool.actions import DONE, NO_ACTION
from kgtool.agents.base import ObsBatch, build_context
from kgtool.rewards.shaping import RewardConfig, batch_step_reward
from kgtool.vision.feature_set import gather_features
from kgtool.vocab import floorplan_id


@dataclass
class EnvWorld:
    """One floorplan, precomputed for fast stepping."""

    name: str
    room: str
    floorplan: int
    transitions: np.ndarray  # int64 (S, 6)
    features: torch.Tensor  # float32 (S, V, 4)
    visible: np.ndarray  # bool (S, V)
    starts: np.ndarray  # int64 candidate start states (horizon 0)
    goal: dict[int, np.ndarray] = field(default_factory=dict)  # target index -> bool (S,)
    distance: dict[int, np.ndarray] = field(default_factory=dict)  # target index -> int32 (S,) nodes, -1 unreachable
    # visual models: the world's ResNet feature maps (kgtool.vision.visual_inputs.attach_visual_inputs)
    visual: Any = None

    @property
    def targets(self) -> list[int]:
        return sorted(self.goal)

    @property
    def n_states(self) -> int:
        return int(self.transitions.shape[0])


def prepare_world(world: Any, types: Sequence[str], room: str, floorplan: int, targets: Sequence[str]) -> EnvWorld:
    """Precompute a world for the targets (names) that can be found in it (visible somewhere and reachable
    from some start state)."""
    index = {t: i for i, t in enumerate(types)}
    feats = np.ascontiguousarray(np.asarray(world.type_features(tuple(types)), dtype=np.float32))
    starts = np.asarray(getattr(world, "start_candidates", np.arange(len(world.transitions))), dtype=np.int64)
    ew = EnvWorld(
        name=floorplan_id(floorplan), room=room, floorplan=int(floorplan),
        transitions=np.asarray(world.transitions, dtype=np.int64),
        features=torch.from_numpy(feats), visible=feats[..., 0] > 0, starts=starts,
    )
    for t in targets:
        if t not in index:
            continue
        goal = np.asarray(world.goal_mask(t), dtype=bool)
        if not goal.any():
            continue
        dist = np.asarray(world.distance_to(t), dtype=np.int32)
        if not (dist[starts] >= 1).any():
            continue
        ew.goal[index[t]] = goal
        ew.distance[index[t]] = dist
    return ew


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode: which world (index into the env's list), target index, start state, step limit."""

    world: int
    target: int
    start: int
    max_steps: int


class TaskSampler:
    """Training episodes cycling over the room types: a floorplan of the room, a target of it, a start pose."""

    def __init__(self, worlds: Sequence[EnvWorld], rooms: Sequence[str], max_steps: int, rng: np.random.Generator,
                 offset: int = 0):
        self.rng = rng
        self.max_steps = max_steps
        self.by_room: list[tuple[str, list[int]]] = []
        for room in rooms:
            ids = [i for i, w in enumerate(worlds) if w.room == room and w.goal]
            if ids:
                self.by_room.append((room, ids))
        self.worlds = worlds
        self.counter = offset

    def sample(self) -> EpisodeSpec:
        room, ids = self.by_room[self.counter % len(self.by_room)]
        self.counter += 1
        return sample_episode(self.worlds, ids, self.rng, self.max_steps)

    def sample_many(self, n: int) -> list[EpisodeSpec]:
        return [self.sample() for _ in range(n)]


def sample_episode(worlds: Sequence[EnvWorld], ids: Sequence[int], rng: np.random.Generator, max_steps: int
                   ) -> EpisodeSpec:
    """A uniformly random floorplan of ``ids``, target of it, and start state from which the target is reachable."""
    wi = int(ids[int(rng.integers(len(ids)))])
    w = worlds[wi]
    targets = w.targets
    t = int(targets[int(rng.integers(len(targets)))])
    dist = w.distance[t]
    ok = w.starts[dist[w.starts] >= 1]
    start = int(ok[int(rng.integers(len(ok)))])
    return EpisodeSpec(wi, t, start, max_steps)


class BatchedEnv:
    """B episodes stepped together. Rows that ended stay ended until the next :meth:`reset`."""

    def __init__(self, worlds: Sequence[EnvWorld], cosine: torch.Tensor, reward: RewardConfig,
                 prob_tables: dict[str, np.ndarray] | None = None):
        self.worlds = list(worlds)
        self.cosine = cosine
        self.reward = reward
        self.v = int(cosine.shape[0])
        self.prob_tables = prob_tables or {}
        self._zero_probs = np.zeros(self.v, dtype=np.float64)

    # ----- episodes -----
    def reset(self, episodes: Sequence[EpisodeSpec]) -> None:
        """Start ``episodes``, one per row (rows 0..n-1; the batch's size becomes n)."""
        self.open(len(episodes))
        self.start(np.arange(len(episodes)), episodes)

    def open(self, n: int) -> None:
        """Make room for ``n`` rows, all ended until :meth:`start` gives them an episode."""
        self.n = n
        self.episodes: list[EpisodeSpec | None] = [None] * n
        self.world = np.zeros(n, dtype=np.int64)
        self.target = np.zeros(n, dtype=np.int64)
        self.target_t = torch.from_numpy(self.target)  # shares memory with self.target
        self.state = np.zeros(n, dtype=np.int64)
        self.max_steps = np.zeros(n, dtype=np.int64)
        self.prev = np.full(n, NO_ACTION, dtype=np.int64)
        self.steps = np.zeros(n, dtype=np.int64)
        self.active = np.zeros(n, dtype=bool)
        self.success = np.zeros(n, dtype=bool)
        self.ended_by_done = np.zeros(n, dtype=bool)
        self.total_reward = np.zeros(n, dtype=np.float64)
        self.seen = np.zeros((n, self.v), dtype=bool)
        self.parent_probs = np.zeros((n, self.v), dtype=np.float64)
        self.optimal = np.zeros(n, dtype=np.int64)

    def start(self, rows: np.ndarray, episodes: Sequence[EpisodeSpec]) -> None:
        """Begin a new episode in each of ``rows`` (ended rows, or rows of a fresh :meth:`open`)."""
        rows = np.asarray(rows, dtype=np.int64)
        for r, e in zip(rows.tolist(), episodes):
            self.episodes[r] = e
            table = self.prob_tables.get(self.worlds[e.world].room)
            self.parent_probs[r] = table[e.target] if table is not None else self._zero_probs
            self.optimal[r] = self.worlds[e.world].distance[e.target][e.start]
        self.world[rows] = [e.world for e in episodes]
        self.target[rows] = [e.target for e in episodes]
        self.state[rows] = [e.start for e in episodes]
        self.max_steps[rows] = [e.max_steps for e in episodes]
        self.prev[rows] = NO_ACTION
        self.steps[rows] = 0
        self.active[rows] = True
        self.success[rows] = False
        self.ended_by_done[rows] = False
        self.total_reward[rows] = 0.0
        self.seen[rows] = False

    def active_rows(self) -> np.ndarray:
        return np.flatnonzero(self.active)

    def observe(self, rows: np.ndarray) -> ObsBatch:
        """Observation of the given rows (current state, previous action)."""
        worlds = self.worlds
        feats = torch.stack([worlds[w].features[s] for w,
                             s in zip(self.world[rows].tolist(), self.state[rows].tolist())])
        tgt = self.target_t[rows]
        obs = ObsBatch(build_context(feats, tgt, self.cosine), tgt, torch.from_numpy(self.prev[rows]))
        if worlds and worlds[0].visual is not None:  # visual models read the feature map of each state

            obs.features = gather_features(worlds, self.world[rows], self.state[rows])
        return obs

    def step(self, rows: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Apply ``actions`` to ``rows``; returns (reward (k,), ended (k,) bool)."""
        actions = np.asarray(actions, dtype=np.int64)
        worlds = self.worlds
        k = len(rows)
        new_state = np.empty(k, dtype=np.int64)
        visible = np.empty((k, self.v), dtype=bool)
        target_visible = np.empty(k, dtype=bool)
        for i, (r, a) in enumerate(zip(rows.tolist(), actions.tolist())):
            w = worlds[self.world[r]]
            s = int(w.transitions[self.state[r], a])
            new_state[i] = s
            visible[i] = w.visible[s]
            target_visible[i] = w.goal[int(self.target[r])][s]
        done = actions == DONE
        reward, new_seen = batch_step_reward(self.reward, done, target_visible, visible, self.seen[rows],
                                             self.parent_probs[rows])
        self.seen[rows] = new_seen
        self.state[rows] = new_state
        self.prev[rows] = actions
        self.steps[rows] += 1
        self.total_reward[rows] += reward
        ended = done | (self.steps[rows] >= self.max_steps[rows])
        self.success[rows] = done & target_visible
        self.ended_by_done[rows] = done
        self.active[rows[ended]] = False
        return reward, ended

    def result(self, i: int) -> dict[str, Any]:
        """The record of row ``i``'s episode (after it ended)."""
        e = self.episodes[i]
        assert e is not None  # the row ran an episode
        w = self.worlds[e.world]
        length = int(self.steps[i])
        opt = int(self.optimal[i])
        success = bool(self.success[i])
        return {
            "room": w.room, "floorplan": w.floorplan, "target": int(e.target), "start": int(e.start),
            "success": success, "length": length, "optimal_length": opt,
            "spl": (opt / max(opt, length)) if success and opt > 0 else 0.0,
            "reward": float(self.total_reward[i]),
        }

    def results(self) -> list[dict[str, Any]]:
        """One record per episode of the batch (after it ended)."""
        return [self.result(i) for i in range(self.n)]
