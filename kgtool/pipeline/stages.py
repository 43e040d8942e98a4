"""The pipeline's stages (kgtool.pipeline): each a function of the run's shared state, in :data:`STAGES`."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.pipeline.budgets import (
    DEFAULT_MODELS,
    ROOMS,
    Budget,
    PipelineConfig,
    PipelineResult,
    StageLine,
    budget_from,
    expand_models,
    split_variant,
    train_options,
)


@dataclass
class _Run:
    """What the stages of one pipeline invocation share: the checked options and the artifacts made so far."""

    store: ArtifactStore
    cfg: PipelineConfig
    force: bool
    progress: bool
    say: Callable[[str], None]
    budget: Budget
    models: tuple[str, ...]
    visual: list[str]  # the chosen models that read image features
    weights: Path | None  # --resnet-weights
    workers: int
    given_graph: Artifact | None
    result: PipelineResult = field(default_factory=PipelineResult)
    clock: float = field(default_factory=time.perf_counter)
    graph: Artifact | None = None
    embeddings: Artifact | None = None
    scenes_ref: str = ""
    features_ref: str | None = None
    run_refs: list[str] = field(default_factory=list)
    episodes: Artifact | None = None

    def record(self, stage: str, artifact: Artifact, reused: bool, note: str = "") -> None:
        """One line of the account: the stage, its artifact, built or reused, and the seconds since the last."""
        now = time.perf_counter()
        line = StageLine(stage, artifact.ref, reused, str(artifact.path), note, now - self.clock)
        self.clock = now
        self.result.stages.append(line)
        self.say(f"{stage:12s} {artifact.ref:34s} {'reused' if reused else 'built '} {line.seconds:7.1f} s"
                 f"{('  ' + note) if note else ''}")


def _checked(store: ArtifactStore, cfg: PipelineConfig, force: bool, log: Callable[[str], None] | None,
             progress: bool) -> _Run:
    """Every option checked before any stage runs (a bad one is one line and nothing is built)."""
    from kgtool.agents.registry import model_spec  # lazy: torch
    from kgtool.evaluate.config import check_report_format, check_stop_rules  # lazy: CLI start-up
    from kgtool.train.config import default_workers  # lazy: CLI start-up

    budget = budget_from(cfg.budget)
    models = expand_models(cfg.models if cfg.models is not None else (budget.models or DEFAULT_MODELS))
    if not models and not cfg.random:
        raise KgtoolError("nothing to evaluate: no models and no Random")
    visual: list[str] = []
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
    return _Run(store, cfg, force, progress, log or (lambda _m: None), budget, models, visual, weights,
                cfg.workers or default_workers(), given_graph)


def _graph_stage(r: _Run) -> None:
    """1. The knowledge graph from the demo VG corpus (or ./data/vg when the user put real data there), or the
    one given."""
    if r.given_graph is not None:
        r.graph = r.given_graph
        r.record("graph", r.graph, True, "(given: --graph)")
        return
    from kgtool.graph.build import GraphConfig, build_graph  # lazy: CLI start-up

    g = build_graph(GraphConfig(), r.store, force=r.force, progress=r.progress)
    r.graph = g.artifact
    r.record("graph", g.artifact, g.reused, f"({g.inputs.source} corpus)")


def _embeddings_stage(r: _Run) -> None:
    """2. Word vectors from the embedded offline source."""
    from kgtool.embeddings.config import ExportConfig  # lazy: CLI start-up
    from kgtool.embeddings.export import export_embeddings  # lazy: CLI start-up

    e = export_embeddings(ExportConfig(), r.store, force=r.force, progress=r.progress)
    r.embeddings = e.artifact
    r.record("embeddings", e.artifact, e.reused, f"({e.dim}-d)")


def _scenes_stage(r: _Run) -> None:
    """3. The built-in scenes."""
    from kgtool.scenes.config import GenerateConfig  # lazy: CLI start-up
    from kgtool.scenes.store import generate_builtin  # lazy: CLI start-up

    sc = with_bar(r.progress, "generating the built-in scenes", 120,
                   lambda tick: generate_builtin(r.store, GenerateConfig(seed=r.cfg.seed), force=r.force,
                                                 progress=tick))
    r.record("scenes", sc.artifact, sc.reused, f"({sc.n_scenes} floorplans)")
    r.scenes_ref = str(sc.artifact.path)


def _m_stage(r: _Run) -> None:
    """4. The partial reward matrices of the four rooms."""
    from kgtool.rewards.config import MConfig  # lazy: CLI start-up
    from kgtool.rewards.stage import build_partial_reward_matrices  # lazy: CLI start-up
    from kgtool.scenes.sources import load_scene_source  # lazy: CLI start-up

    source = load_scene_source(r.store, r.scenes_ref, "artifact")
    for mr in build_partial_reward_matrices(r.store, ROOMS, MConfig(), source, force=r.force):
        r.record("m", mr.artifact, mr.reused)


def _features_stage(r: _Run) -> None:
    """4b. Visual models only: the encoder and the feature maps of every state."""
    if r.visual:
        r.features_ref = str(visual_stages(r.store, r.budget, r.scenes_ref, r.weights, r.workers, r.force,
                                            r.progress, r.record).path)


def _train_config(r: _Run, entry: str):
    """The TrainConfig of one model entry (``mjolnir-o``, ``mjolnir-o:no-pr``) under the budget."""
    from kgtool.agents.registry import model_spec  # lazy: torch
    from kgtool.train.config import TrainConfig  # lazy: CLI start-up

    assert r.graph is not None and r.embeddings is not None
    model, partial, run_name = split_variant(entry)
    budgeted = train_options(r.budget)
    own_lr = model_spec(model).default_lr  # a model's own default learning rate before the budget's
    if own_lr is not None:
        budgeted["lr"] = own_lr
    return TrainConfig(
        model=model, name=None if run_name == model else run_name, partial_reward=partial, workers=r.workers,
        seed=r.cfg.seed, graph=str(r.graph.path), embeddings=str(r.embeddings.path), scenes=r.scenes_ref,
        **budgeted,
    )


def _train_stage(r: _Run) -> None:
    """5. Training, one run per model entry; an interrupted run of a wall-clock budget continues."""
    from kgtool.train.run_folder import read_run_json  # lazy: CLI start-up
    from kgtool.train.runs import train  # lazy: CLI start-up

    budget = r.budget
    for entry in r.models:
        tcfg = _train_config(r, entry)
        model = tcfg.model
        unfinished = r.store.root / "runs" / tcfg.run_name / ".inprogress"
        if unfinished.is_dir() and not r.force and budget.train_minutes:
            # an interrupted hour-long run continues for what is left of its budget
            spent = float(read_run_json(unfinished / "state.json").get("wall_s", 0.0)) / 60
            r.say(f"train        continuing the unfinished run {unfinished} ({spent:.0f} of "
                  f"{budget.train_minutes:g} minutes trained)")
            tr = train(r.store, tcfg, resume=tcfg.run_name, progress=r.progress,
                       overrides={"minutes": max(1.0, budget.train_minutes - spent)})
        else:
            restart = unfinished.is_dir() and not r.force
            if restart:  # an interrupted earlier attempt: restarted (kgtool train --resume continues instead)
                r.say(f"train        discarding the unfinished run {unfinished} and training {model} again")
            tr = train(r.store, tcfg, force=r.force or restart, progress=r.progress,
                       features=r.features_ref if model in r.visual else None)
        if tr.artifact is None:  # Ctrl-C: the run stays unfinished, resumable, never the latest version
            raise KgtoolError(f"training {model} was {tr.status}; it stays unfinished in {tr.run_dir} (kgtool train "
                              f"--resume {tcfg.run_name} continues it; the next kgtool pipeline "
                              + (f"continues it for the rest of its {budget.train_minutes:g} minutes)"
                                 if budget.train_minutes else "trains it again)"), 130)
        if tr.status not in ("finished", "reused"):
            raise KgtoolError(f"training {model} was {tr.status}; no evaluation of a partial run")
        r.run_refs.append(str(tr.artifact.path))
        r.record("train", tr.artifact, tr.reused, f"({tr.episodes:,} episodes)")


def _episodes_stage(r: _Run) -> None:
    """6. The episode list."""
    from kgtool.evaluate.config import EpisodesConfig  # lazy: CLI start-up
    from kgtool.evaluate.episodes import generate_episodes  # lazy: CLI start-up

    per_room = r.budget.eval_per_room
    ep = generate_episodes(r.store, EpisodesConfig(per_room=per_room, seed=r.cfg.seed, rooms=ROOMS,
                                                   name=f"pipeline-{per_room}", scenes=r.scenes_ref),
                           force=r.force)
    r.episodes = ep.artifact
    r.record("episodes", ep.artifact, ep.reused, f"({len(ep.episodes)} episodes)")


def _eval_stage(r: _Run) -> None:
    """7. Evaluation and report."""
    from kgtool.evaluate.config import EvalConfig  # lazy: CLI start-up
    from kgtool.evaluate.stage import evaluate  # lazy: CLI start-up

    assert r.episodes is not None
    cfg, budget = r.cfg, r.budget
    ecfg = EvalConfig(runs=tuple(r.run_refs), random=cfg.random, episodes=str(r.episodes.path),
                      scenes=r.scenes_ref, stop=tuple(cfg.stop), seeds=budget.eval_seeds, seed=cfg.seed,
                      report=cfg.report, bootstrap=budget.bootstrap, name="pipeline", workers=r.workers,
                      graph_controls=cfg.graph_controls)
    ev = evaluate(r.store, ecfg, force=r.force)
    r.record("eval", ev.artifact, ev.reused)
    r.result.report, r.result.table, r.result.graph_controls = ev.report, ev.table, ev.graph_controls
    r.result.eval_artifact = ev.artifact


STAGES: tuple[Callable[[_Run], None], ...] = (_graph_stage, _embeddings_stage, _scenes_stage, _m_stage,
                                              _features_stage, _train_stage, _episodes_stage, _eval_stage)
"""The pipeline's stages in order; each reads what the earlier ones made and records its artifacts."""


def run_pipeline(store: ArtifactStore, cfg: PipelineConfig = PipelineConfig(), force: bool = False,
                 log: Callable[[str], None] | None = None, progress: bool = True) -> PipelineResult:
    """Run every stage in order (:data:`STAGES`); ``log`` receives one line per finished stage."""
    run = _checked(store, cfg, force, log, progress)
    for stage in STAGES:
        stage(run)
    return run.result


def visual_stages(store: ArtifactStore, budget: Budget, scenes_ref: str, weights, workers: int, force: bool,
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


def with_bar(enabled: bool, label: str, total: int, fn):
    """Run ``fn(tick)`` under a rich progress bar on stderr (``tick(k)`` advances it)."""
    if not enabled:
        return fn(None)
    from kgtool.console import progress_bar  # lazy: CLI start-up

    with progress_bar(True, label, total) as tick:
        return fn(tick)
