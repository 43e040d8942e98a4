"""The pipeline's budgets, options and result (kgtool.pipeline)."""

from __future__ import annotations

from dataclasses import MISSING, dataclass, field, fields, replace
from typing import Any

from kgtool.artifacts import Artifact
from kgtool.errors import KgtoolError
from kgtool.evaluate.order import NO_PARTIAL_REWARD  # "<model>:no-pr": trained without partial rewards
from kgtool.train.config import TrainConfig
from kgtool.train.options import options

DEFAULT_MODELS: tuple[str, ...] = ("mjolnir-o", "mjolnir-o-no-g", "mjolnir-o-w")
#: ``--models all``: every trained row of the paper's Table 1 (Random is evaluated beside them by default)
MODEL_PRESETS: dict[str, tuple[str, ...]] = {"all": ("mjolnir-o", "mjolnir-r", "savn", "scene-priors", "baseline")}


def expand_models(models) -> tuple[str, ...]:
    """Model entries with the presets of :data:`MODEL_PRESETS` expanded (order kept, duplicates dropped)."""
    out: list[str] = []
    for m in models:
        for x in MODEL_PRESETS.get(m, (m,)):
            if x not in out:
                out.append(x)
    return tuple(out)


def split_variant(entry: str) -> tuple[str, bool, str]:
    """``"mjolnir-o:no-pr"`` -> (registry model, partial reward?, run name ``mjolnir-o-no-pr``)."""
    if entry.endswith(NO_PARTIAL_REWARD):
        base = entry[: -len(NO_PARTIAL_REWARD)]
        return base, False, f"{base}-no-pr"
    return entry, True, entry
ROOMS: tuple[str, ...] = ("kitchen", "living_room", "bedroom", "bathroom")
_TRAIN_OPTIONS = {f.name: f for f, _ in options(TrainConfig)}


def _train_option(name: str) -> Any:
    """A Budget field that sets the training option ``name`` of every run: its meaning is that option's
    (docs/train.md's option table) and its default the option's own."""
    default = _TRAIN_OPTIONS[name].default
    assert default is not MISSING, f"{name}: a budget field needs an option with a plain default"
    return field(default=default, metadata={"train_option": name})


@dataclass(frozen=True)
class Budget:
    """How much work each stage of the pipeline does.

    The training fields are TrainConfig's options (:func:`train_options`), named for the pipeline (the
    option's name in the comment), defaulting to the trainer's own values.
    """

    name: str  # preset name (or "N episodes")
    eval_per_room: int  # evaluation episodes per room type
    eval_seeds: int  # evaluation seeds
    train_episodes: int | None = _train_option("episodes")  # per model
    train_minutes: float | None = _train_option("minutes")  # a wall-clock budget per model instead of episodes
    envs_per_worker: int | None = _train_option("envs_per_worker")
    val_episodes_per_room: int = _train_option("val_episodes_per_room")  # the checkpoint choice's
    checkpoint_every: int = _train_option("checkpoint_every")
    checkpoint_minutes: float = _train_option("checkpoint_minutes")
    lr: float | None = _train_option("lr")
    train_sr_episodes_per_room: int = _train_option("train_sr_episodes_per_room")  # the convergence figure's
    bootstrap: int = 2000  # bootstrap resamples of the intervals
    models: tuple[str, ...] | None = None  # the models this budget trains when --models is not given
    # visual models only: the features stage (kgtool features build) and the stand-in encoder's pretraining
    feature_resolution: int = 112  # rendered frame side (pixels)
    feature_input_size: int = 112  # encoder input side (224 gives a native 7 x 7 map)
    feature_dtype: str = "float16"  # dtype of the stored maps
    pretrain_steps: int = 500  # optimiser steps of the stand-in encoder
    pretrain_frames: int = 4096  # training frames of the stand-in encoder
    pretrain_input_size: int = 112  # frame side of the stand-in's pretraining


