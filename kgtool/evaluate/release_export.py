"""``kgtool scenes export --format mjolnir``: everything the released MJOLNIR code (cassieqiuyd/MJOLNIR) reads
with its default flags, as one artifact ``mjolnir/<name>/vN/``::

    data/thor_v1_offline_data/FloorPlanN/   graph.json, grid.json, visible_object_map.json, objects_bb.json
                                            (the release's layout: type keys, every state), metadata.json,
                                            resnet18_featuremap.hdf5 (from a features artifact)
    data/gcn/adjmat.dat                     torch.save of the graph's (V, V) int64 adjacency (a tensor, which
                                            its ``torch.load`` + ``normalize_adj`` read on old and new torch)
    data/gcn/objects.txt                    the node order, one type per line
    data/thor_glove/glove_thorv1_300.hdf5   one float64 (D,) dataset per type
    data/c2p_prob.json                      {Room: {target: {parent: p}}} from every room's M
    test_val_split/<room>_test.pkl          an episode list as the release's TestValEpisode reads it
    test_val_split/<room>_val.pkl           (scene, state, task_data, goal_object_type, room, glove_embedding)

The release opens ``./data/...`` and ``test_val_split/...`` relative to its working directory, so both
folders are linked into its checkout (docs/scenes.md shows the commands).
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.evaluate.episodes import Episode, StateLookup, load_episodes
from kgtool.evaluate.release_pickle import StateRecord, write_release_pickle
from kgtool.rewards.matrix import c2p_room_key, load_partial_reward_matrix
from kgtool.scenes.savn import write_savn_scene
from kgtool.sim.scene import AGENT_Y
from kgtool.train.inputs import read_embeddings, read_graph
from kgtool.vision.feature_set import load_features
from kgtool.vision.savn_io import FEATURES_FILE
from kgtool.vocab import DEFAULT_ROOMS, floorplan_id

STAGE = "mjolnir"
OFFLINE_DIR, SPLIT_DIR = "data/thor_v1_offline_data", "test_val_split"
GLOVE_FILE, ADJ_FILE, OBJECTS_FILE, C2P_FILE = ("data/thor_glove/glove_thorv1_300.hdf5", "data/gcn/adjmat.dat",
                                                "data/gcn/objects.txt", "data/c2p_prob.json")
RELEASE_DIM = 300  # models/mjolnir_o.py: torch.zeros(n, 300), Linear(401, 401) = n + 300
RELEASE_EVAL_EPISODES = 250  # main_eval.py: 250 episodes per room type, in the pickle's order


@dataclass(frozen=True)
class MjolnirExportConfig:
    """Parameters of the MJOLNIR export (references of the upstream artifacts; None: the latest)."""

    scenes: str | None = None
    floorplans: tuple[int, ...] = ()  # empty: every floorplan of the scene set
    graph: str | None = None
    embeddings: str | None = None
    features: str | None = None  # None: the scene set's latest features artifact, when there is one
    episodes: str | None = None  # the test list (None: episodes/default)
    val_episodes: str | None = None  # the validation list (None: no _val.pkl)
    name: str | None = None


@dataclass
class MjolnirExport:
    artifact: Artifact
    reused: bool
    notes: list[str] = field(default_factory=list)


def _features(store: ArtifactStore, cfg: MjolnirExportConfig, scenes: Artifact):
    if cfg.features is not None:
        return load_features(store, cfg.features)
    try:
        return load_features(store, None, scenes=scenes)
    except KgtoolError:
        return None


def _check_feature_keys(path: Path, states: Sequence[str]) -> None:
    import h5py  # lazy: h5py

    try:
        with h5py.File(path, "r") as f:
            keys = set(f.keys())
    except OSError as exc:
        raise KgtoolError(f"{path}: cannot read HDF5 ({exc})") from None
    missing = [s for s in states if s not in keys]
    if missing:
        raise KgtoolError(f"{path}: no feature map for {len(missing)} of {len(states)} states (first: {missing[0]}); "
                          f"rebuild the features for this scene set")


def _link(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)  # feature files are large: no copy on the same file system
    except OSError:
        shutil.copyfile(src, dst)


def _write_glove(path: Path, types: Sequence[str], vectors: np.ndarray) -> None:
    import h5py  # lazy: h5py

    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        for t, v in zip(types, vectors):
            f.create_dataset(t, data=np.asarray(v, dtype=np.float64))


def _write_adjacency(path: Path, adjacency: np.ndarray) -> None:
    import torch  # lazy: torch

    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(torch.from_numpy(np.ascontiguousarray(adjacency, dtype=np.int64)), path)


def episode_records(episodes: Sequence[Episode], scene_set, vis_ids: dict[int, set[str]], agent_y: dict[int, float],
                    vectors: dict[str, np.ndarray], source: str) -> tuple[dict[str, list[dict[str, Any]]], int]:
    """Per room, the release's TestValEpisode records of ``episodes`` (unreachable ones left out: the release
    could never succeed on them and kgtool's metrics leave them out too); returns (records, left out)."""
    out: dict[str, list[dict[str, Any]]] = {}
    dropped = 0
    lookups: dict[int, StateLookup] = {}
    for e in episodes:
        if e.floorplan not in vis_ids:
            raise KgtoolError(f"{source}: episode {e.id}: {floorplan_id(e.floorplan)} is not among the exported "
                              "floorplans")
        world = scene_set.world(e.floorplan)
        lookup = lookups.setdefault(e.floorplan, StateLookup(world.states))
        s = lookup.get(e.start)
        if s is None:
            raise KgtoolError(f"{source}: episode {e.id}: start {e.start} is not a state of "
                              f"{floorplan_id(e.floorplan)}")
        if e.target not in vectors:
            raise KgtoolError(f"{source}: episode {e.id}: target {e.target} is not a node of the graph")
        ids = sorted(o.object_id for o in world.objects if o.type == e.target and o.object_id in vis_ids[e.floorplan])
        if e.optimal_length < 1 or not ids:
            dropped += 1
            continue
        x, z, rot, hor = (float(v) for v in world.states[s].split("|"))
        out.setdefault(e.room, []).append({
            "scene": floorplan_id(e.floorplan), "state": StateRecord(x, agent_y[e.floorplan], z, int(rot), int(hor)),
            "task_data": ids, "goal_object_type": e.target, "room": c2p_room_key(e.room),
            "glove_embedding": [float(v) for v in vectors[e.target]]})
    return out, dropped


