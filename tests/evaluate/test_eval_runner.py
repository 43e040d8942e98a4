"""The evaluation loop on a hand-checkable corridor: success, detour, failure, step limit, stopping rules."""

from __future__ import annotations

import numpy as np
import pytest

from eval_helpers import DONE, MA, RL, RR, TYPES, FakeSceneSet, corridor_scene, scripted
from kgtool.evaluate.config import EvalConfig
from kgtool.evaluate.episodes import Episode
from kgtool.evaluate.metrics import END_DONE, END_DONE_EARLY, END_ENV, END_LIMIT
from kgtool.evaluate.runner import run_all, run_episodes

START = "0.00|0.00|0|0"


@pytest.fixture(scope="module")
def world():
    return FakeSceneSet([corridor_scene()]).world(21)


def one(world, plan, stop="sampled", max_steps=100, probs=None, parents=("CounterTop",)):
    ep = Episode("k-0", "kitchen", 21, "Mug", START, 3)
    (trace,) = run_episodes(scripted(plan), world, [ep], stop, max_steps, seed=0, parent_types=parents,
                            reward_probs=probs)
    return trace


def test_world_is_as_documented(world):
    s = world.state_index[START]
    assert world.distance_to("Mug")[s] == 3
    assert world.goal_mask("Mug")[world.state_index["0.00|0.50|0|0"]]


def test_optimal_success(world):
    t = one(world, [MA, MA, DONE])
    r = t.result
    assert (r.success, r.length, r.ended_by, r.spl) == (True, 3, END_DONE, 1.0)
    assert [world.states[s] for s in t.states] == [START, "0.00|0.25|0|0", "0.00|0.50|0|0"]


def test_detour(world):
    r = one(world, [RL, RR, MA, MA, DONE]).result
    assert (r.success, r.length) == (True, 5)
    assert r.spl == pytest.approx(3 / 5)


def test_done_without_target_is_failure(world):
    r = one(world, [DONE]).result
    assert (r.success, r.length, r.ended_by, r.spl) == (False, 1, END_DONE_EARLY, 0.0)


def test_step_limit(world):
    r = one(world, [RL], max_steps=7).result
    assert (r.success, r.length, r.ended_by) == (False, 7, END_LIMIT)


def test_parents_seen_and_reward(world):
    types = list(TYPES)
    probs = np.zeros((len(types), len(types)))
    probs[types.index("Mug"), types.index("CounterTop")] = 0.4
    r = one(world, [MA, MA, RR, DONE], probs=probs).result
    assert (r.success, r.length) == (True, 4)
    assert r.spl == pytest.approx(0.75)
    assert r.parents_seen == ("CounterTop",)
    # two penalties, the parent's 0.4 * 5 * 0.1 on the turn, then the target reward on Done
    assert r.reward == pytest.approx(-0.02 + 0.2 + 5.0)


def test_stopping_rules_differ(world):
    plan = [MA, MA, MA, DONE]
    sampled = one(world, plan, "sampled").result
    env = one(world, plan, "sampled+env").result
    assert (sampled.success, sampled.length, sampled.ended_by) == (True, 4, END_DONE)
    assert sampled.spl == pytest.approx(3 / 4)
    # the environment stops as soon as the target is visible (after the second MoveAhead)
    assert (env.success, env.length, env.ended_by, env.spl) == (True, 2, END_ENV, 1.0)
    # an agent that never says Done fails under "sampled" and succeeds under "sampled+env"
    never = [MA, MA, RL]
    assert one(world, never, "sampled", max_steps=20).result.success is False
    assert one(world, never, "sampled+env", max_steps=20).result.success is True


def test_batch_rows_are_independent(world):
    """Episodes finishing at different steps in one batch: each matches its single-episode run."""
    eps = [Episode(f"k-{i}", "kitchen", 21, "Mug", s, int(world.distance_to("Mug")[world.state_index[s]]))
           for i, s in enumerate([START, "0.00|0.25|0|0", "0.00|1.25|180|0"])]
    traces = run_episodes(scripted([MA, MA, DONE]), world, eps, "sampled", 100, seed=0)
    got = [(t.result.success, t.result.length) for t in traces]
    # start: 2 moves then Done (success); z=0.25: after 2 moves at z=0.75 (visible); facing south: not visible
    assert got == [(True, 3), (True, 3), (False, 3)]


def test_sampling_seeded_and_workers_agree():
    from kgtool.agents.base import RandomAgent
    from kgtool.agents.observation import ObservationBuilder
    from kgtool.evaluate.models import EvalModel

    sset = FakeSceneSet([corridor_scene(21), corridor_scene(22)])
    builder = ObservationBuilder(TYPES, np.zeros((len(TYPES), 1), np.float32))
    rnd = EvalModel("Random", "random", RandomAgent(), builder, TYPES)
    eps = [Episode(f"k-{i}", "kitchen", 21 + i % 2, "Mug", START, 3) for i in range(12)]
    cfg1 = EvalConfig(random=True, seeds=2, workers=1, max_steps=30)
    a = run_all([rnd], eps, sset, cfg1)["sampled"]
    b = run_all([rnd], eps, sset, EvalConfig(random=True, seeds=2, workers=2, max_steps=30))["sampled"]
    assert [t.result for t in a] == [t.result for t in b]
    assert len(a) == 24
    # the two seeds sample different actions
    by_seed = {s: [t.result.length for t in a if t.result.seed == s] for s in (0, 1)}
    assert by_seed[0] != by_seed[1]
    # random lengths vary (sampled, not argmax)
    assert len(set(by_seed[0])) > 1


def test_visual_model_without_features_is_one_error(tmp_path):
    from types import SimpleNamespace

    from kgtool.artifacts import ArtifactStore
    from kgtool.errors import KgtoolError
    from kgtool.evaluate.models import attach_visual_features

    m = scripted([DONE], label="baseline")
    m.model_name = "baseline"  # a registered model that reads ResNet feature maps
    m.run = SimpleNamespace(ref="runs/baseline/v1")
    sset = FakeSceneSet([corridor_scene()])
    with pytest.raises(KgtoolError, match="FloorPlan21: no visual features"):
        attach_visual_features(ArtifactStore(tmp_path), [m], sset, [21])
    # context-matrix models are left alone
    plain = scripted([DONE])
    plain.run = SimpleNamespace(ref="runs/x/v1")
    assert attach_visual_features(ArtifactStore(tmp_path), [plain], sset, [21]) == []
