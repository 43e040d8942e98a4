"""Gymnasium environment over the precomputed worlds, and a vectorised stepper for many episodes at once.

:class:`NavEnv` (``gymnasium.Env``): an episode is (floorplan, target type, start state). ``reset(seed=...,
options={"floorplan", "target", "start"})`` draws what is not given: a floorplan, a target of its room type
that is present and reachable, and a start state (horizon 0) from which the target is not already visible.
``step(action)`` takes an index into :data:`kgtool.actions.ACTIONS`.

Observation (a dict):

* ``type_features`` float32 (V, 4): ``[visible, cx, cy, area]`` per vocabulary type (largest visible box,
  normalised by the image), what the models' context matrix is built from;
* ``target`` int: the target's index in the vocabulary;
* ``prev_action`` int: the previous action, ``NO_ACTION`` (6) at the first step.

``info``: ``state`` (SAVN key), ``floorplan``, ``target``, ``visible`` (list of ``(type, (x1, y1, x2, y2))``),
``target_visible``, ``optimal_length`` (nodes, from the start), ``success`` (on termination).

Reward (the paper's, without the partial reward that ``kgtool.rewards.shaping`` adds): ``target_reward`` when
Done is taken with the target visible, ``step_penalty`` otherwise. Done always ends the episode; reaching
``max_steps`` truncates it.

:class:`BatchNav` steps B episodes in a few numpy operations per step (the raw simulator speed).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from kgtool.actions import ACTIONS, DONE, NO_ACTION, NUM_ACTIONS
from kgtool.errors import KgtoolError
from kgtool.sim.world import SimConfig, World
from kgtool.vocab import DEFAULT_ROOMS, DEFAULT_VOCABULARY, RoomType, floorplan_id, room_of_floorplan


@dataclass(frozen=True)
class EnvConfig:
    """Parameters of the navigation environment."""

    max_steps: int = 100  # episode limit (the paper's evaluation; 30 in training)
    target_reward: float = 5.0  # reward for Done with the target visible
    step_penalty: float = -0.01  # reward of every other step
    min_start_distance: int = 2  # start states at least this far (nodes) from the target (2: not seeing it)


class NavEnv(gym.Env):
    """Object-goal navigation over a scene set's worlds (a ``gymnasium.Env``)."""

    metadata = {"render_modes": []}

    def __init__(self, scene_set, floorplans: Sequence[int] | None = None, config: EnvConfig = EnvConfig(),
                 sim: SimConfig | None = None, types: Sequence[str] = DEFAULT_VOCABULARY.types,
                 rooms: dict[str, RoomType] | None = None):
        super().__init__()
        self.scene_set = scene_set
        self.cfg = config
        self.sim = sim or SimConfig()
        self.types = tuple(types)
        self.type_index = {t: i for i, t in enumerate(self.types)}
        self.rooms = rooms or DEFAULT_ROOMS
        self.floorplans = list(floorplans) if floorplans is not None else scene_set.floorplans()
        if not self.floorplans:
            raise KgtoolError("NavEnv: no floorplans to draw episodes from")
        V = len(self.types)
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self.observation_space = spaces.Dict({
            "type_features": spaces.Box(0.0, 1.0, shape=(V, 4), dtype=np.float32),
            "target": spaces.Discrete(V),
            "prev_action": spaces.Discrete(NUM_ACTIONS + 1),
        })
        self._world: World | None = None
        self._target_cache: dict[int, list[str]] = {}
        self._features: np.ndarray | None = None
        self._goal: np.ndarray | None = None

    def _targets(self, fp: int, world: World) -> list[str]:
        cached = self._target_cache.get(fp)
        if cached is None:
            room = room_of_floorplan(fp, self.rooms) if any(fp in r.floorplans for r in self.rooms.values()) \
                else self.rooms[world.scene.room_type]
            cached = [t for t in room.targets if t in self.type_index and (world.distance_to(t) > 0).any()]
            self._target_cache[fp] = cached
        return cached

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        rng = self.np_random
        for _ in range(100):
            fp = int(options.get("floorplan") or self.floorplans[int(rng.integers(len(self.floorplans)))])
            world = self.scene_set.world(fp, self.sim)
            targets = [options["target"]] if options.get("target") else self._targets(fp, world)
            if targets:
                break
            if options.get("floorplan"):
                raise KgtoolError(f"{floorplan_id(fp)}: no target of its room type is reachable")
        else:
            raise KgtoolError("NavEnv: no floorplan with a reachable target")
        target = targets[int(rng.integers(len(targets)))]
        if target not in self.type_index:
            raise KgtoolError(f"target {target!r} is not in the vocabulary")
        dist = world.distance_to(target)
        if options.get("start") is not None:
            key = options["start"]
            if key not in world.state_index:
                raise KgtoolError(f"start {key!r} is not a state of {floorplan_id(fp)}")
            state = world.state_index[key]
        else:
            cands = world.start_candidates[dist[world.start_candidates] >= self.cfg.min_start_distance]
            if len(cands) == 0:
                cands = world.start_candidates[dist[world.start_candidates] > 0]
            if len(cands) == 0:
                raise KgtoolError(f"{floorplan_id(fp)}: {target} cannot be reached from any start state")
            state = int(cands[int(rng.integers(len(cands)))])
        self._world, self._fp, self._target = world, fp, target
        self._features = world.type_features(self.types)
        self._goal = world.goal_mask(target)
        self._state, self._steps, self._prev = state, 0, NO_ACTION
        self._optimal = int(dist[state])
        return self._obs(), self._info()

    def _obs(self) -> dict[str, Any]:
        assert self._features is not None
        return {"type_features": self._features[self._state].copy(), "target": np.int64(self.type_index[self._target]),
                "prev_action": np.int64(self._prev)}

    def _info(self, success: bool | None = None) -> dict[str, Any]:
        assert self._world is not None and self._goal is not None
        info = {"state": self._world.states[self._state], "floorplan": self._fp, "target": self._target,
                "visible": [(o.type, b) for o, b in self._world.visible(self._state)],
                "target_visible": bool(self._goal[self._state]), "optimal_length": self._optimal,
                "steps": self._steps}
        if success is not None:
            info["success"] = success
        return info

    def step(self, action: int):
        if self._world is None:
            raise KgtoolError("NavEnv: call reset() before step()")
        a = int(action)
        if not 0 <= a < NUM_ACTIONS:
            raise KgtoolError(f"action {action!r} is not one of 0..{NUM_ACTIONS - 1} ({', '.join(ACTIONS)})")
        self._steps += 1
        self._prev = a
        if a == DONE:
            success = bool(self._goal[self._state])  # type: ignore[index]
            reward = self.cfg.target_reward if success else self.cfg.step_penalty
            return self._obs(), reward, True, False, self._info(success)
        self._state = int(self._world.transitions[self._state, a])
        truncated = self._steps >= self.cfg.max_steps
        return self._obs(), self.cfg.step_penalty, False, truncated, self._info(False if truncated else None)



