"""The build-m stage: count, normalise and write ``m/<room>/vN`` (or reuse an identical version).

For each target type t and parent type p of a room, M counts the target instances that lie within a radius
(1 m) of an instance of p, over the room's training floorplans (``kgtool.rewards.counting``), and normalises
each target's row over the parents. The options are ``kgtool.rewards.config.MConfig``; ``plan_rooms`` checks
them before any scene is loaded, ``resolve_config`` fills in a room's defaults against the scene source.
"""

from __future__ import annotations

import csv
import hashlib
import json
import sys
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.console import ProgressDisplay
from kgtool.errors import KgtoolError
from kgtool.figures import heatmap
from kgtool.rewards.compare import Comparison, compare_matrix, load_reference, write_comparison
from kgtool.rewards.config import MConfig
from kgtool.rewards.counting import Counts, count_near
from kgtool.rewards.markdown import matrix_markdown
from kgtool.rewards.matrix import STAGE, PartialRewardMatrix, normalise_rows, read_matrix_folder
from kgtool.scenes.model import Scene
from kgtool.scenes.sources import SceneSource
from kgtool.vocab import DEFAULT_ROOMS, DEFAULT_VOCABULARY, RoomType, Vocabulary, floorplan_id, room_by_name

__all__ = ["MConfig", "MResult", "build_partial_reward_matrices", "build_partial_reward_matrix", "check_types",
           "plan_rooms", "resolve_config", "rooms_to_build"]


@dataclass
class MResult:
    """What one build-m run produced for one room."""

    artifact: Artifact
    matrix: PartialRewardMatrix
    reused: bool
    counts: Counts | None = None  # None when reused
    zero_rows: list[str] = field(default_factory=list)
    missing_floorplans: list[int] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    comparison: Comparison | None = None  # when a reference was given


def check_types(kind: str, names: Sequence[str], vocab: Vocabulary) -> tuple[str, ...]:
    names = tuple(n.strip() for n in names if n.strip())
    if not names:
        raise KgtoolError(f"no {kind} types given")
    for n in names:
        if n not in vocab:
            raise KgtoolError(f"{kind[:-1]} {n!r} is not in the vocabulary ({vocab.source})")
    dup = [n for n in set(names) if names.count(n) > 1]
    if dup:
        raise KgtoolError(f"{kind[:-1]} {dup[0]!r} is listed twice")
    return names


def rooms_to_build(room: str, rooms: Mapping[str, RoomType]) -> list[str]:
    """``--room``: ``all`` (every room of ``rooms``) or one room name, as canonical names."""
    if room.strip().lower() == "all":
        return list(rooms)
    return [room_by_name(room, dict(rooms)).name]


def _check_room(cfg: MConfig, vocab: Vocabulary, rooms: Mapping[str, RoomType] | None
                ) -> tuple[RoomType, tuple[str, ...], tuple[str, ...]]:
    """The room of ``cfg``, its split and its target and parent types checked: (room, targets, parents)."""
    room = room_by_name(cfg.room, dict(rooms) if rooms is not None else None)
    room.split(cfg.split)  # an unknown split fails here
    cfg.check()
    targets = check_types("targets", cfg.targets if cfg.targets is not None else room.targets, vocab)
    parents = check_types("parents", cfg.parents if cfg.parents is not None else room.parents, vocab)
    return room, targets, parents


def plan_rooms(cfg: MConfig, room: str, *, vocab: Vocabulary = DEFAULT_VOCABULARY,
               rooms: Mapping[str, RoomType] | None = None, reference: str | Path | None = None) -> list[str]:
    """The rooms ``--room`` names, every one checked against the vocabulary, the rooms and the reference before
    any scene is loaded (loading may generate or import scenes)."""
    room_defs = dict(rooms) if rooms is not None else dict(DEFAULT_ROOMS)
    names = rooms_to_build(room, room_defs)
    if len(names) > 1 and (cfg.floorplans is not None or cfg.targets is not None or cfg.parents is not None):
        raise KgtoolError("--floorplans, --targets and --parents need a single --room, not 'all'")
    for name in names:
        _check_room(replace(cfg, room=name), vocab, room_defs)
        if reference is not None:
            load_reference(reference, name)
    return names


