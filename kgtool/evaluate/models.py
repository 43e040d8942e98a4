"""What the ``eval`` stage evaluates: each run's chosen checkpoint (and Random) loaded as an :class:`EvalModel`,
checked against the episode list, with its visual features and its rooms' partial-reward tables."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.evaluate.config import EvalConfig
from kgtool.evaluate.episodes import Episode, StateLookup
from kgtool.rewards.matrix import load_partial_reward_matrix
from kgtool.train.checkpoints import load_trained_agent
from kgtool.vision.feature_set import load_features
from kgtool.vocab import DEFAULT_VOCABULARY, floorplan_id

RANDOM_LABEL = "Random"


@dataclass
class EvalModel:
    """One model to evaluate, loaded."""

    label: str  # the name in the tables
    model_name: str  # registry name (``mjolnir-o``, ``random``...)
    model: Any  # torch module implementing the Agent protocol, eval mode
    builder: Any  # ObservationBuilder
    types: tuple[str, ...]  # vocabulary the model was trained on
    run: Artifact | None = None
    checkpoint: Path | None = None
    episodes_trained: int | None = None
    upstream: dict[str, Any] = field(default_factory=dict)
    config: Any = None


def load_models(store: ArtifactStore, cfg: EvalConfig) -> list[EvalModel]:
    """Load each run's chosen checkpoint, and Random when asked; labels are unique."""
    models: list[EvalModel] = []
    for ref in cfg.runs:
        agent = load_trained_agent(store, ref, checkpoint=cfg.checkpoint)
        agent.model.eval()
        run = agent.run
        assert run is not None  # a run of the store
        builder = agent.observation_builder
        if builder is None:  # a run without word vectors: cosines are 0 (the model never saw any either)
            from kgtool.agents.observation import ObservationBuilder  # lazy: torch

            builder = ObservationBuilder(agent.types, np.zeros((len(agent.types), 1), dtype=np.float32))
        models.append(EvalModel(
            label=run.name, model_name=agent.model_name, model=agent.model, builder=builder,
            types=tuple(agent.types), run=run,
            checkpoint=Path(agent.checkpoint_path) if agent.checkpoint_path else None,
            episodes_trained=getattr(agent, "episodes_trained", None),
            upstream=dict(getattr(agent, "upstream", {}) or {}),
            config=getattr(agent, "config", None),
        ))
    names = [m.label for m in models]
    for m in models:
        if names.count(m.label) > 1 and m.run is not None:
            m.label = m.run.ref.removeprefix("runs/")
    if len({m.label for m in models}) < len(models):
        raise KgtoolError(f"the same run is given twice: {', '.join(cfg.runs)}")
    if cfg.random:
        from kgtool.agents.base import RandomAgent  # lazy: torch
        from kgtool.agents.observation import ObservationBuilder  # lazy: torch

        types = models[0].types if models else DEFAULT_VOCABULARY.types
        builder = ObservationBuilder(types, np.zeros((len(types), 1), dtype=np.float32))
        models.append(EvalModel(RANDOM_LABEL, "random", RandomAgent().eval(), builder, tuple(types)))
    if not models:
        raise KgtoolError("nothing to evaluate: give --run RUN (repeatable) and/or --random")
    return models


def holdout_of(model: EvalModel) -> tuple[str, ...]:
    """The target types the model's run held out of training (``kgtool train --holdout-targets``)."""
    config = model.config if isinstance(model.config, dict) else {}
    return tuple(config.get("holdout_targets") or ())


def holdout_notes(models: Sequence[EvalModel], targets: Sequence[str] | None) -> list[str]:
    """One line per run that trained on some of ``targets`` (an episode list's ``--targets``; None: none)."""
    notes = []
    for m in models:
        if not targets or m.run is None:
            continue
        trained = [t for t in targets if t not in holdout_of(m)]
        if trained:
            notes.append(f"note: run {m.run.ref} trained on {', '.join(trained)} (not held out)")
    return notes


def scenes_ref_of(episodes_artifact: Artifact) -> str | None:
    """The scenes artifact an episode list was drawn from (its manifest's upstream), when recorded."""
    for u in episodes_artifact.manifest.get("upstream", []):
        if u.get("stage") == "scenes" and u.get("path") and Path(u["path"]).is_dir():
            return u["path"]
    return None


