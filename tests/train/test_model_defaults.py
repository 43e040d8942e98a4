"""Per-model default learning rates, the `--models all` preset, and the collapse warning."""

from __future__ import annotations

from kgtool.pipeline import expand_models
from kgtool.train.config import TrainConfig
from kgtool.train.runs import collapse_warning


def test_lr_none_resolves_to_the_models_default():
    assert TrainConfig(model="mjolnir-r").lr == 5e-4
    assert TrainConfig(model="baseline").lr == 5e-4
    assert TrainConfig(model="savn").lr == 5e-4
    assert TrainConfig(model="scene-priors").lr == 5e-4
    assert TrainConfig(model="mjolnir-o").lr == 3e-3  # no default of its own: kgtool's DEFAULT_LR
    assert TrainConfig(model="mjolnir-r", lr=3e-3).lr == 3e-3  # a given --lr wins
    assert TrainConfig.from_dict(TrainConfig(model="mjolnir-r").to_dict()).lr == 5e-4


def test_models_all_is_table_1():
    assert expand_models(["all"]) == ("mjolnir-o", "mjolnir-r", "savn", "scene-priors", "baseline")
    assert expand_models(["baseline", "all", "mjolnir-o-w"]) == (
        "baseline", "mjolnir-o", "mjolnir-r", "savn", "scene-priors", "mjolnir-o-w")


def test_collapse_warning_only_when_the_intervals_separate():
    best = {"sr": 0.33, "spl": 0.1, "episodes": 20000, "checkpoint": "checkpoint-ep000020000.pt",
            "val_episodes": 100}
    # 100 episodes: Wilson [24.6 %, 42.6 %] for 33 %; 20 % has [13.3 %, 28.9 %] (overlaps): no warning
    assert collapse_warning(best, {"sr": 0.20, "episodes": 100}, 25000) is None
    # 10 % -> [5.5 %, 17.4 %], wholly below 24.6 %
    msg = collapse_warning(best, {"sr": 0.10, "episodes": 100}, 25000)
    assert msg == ("warning: validation SR fell to 10.0% at 25,000 episodes from 33.0% at 20,000 (95 % "
                   "intervals apart): the policy may be collapsing; the best checkpoint checkpoint-ep000020000.pt "
                   "is kept for evaluation; a lower --lr may help")
    assert collapse_warning(None, {"sr": 0.0, "episodes": 100}, 5) is None
    assert collapse_warning(best, {"sr": 0.0, "episodes": 100}, 20000) is None  # the best itself
