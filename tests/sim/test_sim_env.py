"""The Gymnasium environment and the batched stepper."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from kgtool.actions import DONE, MOVE_AHEAD, NO_ACTION
from kgtool.errors import KgtoolError
from kgtool.scenes.model import Scene, SceneObject, make_object_id
from kgtool.scenes.store import SceneSet
from kgtool.sim.env import BatchNav, EnvConfig, NavEnv
from kgtool.sim.world import SimConfig
from kgtool.vocab import DEFAULT_VOCABULARY

CY = SimConfig().camera_height


def _set():
    toaster = SceneObject(make_object_id("Toaster", (0, CY, 1.75)), "Toaster", (0, CY, 1.75), (0.2, 0.2, 0.2))
    mug = SceneObject(make_object_id("Mug", (0, CY, -2.0)), "Mug", (0, CY, -2.0), (0.2, 0.2, 0.2))
    s = Scene(1, "kitchen", np.array([(0, 0), (0, 0.25), (0, 0.5)]), (toaster, mug))
    return SceneSet(None, {1: s})


def test_gymnasium_api_and_episode():
    env = NavEnv(_set(), config=EnvConfig(max_steps=10))
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=0, options={"target": "Toaster", "start": "0.00|0.00|0|0"})
    ti = DEFAULT_VOCABULARY.index("Toaster")
    assert obs["target"] == ti and obs["prev_action"] == NO_ACTION
    assert obs["type_features"].shape == (101, 4) and obs["type_features"][ti, 0] == 0.0
    assert info["optimal_length"] == 2 and not info["target_visible"]
    obs, r, term, trunc, info = env.step(MOVE_AHEAD)
    assert info["state"] == "0.00|0.25|0|0" and info["target_visible"] and r == pytest.approx(-0.01)
    assert obs["type_features"][ti, 0] == 1.0 and ("Toaster", info["visible"][0][1]) in info["visible"]
    assert not term and not trunc and obs["prev_action"] == MOVE_AHEAD
    obs, r, term, trunc, info = env.step(DONE)
    assert term and info["success"] and r == 5.0
    # failure: Done where the target is not seen; truncation at max_steps
    env.reset(options={"target": "Toaster", "start": "0.00|0.00|180|0"})
    _, r, term, _, info = env.step(DONE)
    assert term and not info["success"] and r == pytest.approx(-0.01)
    env.reset(options={"target": "Toaster", "start": "0.00|0.00|180|0"})
    for _k in range(10):
        _, _, term, trunc, info = env.step(1)
    assert trunc and not term and info["success"] is False


def test_random_episodes_reachable_targets():
    env = NavEnv(_set())
    for seed in range(20):
        _, info = env.reset(seed=seed)
        assert info["target"] == "Toaster"  # the only kitchen target present (Mug is unreachable: behind)
        assert info["optimal_length"] >= 2
    with pytest.raises(KgtoolError, match="not a state"):
        env.reset(options={"start": "9.00|0.00|0|0"})
    with pytest.raises(KgtoolError, match="action"):
        env.reset(seed=1)
        env.step(9)


def test_batch_nav_matches_world():
    ss = _set()
    w = ss.world(1)
    b = BatchNav([w, w], ["Toaster"], batch=4, seed=0)
    assert b.transitions.shape == (2 * w.n_states, 6)
    start = b.state.copy()
    done, success = b.step(np.array([MOVE_AHEAD] * 4))
    expect = np.array([w.transitions[s % w.n_states, MOVE_AHEAD] + (s // w.n_states) * w.n_states for s in start])
    np.testing.assert_array_equal(b.state, expect)
    assert not done.any()
    b.state[:] = w.state_index["0.00|0.25|0|0"]
    done, success = b.step(np.array([DONE] * 4))
    assert done.all() and success.all()