def check_inputs(models: Sequence[EvalModel], episodes: Sequence[Episode], scene_set, source: str) -> None:
    """The bad inputs the issue names: floorplans absent from the scenes, unknown start states, targets the
    models' vocabularies do not have."""
    present = set(scene_set.scenes)
    missing = sorted({e.floorplan for e in episodes} - present)
    if missing:
        listed = ", ".join(floorplan_id(f) for f in missing[:6]) + (" ..." if len(missing) > 6 else "")
        raise KgtoolError(
            f"{source}: the episode list uses floorplans not in scenes {scene_set.artifact.ref}: {listed}"
        )
    targets = sorted({e.target for e in episodes})
    for m in models:
        if m.run is None:  # the built-in Random baseline has no vocabulary of its own
            continue
        vocab = set(m.types)
        absent = [t for t in targets if t not in vocab]
        if absent:
            raise KgtoolError(
                f"run {m.run.ref if m.run else m.label} was trained on a vocabulary of {len(m.types)} types without "
                f"the episode targets {', '.join(absent)} ({source})"
            )
    by_fp: dict[int, list[Episode]] = {}
    for e in episodes:
        by_fp.setdefault(e.floorplan, []).append(e)
    for fp, eps in by_fp.items():
        lookup = StateLookup(scene_set.world(fp).states)
        for e in eps:
            if lookup.get(e.start) is None:
                raise KgtoolError(f"{source}: episode {e.id}: start {e.start} is not a state of {floorplan_id(fp)} "
                                  f"in scenes {scene_set.artifact.ref}")


def attach_visual_features(store: ArtifactStore, models: Sequence[EvalModel], scene_set,
                           floorplans: Sequence[int]) -> list[Artifact]:
    """Models that read ResNet feature maps (``ModelSpec.needs_features``) get a visual observation builder
    over the scene set's features artifact (or, without one, the scenes' own SAVN feature files); every
    floorplan's maps are opened here, so a missing one is one clear error before any work starts."""
    from kgtool.agents.registry import model_spec  # lazy: torch

    used: dict[str, Artifact] = {}
    for m in models:
        if m.run is None:
            continue
        try:
            needs = model_spec(m.model_name).needs_features
        except KgtoolError:
            needs = False
        if not needs:
            continue
        from kgtool.vision.observe import VisualObservationBuilder  # lazy: torch

        if not isinstance(m.builder, VisualObservationBuilder):
            try:
                fs = load_features(store, scenes=scene_set.artifact)
            except KgtoolError:
                fs = None  # the scenes' own SAVN resnet18_featuremap.hdf5 files, if they have them
            m.builder = VisualObservationBuilder.wrap(m.builder, fs)
            if fs is not None:
                used[fs.artifact.ref] = fs.artifact
        for fp in floorplans:
            m.builder.maps(scene_set.world(fp), [0])
    return list(used.values())


def reward_tables(store: ArtifactStore, models: Sequence[EvalModel], rooms: Sequence[str]
                   ) -> tuple[dict[tuple[int, str], np.ndarray], dict[str, Artifact]]:
    """Per (model, room) the Pr(target | type) table of the room's M, from the run's upstream when it names
    one, else the latest m/<room>; rooms without an M artifact score rewards without parent rewards."""
    tables: dict[tuple[int, str], np.ndarray] = {}
    used: dict[str, Artifact] = {}
    for room in rooms:
        for mi, m in enumerate(models):
            ref = None
            up = m.upstream.get("m")
            if isinstance(up, dict):
                up = up.get(room)
            if isinstance(up, (list, tuple)):
                up = next((a for a in up if getattr(a, "name", None) == room), None)
            if isinstance(up, Artifact) and up.name == room:
                ref = str(up.path)
            try:
                matrix = load_partial_reward_matrix(store, room, ref)
            except KgtoolError:
                continue
            tables[(mi, room)] = matrix.prob_table(m.builder.types)
            if matrix.artifact is not None:
                used[room] = matrix.artifact
    return tables, used
