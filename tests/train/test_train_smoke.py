"""It learns: a short, seeded A3C training on a tiny scene beats the Random agent's success rate there."""

from __future__ import annotations

import pytest
import torch

import _train_world as tw
from kgtool.agents.base import RandomAgent
from kgtool.artifacts import ArtifactStore
from kgtool.train.checkpoints import load_trained_agent
from kgtool.train.config import TrainConfig
from kgtool.train.envs import BatchedEnv
from kgtool.train.validation import draw_validation_episodes, evaluate_policy

torch.set_num_threads(1)


@pytest.mark.slow
def test_smoke_training_beats_random(tmp_path):
    from kgtool.agents.observation import cosine_matrix
    from kgtool.rewards.shaping import RewardConfig
    from kgtool.train.runs import train

    inputs = tw.tiny_inputs(targets=("Mug",))
    cfg = TrainConfig(model="mjolnir-o", episodes=1200, workers=1, seed=0, hidden_size=32, envs_per_worker=4,
                      lr=5e-3, lr_schedule="constant", checkpoint_every=400, val_episodes_per_room=40,
                      val_max_steps=30)  # constant: the linear schedule follows the main process's clock
    store = ArtifactStore(tmp_path / "out")
    result = train(store, cfg, inputs=inputs, progress=False)
    assert result.status == "finished" and result.episodes == 1200
    agent = load_trained_agent(store, "mjolnir-o", "last")  # deterministic with one worker
    env = BatchedEnv(inputs.val_worlds, cosine_matrix(inputs.word_vectors), RewardConfig(), inputs.prob_tables)
    episodes = draw_validation_episodes(inputs.val_worlds, ["kitchen"], 100, seed=123, max_steps=30)
    trained = evaluate_policy(agent.model, env, episodes, seed=1)
    random = evaluate_policy(RandomAgent(), env, episodes, seed=1)
    print(f"trained SR {trained['sr']:.2f} SPL {trained['spl']:.2f}; random SR {random['sr']:.2f}")
    assert trained["sr"] > random["sr"] + 0.15
    assert trained["spl"] > random["spl"]
    # the learning curve shows it: training success in the last third above the first third
    import csv

    with open(result.artifact.path / "episodes.csv", newline="") as fh:
        success = [int(r["success"]) for r in csv.DictReader(fh)]
    third = len(success) // 3
    assert sum(success[-third:]) > sum(success[:third]) * 1.5
