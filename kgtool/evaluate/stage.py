"""The ``eval`` stage: every run (and Random) on one episode list, the results written as an eval artifact."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.console import progress_bar
from kgtool.errors import KgtoolError
from kgtool.evaluate.config import EpisodesConfig, EvalConfig
from kgtool.evaluate.episodes import generate_episodes, load_episodes
from kgtool.evaluate.graph_controls import control_models, graph_control_rows
from kgtool.evaluate.models import (
    attach_visual_features,
    check_inputs,
    holdout_notes,
    load_models,
    reward_tables,
    scenes_ref_of,
)
from kgtool.evaluate.report import write_report
from kgtool.evaluate.runner import run_all
from kgtool.jsonio import load_json
from kgtool.scenes.store import load_scene_set
from kgtool.vocab import DEFAULT_ROOMS, RoomType, room_by_name


@dataclass
class EvalResult:
    """What the eval stage returns."""

    artifact: Artifact
    reused: bool
    report: Path  # report.md (or report.html with --report html)
    table: dict[str, dict[str, float]]  # {model: {"SR L>=1": %, "SPL L>=1": %, "SR L>=5": %, "SPL L>=5": %}}
    episodes: Artifact | None = None
    n_episodes: int = 0
    notes: list[str] = field(default_factory=list)  # e.g. a run that trained on targets the list holds out
    versus_random: list[dict[str, Any]] = field(default_factory=list)  # kgtool.evaluate.versus_random's rows
    graph_controls: dict[str, Any] = field(default_factory=dict)  # results.json's graph_controls (--graph-controls)


def evaluate(store: ArtifactStore, cfg: EvalConfig, force: bool = False,
             rooms: dict[str, RoomType] | None = None) -> EvalResult:
    """The ``eval`` stage: evaluate each run (and Random) on one episode list and write the report."""
    if not cfg.runs and not cfg.random:
        raise KgtoolError("nothing to evaluate: give --run RUN (repeatable) and/or --random")
    rooms = DEFAULT_ROOMS if rooms is None else rooms
    models = load_models(store, cfg)
    if cfg.episodes is None and not store.versions("episodes", "default"):
        # no episode list yet: draw the default one (250 per room from the test floorplans) once
        ep_res = generate_episodes(store, EpisodesConfig(scenes=cfg.scenes), rooms=rooms)
        ep_artifact, episodes = ep_res.artifact, ep_res.episodes
    else:
        ep_artifact, episodes = load_episodes(store, cfg.episodes)
    source = f"episodes {ep_artifact.ref}"
    scene_set = load_scene_set(store, cfg.scenes if cfg.scenes is not None else scenes_ref_of(ep_artifact))
    assert scene_set.artifact is not None  # loaded from the store
    check_inputs(models, episodes, scene_set, source)
    feature_artifacts = attach_visual_features(store, models, scene_set, sorted({e.floorplan for e in episodes}))
    reachable = [e for e in episodes if e.optimal_length >= 1]
    if not reachable:
        raise KgtoolError(f"{source}: no episode has a reachable target")
    episodes = reachable
    chosen = (ep_artifact.manifest.get("params") or {}).get("targets")  # the list's --targets, if any
    notes = holdout_notes(models, [t for t in chosen if any(e.target == t for e in episodes)] if chosen else None)
    room_names = list(dict.fromkeys(e.room for e in episodes))
    for r in room_names:
        room_by_name(r, rooms)
    tables, m_used = reward_tables(store, models, room_names)
    params = cfg.fingerprint_params()
    params["runs"] = [m.run.ref for m in models if m.run is not None]
    # references as resolved, so that "default", a folder path or None naming the same list reuse one version
    params["episodes"] = ep_artifact.ref
    params["scenes"] = scene_set.artifact.ref
    params["stop"] = list(cfg.stop)
    inputs = {f"checkpoint_{i}": m.checkpoint for i, m in enumerate(models) if m.checkpoint is not None}
    upstream = ([ep_artifact, scene_set.artifact] + [m.run for m in models if m.run is not None]
                + list(m_used.values()) + feature_artifacts)
    build = store.begin("eval", cfg.name, params=params, inputs=inputs, upstream=upstream)
    report_name = "report.html" if cfg.report == "html" else "report.md"
    if build.existing is not None and not force:
        done = load_json(build.existing.file("results.json"))
        return EvalResult(build.existing, True, build.existing.file(report_name), done["table1"], ep_artifact,
                          len(episodes), notes, done.get("versus_random", []), done.get("graph_controls") or {})

    parents = {r: room_by_name(r, rooms).parents for r in room_names}
    total = len(episodes) * len(models) * cfg.seeds * len(cfg.stop)
    controlled = control_models(models, cfg.graph_control_seed) if cfg.graph_controls else []
    total += len(episodes) * len(controlled) * cfg.seeds
    with progress_bar(True, "evaluating", total, unit="episodes") as advance:
        traces = run_all(models, episodes, scene_set, cfg, tables, parents, on_chunk=advance)
        control_traces = []
        if controlled:  # under the first stopping rule, each with its run's reward tables
            index = {id(m): i for i, m in enumerate(models)}
            ctables = {(ci, room): t for ci, (m, _, _) in enumerate(controlled)
                       for (mi, room), t in tables.items() if mi == index[id(m)]}
            control_traces = run_all([c for _, _, c in controlled], episodes, scene_set,
                                     replace(cfg, stop=cfg.stop[:1]), ctables, parents, on_chunk=advance)[cfg.stop[0]]
    with build as workdir:
        summary = write_report(
            workdir, cfg=cfg, models=models, episodes=episodes, traces=traces, scene_set=scene_set,
            episodes_artifact=ep_artifact, m_artifacts=m_used, rooms=rooms, episode_targets=chosen,
            graph_controls=graph_control_rows([t.result for t in traces[cfg.stop[0]] + control_traces], controlled,
                                              cfg.bootstrap, cfg.seed) if controlled else None,
            control_traces=control_traces,
        )
        build.extra["summary"] = summary["table1"]
    assert build.artifact is not None
    return EvalResult(build.artifact, False, build.artifact.file(report_name), summary["table1"], ep_artifact,
                      len(episodes), notes, summary["versus_random"], summary.get("graph_controls") or {})