BUDGETS: dict[str, Budget] = {
    "tiny": Budget("tiny", train_episodes=48, envs_per_worker=4, val_episodes_per_room=2, checkpoint_every=24,
                   eval_per_room=5, eval_seeds=1, bootstrap=200, feature_resolution=32, feature_input_size=32,
                   pretrain_steps=10, pretrain_frames=256, pretrain_input_size=32),
    # A short budget makes a few thousand Adam steps, too few at the paper's 1e-4 (see BENCHMARKS.md,
    # training: 1e-3 showed no change in 2,400 episodes, 2e-3 learned); the paper preset keeps 1e-4.
    # The main job: MJOLNIR-o alone at the trainer's defaults, 70,000 episodes (with the centred vectors 81.4 %
    # test SR in 12 minutes on a fresh clone; 40,000 gave 75-77 %; BENCHMARKS.md "main job"), its checkpoint
    # chosen on 400 validation episodes, 1,000 test episodes; the ablations at an equal budget do not fit in
    # its 15 minutes (--budget repro).
    "small": Budget("small", train_episodes=70_000, envs_per_worker=None, val_episodes_per_room=100,
                    checkpoint_every=10_000, eval_per_room=250, eval_seeds=1, models=("mjolnir-o",)),
    # Table 3's reproduction: each MJOLNIR-o variant one hour on every core with the trainer's chosen
    # settings (docs/train.md), 250 test episodes per room; BENCHMARKS.md has its measured wall time.
    # Validation as in the hour-long run (250 per room every 5 minutes): the rule whose chosen checkpoint's
    # validation interval held its test SR (BENCHMARKS.md, checkpoint choice).
    # It also plays 250 episodes per room on the training floorplans at each validation (the convergence figure).
    "repro": Budget("repro", train_episodes=None, envs_per_worker=None, val_episodes_per_room=250,
                    checkpoint_every=50_000, eval_per_room=250, eval_seeds=1, train_minutes=60.0,
                    checkpoint_minutes=5.0, train_sr_episodes_per_room=250,
                    models=("mjolnir-o", "mjolnir-o-no-g", "mjolnir-o-w",
                                                    "mjolnir-o" + NO_PARTIAL_REWARD)),
    "paper": Budget("paper", train_episodes=3_000_000, envs_per_worker=8, val_episodes_per_room=25,
                    checkpoint_every=5000, eval_per_room=250, eval_seeds=3, feature_resolution=300,
                    feature_input_size=224, feature_dtype="float32"),
}


def train_options(budget: Budget) -> dict[str, Any]:
    """The TrainConfig options the budget sets, by their TrainConfig names (``episodes``, ``minutes``, ...)."""
    return {f.metadata["train_option"]: getattr(budget, f.name) for f in fields(budget)
            if "train_option" in f.metadata}


def budget_from(text: str) -> Budget:
    """A preset name (tiny, small, repro, paper) or a number of training episodes per model."""
    key = str(text).strip().lower()
    if key in BUDGETS:
        return BUDGETS[key]
    if key.replace("_", "").isdigit() and int(key.replace("_", "")) > 0:
        n = int(key.replace("_", ""))
        return replace(BUDGETS["small"], name=f"{n} episodes", train_episodes=n, models=None,
                       checkpoint_every=max(1, min(BUDGETS["small"].checkpoint_every, n // 3 or 1)))
    raise KgtoolError(f"unknown budget {text!r}; use {', '.join(BUDGETS)} or a number of training episodes")


@dataclass(frozen=True)
class PipelineConfig:
    """Parameters of `kgtool pipeline`."""

    budget: str = "small"  # tiny | small | paper | N (training episodes per model)
    models: tuple[str, ...] | None = None  # models to train and evaluate (registry names, "<model>:no-pr");
    # None: the budget's own list, else DEFAULT_MODELS
    random: bool = True  # evaluate the Random baseline too
    graph_controls: bool = True  # evaluate each run with a graph again under a rewired and an empty graph
    workers: int = 0  # processes for training and evaluation; 0 = every core
    seed: int = 0  # seed of the scenes, training and episode draw
    stop: tuple[str, ...] = ("sampled", "sampled+env")  # stopping rules evaluated (first: Tables 1-2)
    report: str = "md"  # md or html
    resnet_weights: str | None = None  # visual models: a torchvision ResNet-18 checkpoint instead of the stand-in
    graph: str | None = None  # an existing graph artifact to train on (e.g. MJOLNIR's, imported by
    # `kgtool build-graph --adjacency`); None: build it from the demo corpus (or ./data/vg)


@dataclass
class StageLine:
    """One line of the pipeline's account: which stage produced which artifact, built or reused."""

    stage: str
    artifact: str
    reused: bool
    path: str = ""
    note: str = ""
    seconds: float = 0.0


@dataclass
class PipelineResult:
    """What the pipeline produced."""

    stages: list[StageLine] = field(default_factory=list)
    report: object = None  # Path of report.md / report.html
    table: dict = field(default_factory=dict)  # Table 1 numbers by model
    eval_artifact: Artifact | None = None
    graph_controls: dict = field(default_factory=dict)  # results.json's graph_controls (what the graph buys)