def export_mjolnir(store: ArtifactStore, cfg: MjolnirExportConfig, force: bool = False,
                   progress: Callable[[int], None] | None = None) -> MjolnirExport:
    """Write the release's ``data/`` and ``test_val_split/`` for (part of) a scene set (see the module docstring)."""
    from kgtool.scenes.store import load_scene_set  # lazy: the scene stage

    scene_set = load_scene_set(store, cfg.scenes)
    assert scene_set.artifact is not None  # loaded from the store
    plans = list(cfg.floorplans) or scene_set.floorplans()
    for fp in plans:
        scene_set.scene(fp)  # unknown floorplan: one line before anything is written
    graph_art = store.resolve(cfg.graph, "graph")
    graph = read_graph(graph_art)
    types = graph.types
    emb_art = store.resolve(cfg.embeddings, "embeddings")
    vectors = read_embeddings(emb_art, types, graph_art.ref)
    rooms, m_arts = _c2p_rooms(store)
    fs = _features(store, cfg, scene_set.artifact)
    lists = _episode_lists(store, cfg)
    notes = _input_notes(emb_art, vectors, fs, scene_set.artifact.name)
    worlds = {fp: scene_set.world(fp) for fp in plans}
    vis_ids = {fp: {w.objects[int(i)].object_id for i in np.unique(w.visible_obj)} for fp, w in worlds.items()}
    agent_y = {fp: round(float(w.scene.extras.get("floor_y", 0.0)) + AGENT_Y, 4) for fp, w in worlds.items()}
    split_records, counts = _split_records(lists, scene_set, vis_ids, agent_y, dict(zip(types, vectors)), notes)
    feature_files = {}
    if fs is not None:
        for fp in plans:
            feature_files[fp] = fs.path(fp)
            _check_feature_keys(feature_files[fp], worlds[fp].states)
    upstream = [a for a in (scene_set.artifact, graph_art, emb_art, *m_arts, lists["test"][0],
                            lists.get("val", (None,))[0], fs.artifact if fs is not None else None) if a is not None]
    build = store.begin(STAGE, cfg.name or scene_set.artifact.name,
                        params={"floorplans": plans, "lists": sorted(lists), "features": fs is not None,
                                "box_layout": "release"}, upstream=upstream)
    if build.existing is not None and not force:
        return MjolnirExport(build.existing, True, list(build.existing.manifest.get("notes", notes)))
    with build as workdir:
        for fp in plans:
            folder = workdir / OFFLINE_DIR / worlds[fp].scene.scene_id
            write_savn_scene(worlds[fp], folder, box_layout="release", features=False)
            if fp in feature_files:
                _link(feature_files[fp], folder / FEATURES_FILE)
            if progress is not None:
                progress(1)
        _write_data_files(workdir, types, graph.adjacency, vectors, rooms)
        (workdir / SPLIT_DIR).mkdir()
        for split, per_room in split_records.items():
            for room, recs in per_room.items():
                write_release_pickle(workdir / SPLIT_DIR / f"{room}_{split}.pkl", recs)
        build.extra.update({"episodes": counts, "features": fs.artifact.ref if fs is not None else None,
                            "word_vector_dim": int(vectors.shape[1]), "notes": notes})
    assert build.artifact is not None
    return MjolnirExport(build.artifact, False, notes)


