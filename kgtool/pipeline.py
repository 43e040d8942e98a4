"""`kgtool pipeline`: every stage in order on the embedded defaults, reusing what is up to date.

    build-graph (demo VG corpus) -> export-glove (offline source) -> scenes (built-in) -> build-m (four
    rooms) -> [encoder -> features, when a visual model is chosen] -> train (MJOLNIR-o and its ablations by
    default, within a budget) -> episodes -> eval (vs Random) -> report

Each stage is called as a FUNCTION (no subprocesses), with its artifact passed explicitly to the next stage,
so a stage is reused exactly when its own fingerprint (parameters, inputs, upstream versions) is unchanged:
a second run with the same options only re-reads the artifacts.

Budgets (``--budget``):

- ``tiny``: for CI and smoke tests, about 2 minutes on 2 cores, most of it generating the built-in scenes
  (48 training episodes per model, 5 evaluation episodes per room);
- ``small`` (default): about 15 minutes in total on 2 cores (MJOLNIR-o alone, 70,000 training episodes at
  the trainer's defaults, 250 evaluation episodes per room);
- ``repro``: Table 3's four MJOLNIR-o variants, an hour each on every core (about 4 hours), each
  validation also on the training floorplans (the eval report's convergence figure);
- ``paper``: the paper's protocol (3M training episodes per model, 250 evaluation episodes per room, three
  evaluation seeds) — days on a workstation;
- an integer N: N training episodes per model, otherwise ``small``.

Visual models (``--models mjolnir-r,baseline,scene-priors``) add two stages before training: the stand-in
ResNet-18 encoder (pretrained on the built-in scenes' training floorplans; skipped with ``--resnet-weights``)
and the feature maps of every state of every built-in floorplan. Both are computed once and reused. The
budget sets their size (``small``: frames rendered at 112 x 112, encoded at 112, float16 maps: about half an
hour and 12 GB on 2 free cores; ``paper``: AI2-THOR's 300 x 300 frames at 224, float32).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.evaluate.order import NO_PARTIAL_REWARD  # "<model>:no-pr": trained without partial rewards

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


@dataclass(frozen=True)
class Budget:
    """How much work each stage of the pipeline does."""

    name: str  # preset name (or "N episodes")
    train_episodes: int  # training episodes per model
    envs_per_worker: int | None  # episodes each A3C worker steps together; None: the trainer's default
    val_episodes_per_room: int  # validation episodes per room (checkpoint choice)
    checkpoint_every: int  # training episodes between checkpoints (and validations)
    eval_per_room: int  # evaluation episodes per room type
    eval_seeds: int  # evaluation seeds
    bootstrap: int = 2000  # bootstrap resamples of the intervals
    lr: float | None = None  # learning rate; None = the trainer's default (TrainConfig)
    train_minutes: float | None = None  # a wall-clock budget per model instead of train_episodes
    checkpoint_minutes: float | None = None  # minutes between checkpoints (None: the trainer's default)
    models: tuple[str, ...] | None = None  # the models this budget trains when --models is not given
    train_sr_episodes_per_room: int = 0  # episodes per room on training floorplans at each validation (0: off)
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
    "repro": Budget("repro", train_episodes=0, envs_per_worker=None, val_episodes_per_room=250,
                    checkpoint_every=50_000, eval_per_room=250, eval_seeds=1, train_minutes=60.0,
                    checkpoint_minutes=5.0, train_sr_episodes_per_room=250,
                    models=("mjolnir-o", "mjolnir-o-no-g", "mjolnir-o-w",
                                                    "mjolnir-o" + NO_PARTIAL_REWARD)),
    "paper": Budget("paper", train_episodes=3_000_000, envs_per_worker=8, val_episodes_per_room=25,
                    checkpoint_every=5000, eval_per_room=250, eval_seeds=3, feature_resolution=300,
                    feature_input_size=224, feature_dtype="float32"),
}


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


def run_pipeline(store: ArtifactStore, cfg: PipelineConfig = PipelineConfig(), force: bool = False,
                 log: Callable[[str], None] | None = None, progress: bool = True) -> PipelineResult:
    """Run every stage in order; ``log`` receives one line per finished stage."""
    from kgtool.agents.registry import model_spec  # lazy: torch
    from kgtool.evaluate.config import check_report_format, check_stop_rules  # lazy: CLI start-up
    from kgtool.train.config import default_workers  # lazy: CLI start-up

    say = log or (lambda _m: None)
    budget = budget_from(cfg.budget)
    models = expand_models(cfg.models if cfg.models is not None else (budget.models or DEFAULT_MODELS))
    if not models and not cfg.random:
        raise KgtoolError("nothing to evaluate: no models and no Random")
    visual: list[str] = []  # the chosen models that read image features
    for entry in models:
        m = split_variant(entry)[0]
        spec = model_spec(m)
        if spec.needs_features:
            visual.append(m)
        if not spec.trainable:
            raise KgtoolError(f"model {m!r} has nothing to train; the Random baseline is evaluated by default "
                              "(--no-random leaves it out)")
    check_report_format(cfg.report)
    check_stop_rules(cfg.stop)
    weights = None
    if cfg.resnet_weights is not None:
        weights = Path(cfg.resnet_weights)
        if not visual:
            raise KgtoolError("--resnet-weights is for visual models (mjolnir-r, baseline, scene-priors); "
                              "none is chosen")
        from kgtool.vision.resnet import load_resnet18_state_dict  # lazy: torch

        load_resnet18_state_dict(weights)  # a bad checkpoint fails here, before any stage runs
    given_graph = store.resolve(cfg.graph, "graph") if cfg.graph is not None else None  # a bad ref: no stage ran
    workers = cfg.workers or default_workers()
    result = PipelineResult()

    clock = [time.perf_counter()]

    def record(stage: str, artifact: Artifact, reused: bool, note: str = "") -> None:
        now = time.perf_counter()
        line = StageLine(stage, artifact.ref, reused, str(artifact.path), note, now - clock[0])
        clock[0] = now
        result.stages.append(line)
        say(f"{stage:12s} {artifact.ref:34s} {'reused' if reused else 'built '} {line.seconds:7.1f} s"
            f"{('  ' + note) if note else ''}")

    # 1. knowledge graph from the demo VG corpus (or ./data/vg when the user put real data there), or the given one
    if given_graph is not None:
        graph_artifact = given_graph
        record("graph", graph_artifact, True, "(given: --graph)")
    else:
        from kgtool.graph.build import GraphConfig, build_graph  # lazy: CLI start-up

        g = build_graph(GraphConfig(), store, force=force, progress=progress)
        graph_artifact = g.artifact
        record("graph", g.artifact, g.reused, f"({g.inputs.source} corpus)")

    # 2. word vectors from the embedded offline source
    from kgtool.embeddings.config import ExportConfig  # lazy: CLI start-up
    from kgtool.embeddings.export import export_embeddings  # lazy: CLI start-up

    e = export_embeddings(ExportConfig(), store, force=force, progress=progress)
    record("embeddings", e.artifact, e.reused, f"({e.dim}-d)")

    # 3. the built-in scenes
    from kgtool.scenes.config import GenerateConfig  # lazy: CLI start-up
    from kgtool.scenes.store import generate_builtin  # lazy: CLI start-up

    sc = _with_bar(progress, "generating the built-in scenes", 120,
                   lambda tick: generate_builtin(store, GenerateConfig(seed=cfg.seed), force=force, progress=tick))
    record("scenes", sc.artifact, sc.reused, f"({sc.n_scenes} floorplans)")
    scenes_ref = str(sc.artifact.path)

    # 4. the partial reward matrices of the four rooms
    from kgtool.rewards.config import MConfig  # lazy: CLI start-up
    from kgtool.rewards.stage import build_partial_reward_matrices  # lazy: CLI start-up
    from kgtool.scenes.sources import load_scene_source  # lazy: CLI start-up

    source = load_scene_source(store, scenes_ref, "artifact")
    ms = build_partial_reward_matrices(store, ROOMS, MConfig(), source, force=force)
    for mr in ms:
        record("m", mr.artifact, mr.reused)

    # 4b. visual models: the encoder and the feature maps of every state
    features_ref = None
    if visual:
        features_ref = str(_visual_stages(store, budget, scenes_ref, weights, workers, force, progress, record).path)

    # 5. training
    from kgtool.train.config import TrainConfig  # lazy: CLI start-up
    from kgtool.train.runs import train  # lazy: CLI start-up

    run_refs: list[str] = []
    for entry in models:
        model, partial, run_name = split_variant(entry)
        own_lr = model_spec(model).default_lr  # a model's own default learning rate before the budget's
        optional: dict[str, Any] = {"lr": budget.lr if own_lr is None else own_lr,
                                    "checkpoint_minutes": budget.checkpoint_minutes,
                                    "envs_per_worker": budget.envs_per_worker}
        tcfg = TrainConfig(
            model=model, name=None if run_name == model else run_name, partial_reward=partial,
            episodes=None if budget.train_minutes else budget.train_episodes, minutes=budget.train_minutes,
            workers=workers, seed=cfg.seed,
            val_episodes_per_room=budget.val_episodes_per_room,
            train_sr_episodes_per_room=budget.train_sr_episodes_per_room,
            checkpoint_every=budget.checkpoint_every, graph=str(graph_artifact.path), embeddings=str(e.artifact.path),
            scenes=scenes_ref, **{k: v for k, v in optional.items() if v is not None},
        )
        unfinished = store.root / "runs" / tcfg.run_name / ".inprogress"
        if unfinished.is_dir() and not force and budget.train_minutes:
            # an interrupted hour-long run continues for what is left of its budget
            spent = float(json.loads((unfinished / "state.json").read_text()).get("wall_s", 0.0)) / 60
            say(f"train        continuing the unfinished run {unfinished} ({spent:.0f} of "
                f"{budget.train_minutes:g} minutes trained)")
            tr = train(store, tcfg, resume=tcfg.run_name, progress=progress,
                       overrides={"minutes": max(1.0, budget.train_minutes - spent)})
        else:
            restart = unfinished.is_dir() and not force
            if restart:  # an interrupted earlier attempt: restarted (kgtool train --resume continues instead)
                say(f"train        discarding the unfinished run {unfinished} and training {model} again")
            tr = train(store, tcfg, force=force or restart, progress=progress,
                       features=features_ref if model in visual else None)
        if tr.artifact is None:  # Ctrl-C: the run stays unfinished, resumable, never the latest version
            raise KgtoolError(f"training {model} was {tr.status}; it stays unfinished in {tr.run_dir} (kgtool train "
                              f"--resume {tcfg.run_name} continues it; the next kgtool pipeline "
                              + (f"continues it for the rest of its {budget.train_minutes:g} minutes)"
                                 if budget.train_minutes else "trains it again)"), 130)
        if tr.status not in ("finished", "reused"):
            raise KgtoolError(f"training {model} was {tr.status}; no evaluation of a partial run")
        run_refs.append(str(tr.artifact.path))
        record("train", tr.artifact, tr.reused, f"({tr.episodes:,} episodes)")

    # 6. the episode list
    from kgtool.evaluate.config import EpisodesConfig  # lazy: CLI start-up
    from kgtool.evaluate.episodes import generate_episodes  # lazy: CLI start-up

    ep = generate_episodes(store, EpisodesConfig(per_room=budget.eval_per_room, seed=cfg.seed, rooms=ROOMS,
                                                 name=f"pipeline-{budget.eval_per_room}", scenes=scenes_ref),
                           force=force)
    record("episodes", ep.artifact, ep.reused, f"({len(ep.episodes)} episodes)")

    # 7. evaluation and report
    from kgtool.evaluate.config import EvalConfig  # lazy: CLI start-up
    from kgtool.evaluate.stage import evaluate  # lazy: CLI start-up

    ecfg = EvalConfig(runs=tuple(run_refs), random=cfg.random, episodes=str(ep.artifact.path), scenes=scenes_ref,
                      stop=tuple(cfg.stop), seeds=budget.eval_seeds, seed=cfg.seed, report=cfg.report,
                      bootstrap=budget.bootstrap, name="pipeline", workers=workers,
                      graph_controls=cfg.graph_controls)
    ev = evaluate(store, ecfg, force=force)
    record("eval", ev.artifact, ev.reused)
    result.report = ev.report
    result.table = ev.table
    result.graph_controls = ev.graph_controls
    result.eval_artifact = ev.artifact
    return result


def _visual_stages(store: ArtifactStore, budget: Budget, scenes_ref: str, weights, workers: int, force: bool,
                   progress: bool, record) -> Artifact:
    """The stand-in encoder (unless a checkpoint is given) and the features artifact the visual runs read."""
    from kgtool.vision.features import FeaturesConfig, RuntimeConfig, build_features  # lazy: torch
    from kgtool.vision.pretrain import PretrainConfig, pretrain_encoder  # lazy: torch

    encoder_ref = None
    if weights is None:
        pcfg = PretrainConfig(steps=budget.pretrain_steps, frames=budget.pretrain_frames,
                              input_size=budget.pretrain_input_size)
        enc = pretrain_encoder(store, pcfg, scenes_ref, force=force, threads=workers, show_progress=progress)
        mean_ap = enc.stats.get("val_mean_average_precision")
        record("encoder", enc.artifact, enc.reused,
               "(stand-in)" if mean_ap is None else f"(held-out mAP {mean_ap:.3f})")
        encoder_ref = str(enc.artifact.path)
    fcfg = FeaturesConfig(resolution=budget.feature_resolution, input_size=budget.feature_input_size,
                          dtype=budget.feature_dtype)
    fr = build_features(store, fcfg, RuntimeConfig(workers=workers), scenes_ref=scenes_ref, resnet_weights=weights,
                        encoder_ref=encoder_ref, force=force, show_progress=progress)
    record("features", fr.artifact, fr.reused,
           f"({fr.stats.get('states', 0):,} states, "
           f"{budget.feature_resolution} -> {budget.feature_input_size})")
    return fr.artifact


def _with_bar(enabled: bool, label: str, total: int, fn):
    """Run ``fn(tick)`` under a rich progress bar on stderr (``tick(k)`` advances it)."""
    if not enabled:
        return fn(None)
    from kgtool.console import progress_bar  # lazy: CLI start-up

    with progress_bar(True, label, total) as tick:
        return fn(tick)


def pipeline_params(cfg: PipelineConfig) -> dict:
    """The configuration as plain data (for printing)."""
    d = asdict(cfg)
    d["budget_detail"] = asdict(budget_from(cfg.budget))
    return d
