"""Training's stepper (train/envs.BatchedEnv) and evaluation's (evaluate/runner.run_episodes) are two loops
over the same world arrays and reward function (docs/interfaces.md says why): the same actions from the same
start give the same success, length and reward in both."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from eval_helpers import DONE, MA, RL, RR, TYPES, corridor_scene, scripted
from kgtool.evaluate.episodes import Episode, StateLookup
from kgtool.evaluate.runner import run_episodes
from kgtool.rewards.shaping import RewardConfig
from kgtool.sim.world import World
from kgtool.train.envs import BatchedEnv, EpisodeSpec, prepare_world

START = "0.00|0.00|0|0"
PLANS = {
    "straight to the target": [MA, MA, DONE],
    "past the parent first": [MA, MA, RR, DONE],  # the CounterTop comes into view: a partial reward
    "Done too early": [RL, DONE],
    "out of steps": [RL, RL, RL, RL, RL, RL],
}


def _probs() -> np.ndarray:
    table = np.zeros((len(TYPES), len(TYPES)))
    table[TYPES.index("Mug"), TYPES.index("CounterTop")] = 0.4  # Pr(Mug | CounterTop)
    return table


@pytest.mark.parametrize("name", list(PLANS))
def test_same_actions_same_outcome(name):
    plan = PLANS[name]
    world = World(corridor_scene(21))
    cfg = RewardConfig()
    max_steps = 6
    trace = run_episodes(scripted(plan), world, [Episode("e", "kitchen", 21, "Mug", START, 3)], "sampled",
                         max_steps, seed=0, parent_types=("CounterTop",), reward_probs=_probs(), reward_cfg=cfg)[0]

    ew = prepare_world(world, TYPES, "kitchen", 21, ["Mug"])
    env = BatchedEnv([ew], torch.zeros(len(TYPES), len(TYPES)), cfg, {"kitchen": _probs()})
    start = StateLookup(world.states).get(START)
    env.reset([EpisodeSpec(world=0, target=TYPES.index("Mug"), start=start, max_steps=max_steps)])
    rows = np.array([0])
    for a in plan:
        _, ended = env.step(rows, np.array([a]))
        if ended[0]:
            break
    rec = env.results()[0]
    got = trace.result
    assert (rec["success"], rec["length"]) == (got.success, got.length)
    assert rec["reward"] == pytest.approx(got.reward, abs=1e-12)
    assert rec["optimal_length"] == got.optimal_length == 3


def test_the_plans_cover_each_ending():
    """The cases above differ: a success, one with a partial reward, a Done too early, the step limit."""
    world = World(corridor_scene(21))
    out = {name: run_episodes(scripted(plan), world, [Episode("e", "kitchen", 21, "Mug", START, 3)], "sampled", 6,
                              seed=0, parent_types=("CounterTop",), reward_probs=_probs())[0].result
           for name, plan in PLANS.items()}
    assert [(r.success, r.length, r.ended_by) for r in out.values()] == [
        (True, 3, "done"), (True, 4, "done"), (False, 2, "done-not-visible"), (False, 6, "step-limit")]
    # -0.01 per step without a reward; the target's 5 on Done; the parent's first sight 0.4 * 5 * 0.1 = 0.2
    assert out["straight to the target"].reward == pytest.approx(-0.01 - 0.01 + 5.0)
    assert out["past the parent first"].reward == pytest.approx(-0.01 - 0.01 + 0.2 + 5.0)
    assert out["Done too early"].reward == pytest.approx(-0.01 - 0.01)