def _c2p_rooms(store: ArtifactStore) -> tuple[dict[str, Any], list[Artifact]]:
    """Every room's partial-reward table in the release's c2p_prob.json layout, and the m artifacts read."""
    rooms: dict[str, Any] = {}
    m_arts = []
    for room in DEFAULT_ROOMS:
        try:
            m = load_partial_reward_matrix(store, room)
        except KgtoolError:
            raise KgtoolError(f"no m/{room} artifact under {store.root}: the release reads one data/c2p_prob.json "
                              f"with every room; run `kgtool build-m --room {room}` first") from None
        rooms.update(m.to_c2p())
        if m.artifact is not None:
            m_arts.append(m.artifact)
    return rooms, m_arts


def _episode_lists(store: ArtifactStore, cfg: MjolnirExportConfig) -> dict[str, tuple[Artifact, list[Episode]]]:
    """The test episode list (and the validation one when given), as (artifact, episodes) by split."""
    try:
        test_art, test_eps = load_episodes(store, cfg.episodes)
    except KgtoolError as exc:
        raise KgtoolError(f"{exc}; the export writes test_val_split/ from a kgtool episode list: run `kgtool episodes "
                          f"--floorplans ...` over the exported floorplans, or pass --episodes") from None
    lists = {"test": (test_art, test_eps)}
    if cfg.val_episodes is not None:
        lists["val"] = load_episodes(store, cfg.val_episodes)
    return lists


def _input_notes(emb_art: Artifact, vectors: np.ndarray, fs, scenes_name: str) -> list[str]:
    """What the release will lack from these inputs: 300-d word vectors, the feature maps."""
    notes = []
    if vectors.shape[1] != RELEASE_DIM:
        notes.append(f"{emb_art.ref} has {vectors.shape[1]}-d word vectors; the release's network is built for "
                     f"{RELEASE_DIM}-d (torch.zeros(n, 300) in models/mjolnir_o.py): export a 300-d GloVe table "
                     f"(`kgtool export-glove --glove glove.840B.300d.txt`) and pass it as --embeddings")
    if fs is None:
        notes.append("no features artifact for this scene set, so no resnet18_featuremap.hdf5: the release's offline "
                     f"controller opens it for every floorplan; run `kgtool features build --scenes "
                     f"{scenes_name}` and export again (or pass --features)")
    return notes


def _split_records(lists: dict[str, tuple[Artifact, list[Episode]]], scene_set, vis_ids: dict[int, set[str]],
                   agent_y: dict[int, float], by_type: dict[str, np.ndarray], notes: list[str]
                   ) -> tuple[dict[str, dict[str, list[dict[str, Any]]]], dict[str, dict[str, int]]]:
    """Every split's records per room and their counts, every episode checked before anything is written; the
    episodes left out and the lists too short for the release's evaluation are added to ``notes``."""
    split_records, counts = {}, {}
    for split, (art, eps) in lists.items():
        per_room, dropped = episode_records(eps, scene_set, vis_ids, agent_y, by_type, art.ref)
        split_records[split] = per_room
        counts[split] = {room: len(recs) for room, recs in per_room.items()}
        if dropped:
            notes.append(f"{art.ref}: {dropped} episodes whose target is never visible left out of the {split} lists")
        short = [f"{room} ({n})" for room, n in counts[split].items() if n < RELEASE_EVAL_EPISODES]
        if short and split == "test":
            notes.append(f"the release's main_eval.py runs {RELEASE_EVAL_EPISODES} episodes per room in list order "
                         f"and stops with an IndexError on a shorter list: {', '.join(short)}")
    return split_records, counts


def _write_data_files(workdir: Path, types: Sequence[str], adjacency: np.ndarray, vectors: np.ndarray,
                      rooms: dict[str, Any]) -> None:
    """data/'s shared files: the object list, the adjacency, the word vectors and c2p_prob.json."""
    (workdir / OBJECTS_FILE).parent.mkdir(parents=True, exist_ok=True)
    (workdir / OBJECTS_FILE).write_text("".join(f"{t}\n" for t in types), encoding="utf-8")
    _write_adjacency(workdir / ADJ_FILE, adjacency)
    _write_glove(workdir / GLOVE_FILE, types, vectors)
    (workdir / C2P_FILE).write_text(json.dumps(rooms, indent=1) + "\n", encoding="utf-8")