def resolve_config(cfg: MConfig, source: SceneSource, vocab: Vocabulary = DEFAULT_VOCABULARY,
                   rooms: Mapping[str, RoomType] | None = None) -> tuple[RoomType, MConfig, list[int], list[str]]:
    """Validate a config against the vocabulary, the rooms and the scene source, before anything is written.

    Returns the room, the config with targets, parents and floorplans filled in, the default floorplans
    missing from the source, and warnings.
    """
    room, targets, parents = _check_room(cfg, vocab, rooms)
    warns: list[str] = []
    missing: list[int] = []
    if cfg.floorplans is not None:
        plans = list(dict.fromkeys(int(f) for f in cfg.floorplans))
        absent = [f for f in plans if f not in source.scenes]
        if absent:
            raise KgtoolError(f"{source.label}: has no floorplan {', '.join(floorplan_id(f) for f in absent)}")
        for f in plans:
            rt = source.scenes[f].room_type
            if rt != room.name:
                raise KgtoolError(f"{source.label}: {floorplan_id(f)} is a {rt} floorplan, not a {room.name} one")
    else:
        wanted = list(room.split(cfg.split))
        plans = [f for f in wanted if f in source.scenes]
        missing = [f for f in wanted if f not in source.scenes]
        if not plans:
            raise KgtoolError(
                f"{source.label}: no {cfg.split} floorplans of {room.name} "
                f"({floorplan_id(wanted[0])}-{wanted[-1]}) in this scene source" if wanted else
                f"{source.label}: room {room.name} has no {cfg.split} floorplans"
            )
        if missing:
            warns.append(f"{len(missing)} of the {len(wanted)} {cfg.split} floorplans of {room.name} are not in "
                         f"{source.label}: {', '.join(map(str, missing))}")
    for f in plans:
        scene = source.scenes[f]
        if not scene.objects or scene.extras.get("positions") is False:
            raise KgtoolError(f"{source.label}: {floorplan_id(f)} has no object positions (the source lists no "
                              f"objects with a 3-D centre), so nothing can be counted")
    resolved = MConfig(room.name, float(cfg.radius), cfg.distance, cfg.count, targets, parents, tuple(plans),
                       cfg.split)
    return room, resolved, missing, warns


def _scenes_digest(scenes: Sequence[Scene], types: set[str]) -> str:
    h = hashlib.sha256()
    for s in scenes:
        h.update(f"{s.floorplan}|{s.room_type}\n".encode())
        for o in sorted((o for o in s.objects if o.type in types), key=lambda o: o.object_id):
            h.update(f"{o.object_id}|{o.type}|{o.center[0]!r}|{o.center[1]!r}|{o.center[2]!r}\n".encode())
    return h.hexdigest()


