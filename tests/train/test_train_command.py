"""kgtool.train.config.train_command: the ``kgtool train`` line that trains a recorded config again."""

from __future__ import annotations

from kgtool.train.config import TrainConfig, preset_config, train_command


def test_defaults_give_model_seed_and_workers_only():
    assert train_command(TrainConfig(model="mjolnir-o", workers=2)) == \
        "kgtool train --model mjolnir-o --seed 0 --workers 2"


def test_each_option_that_differs_is_written_with_its_flag():
    cfg = TrainConfig(model="mjolnir-o", seed=1, workers=2, name="t3-no-pr", minutes=7.5, val_episodes_per_room=100,
                      train_sr_episodes_per_room=50, partial_reward=False, holdout_targets=("Mug", "CD"),
                      graph="default", scenes="alfred")
    assert train_command(cfg, features="builtin") == (
        "kgtool train --model mjolnir-o --seed 1 --workers 2 --name t3-no-pr --minutes 7.5 --no-partial-reward "
        "--holdout-targets CD,Mug --val-episodes 100 --train-sr-episodes 50 --graph default --scenes alfred "
        "--features builtin")  # in the order of TrainConfig's fields


def test_the_model_default_learning_rate_is_not_written_but_another_is():
    assert "--lr" not in train_command(TrainConfig(model="savn", workers=2))  # savn's own default
    assert train_command(TrainConfig(model="savn", workers=2, lr=0.003)).endswith("--lr 0.003")


def test_a_recorded_run_before_the_vectors_option_reads_as_raw():
    old = TrainConfig(model="mjolnir-o", workers=2).to_dict()
    del old["vectors"]  # recorded before the option: behaves as raw
    assert train_command(TrainConfig.from_dict(old)) == \
        "kgtool train --model mjolnir-o --seed 0 --workers 2 --vectors raw"


def test_the_paper_preset_and_a_field_no_option_sets():
    cfg = preset_config("paper", model="mjolnir-o", workers=2, episodes=1000, gamma=0.9)
    assert train_command(cfg) == ("kgtool train --preset paper --model mjolnir-o --seed 0 --workers 2 --episodes 1000"
                                  "   # also: gamma=0.9")