class BatchNav:
    """B episodes stepped together over several worlds: one flat transition table, numpy indexing only."""

    def __init__(self, worlds: Sequence[World], targets: Sequence[str], batch: int, seed: int = 0,
                 max_steps: int = 100):
        self.worlds = list(worlds)
        self.offsets = np.cumsum([0] + [w.n_states for w in self.worlds])
        self.transitions = np.concatenate([w.transitions.astype(np.int64) + o
                                           for w, o in zip(self.worlds, self.offsets[:-1])])
        self.targets = list(targets)
        # goal[global state, target slot]
        self.goal = np.concatenate([np.stack([w.goal_mask(t) for t in self.targets], axis=1) for w in self.worlds])
        starts = [w.start_candidates + o for w, o in zip(self.worlds, self.offsets[:-1])]
        self.start_flat = np.concatenate(starts)
        self.start_count = np.array([len(x) for x in starts], dtype=np.int64)
        self.start_ptr = np.concatenate([[0], np.cumsum(self.start_count)[:-1]])
        self.rng = np.random.default_rng(seed)
        self.batch = batch
        self.max_steps = max_steps
        self.state = np.zeros(batch, dtype=np.int64)
        self.target = np.zeros(batch, dtype=np.int64)
        self.steps = np.zeros(batch, dtype=np.int64)
        self.reset(np.ones(batch, dtype=bool))

    def reset(self, which: np.ndarray) -> None:
        """New episodes where ``which``: a random world, start state (horizon 0) and target slot."""
        idx = np.flatnonzero(which)
        w = self.rng.integers(len(self.worlds), size=len(idx))
        pick = self.start_ptr[w] + (self.rng.random(len(idx)) * self.start_count[w]).astype(np.int64)
        self.state[idx] = self.start_flat[pick]
        self.target[idx] = self.rng.integers(len(self.targets), size=len(idx))
        self.steps[idx] = 0

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Apply one action per episode; returns (done, success) and resets finished episodes."""
        done_action = actions == DONE
        success = done_action & self.goal[self.state, self.target]
        self.state = self.transitions[self.state, actions]
        self.steps += 1
        done = done_action | (self.steps >= self.max_steps)
        if done.any():
            self.reset(done)
        return done, success