def _write_outputs(folder: Path, m: PartialRewardMatrix, counts: Counts, cfg: MConfig, source_label: str,
                   warns: Sequence[str]) -> None:
    with open(folder / "M.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["target"] + list(m.parents))
        for t, row in zip(m.targets, m.values):
            w.writerow([t] + [f"{v:.6f}" for v in row])
    np.save(folder / "M.npy", m.values)
    with open(folder / "counts.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["target", "parent", "count", "n_floorplans", "floorplans"])
        for i, t in enumerate(m.targets):
            for j, p in enumerate(m.parents):
                per = counts.by_floorplan[:, i, j]
                where = ";".join(f"{floorplan_id(fp)}:{int(c)}" for fp, c in zip(counts.floorplans, per) if c)
                w.writerow([t, p, int(counts.total[i, j]), int((per > 0).sum()), where])
    with open(folder / "counts_by_floorplan.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["floorplan", "target", "parent", "count"])
        for k, fp in enumerate(counts.floorplans):
            for i, t in enumerate(m.targets):
                for j, p in enumerate(m.parents):
                    if counts.by_floorplan[k, i, j]:
                        w.writerow([fp, t, p, int(counts.by_floorplan[k, i, j])])
    (folder / "c2p_prob.json").write_text(json.dumps(m.to_c2p(), indent=2) + "\n", encoding="utf-8")
    (folder / "M.md").write_text(matrix_markdown(m, cfg, source_label, counts, warns), encoding="utf-8")
    heatmap(m.values, m.targets, m.parents, folder / "M.png", vmin=0.0, vmax=1.0,
            title=f"M ({m.room}): Pr(target | parent), r = {cfg.radius:g} m", colorbar_label="Pr(target | parent)")


def build_partial_reward_matrix(
    store: ArtifactStore,
    cfg: MConfig,
    source: SceneSource,
    *,
    reference: str | Path | None = None,
    force: bool = False,
    vocab: Vocabulary = DEFAULT_VOCABULARY,
    rooms: Mapping[str, RoomType] | None = None,
    show_progress: bool = False,
) -> MResult:
    """The build-m stage for one room: count, normalise, write ``m/<room>/vN`` (or reuse an identical one)."""
    return _build_resolved(store, resolve_config(cfg, source, vocab, rooms), source, reference=reference,
                           force=force, vocab=vocab, show_progress=show_progress)


def _build_resolved(store: ArtifactStore, resolved: tuple[RoomType, MConfig, list[int], list[str]],
                    source: SceneSource, *, reference: str | Path | None, force: bool, vocab: Vocabulary,
                    show_progress: bool) -> MResult:
    room, rcfg, missing, warns = resolved
    ref = load_reference(reference, room.name) if reference is not None else None  # validated before begin
    chosen = [source.scenes[f] for f in rcfg.floorplans or ()]
    params = asdict(rcfg)
    params["scenes"] = source.label if source.artifact is None else source.artifact.ref
    params["scenes_importer"] = source.importer
    params["scenes_digest"] = _scenes_digest(chosen, set(rcfg.targets or ()) | set(rcfg.parents or ()))
    params["vocabulary"] = vocab.source
    params["reference"] = None if ref is None else (str(ref.path) if ref.path else str(reference))
    inputs = {}
    if source.input_path is not None:
        inputs["scenes"] = source.input_path
    if ref is not None and ref.path is not None:
        inputs["reference"] = ref.path
    build = store.begin(STAGE, room.name, params=params, inputs=inputs,
                        upstream=[source.artifact] if source.artifact is not None else [])
    if build.existing is not None and not force:
        m = read_matrix_folder(build.existing.path, artifact=build.existing)
        comparison = compare_matrix(m, ref) if ref is not None else None
        return MResult(build.existing, m, True, None, m.zero_rows, missing,
                       list(build.existing.manifest.get("warnings", [])), comparison)

    counts = _count_with_progress(chosen, rcfg, show_progress)
    values = normalise_rows(counts.total)
    m = PartialRewardMatrix(room.name, rcfg.targets or (), rcfg.parents or (), values)
    zero = m.zero_rows
    for t in zero:
        if counts.target_instances[m.targets.index(t)] == 0:
            warns.append(f"target {t} has no positioned instance in these floorplans: its row is all zero")
        else:
            warns.append(f"target {t} is never within {rcfg.radius:g} m of a parent: its row is all zero")
    for j, p in enumerate(m.parents):
        if counts.parent_instances[j] == 0:
            warns.append(f"parent {p} has no positioned instance in these floorplans: its column is empty")
    comparison = compare_matrix(m, ref) if ref is not None else None
    with build as workdir:
        _write_outputs(workdir, m, counts, rcfg, source.label,
                       [w for w in warns if "row is all zero" not in w and "column is empty" not in w])
        if comparison is not None:
            write_comparison(comparison, workdir)
        build.extra["warnings"] = warns
        build.extra["zero_rows"] = zero
        build.extra["missing_floorplans"] = missing
        if source.warnings:
            build.extra["importer_warnings"] = list(source.warnings)
        build.extra["stats"] = {
            "floorplans": len(chosen),
            "target_instances": dict(zip(m.targets, counts.target_instances.tolist())),
            "parent_instances": dict(zip(m.parents, counts.parent_instances.tolist())),
            "targets_near_no_parent": dict(zip(m.targets, counts.lonely_targets.tolist())),
            "counted": int(counts.total.sum()),
        }
        if comparison is not None:
            build.extra["reference"] = {"name": comparison.reference, "mean_l1": comparison.mean_l1,
                                        "argmax_agree": list(comparison.agreements)}
    artifact = build.artifact
    assert artifact is not None
    m.artifact = artifact
    m.source = str(artifact.path)
    return MResult(artifact, m, False, counts, zero, missing, warns, comparison)


def _count_with_progress(scenes: Sequence[Scene], cfg: MConfig, show: bool) -> Counts:
    if not show:
        return count_near(scenes, cfg.targets or (), cfg.parents or (), cfg.radius, cfg.distance, cfg.count)
    with ProgressDisplay(sys.stderr.isatty(), transient=True) as bar:
        task = bar.task(f"counting {cfg.room}", len(scenes), unit="floorplans")
        return count_near(scenes, cfg.targets or (), cfg.parents or (), cfg.radius, cfg.distance, cfg.count,
                          progress=lambda k: bar.update(task, completed=k))


def build_partial_reward_matrices(
    store: ArtifactStore,
    rooms_to_build: Sequence[str],
    cfg: MConfig,
    source: SceneSource,
    *,
    reference: str | Path | None = None,
    force: bool = False,
    vocab: Vocabulary = DEFAULT_VOCABULARY,
    rooms: Mapping[str, RoomType] | None = None,
    show_progress: bool = False,
) -> list[MResult]:
    """build-m for several rooms (``--room all``): every room is resolved (once) before any is written."""
    if not rooms_to_build:
        raise KgtoolError("no room to build")
    resolved = []
    for name in rooms_to_build:
        one = resolve_config(replace(cfg, room=name), source, vocab, rooms)
        if reference is not None:
            load_reference(reference, one[0].name)
        resolved.append(one)
    return [_build_resolved(store, one, source, reference=reference, force=force, vocab=vocab,
                            show_progress=show_progress) for one in resolved]

