"""The upstream artifacts of a training run, read and checked against each other.

graph (objects.txt, adjacency.npy, adjacency_weighted.npy) + embeddings (vocab.txt, embeddings.npy) + M per
room (through ``load_partial_reward_matrix``) + a scene set (through ``load_scene_set``) -> the arrays the
model and the batched environment need.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.embeddings.transform import prepare_vectors
from kgtool.errors import KgtoolError
from kgtool.graph.controls import control_adjacency
from kgtool.rewards.matrix import load_partial_reward_matrix
from kgtool.scenes.store import load_scene_set
from kgtool.train.options import model_options
from kgtool.vocab import DEFAULT_ROOMS, RoomType, floorplan_id, room_by_name


@dataclass
class GraphInputs:
    types: tuple[str, ...]
    adjacency: np.ndarray  # int64 (V, V)
    adjacency_weighted: np.ndarray | None
    artifact: Artifact | None = None


@dataclass
class TrainingInputs:
    """Everything resolved: model inputs, worlds, reward tables and the upstream artifacts."""

    types: tuple[str, ...]
    adjacency: np.ndarray
    adjacency_weighted: np.ndarray | None
    word_vectors: np.ndarray  # float32 (V, D) in node order
    rooms: tuple[RoomType, ...]
    train_worlds: list  # EnvWorld
    val_worlds: list  # EnvWorld
    prob_tables: dict[str, np.ndarray]  # room -> (V, V) Pr(target | type); empty without partial rewards
    upstream: list[Artifact] = field(default_factory=list)
    scenes_ref: str | None = None
    extra_model_inputs: dict[str, Any] = field(default_factory=dict)  # visual models: e.g. the encoder's class head
    vectors: str = "raw"  # how word_vectors were prepared from the embeddings artifact (with_vectors)
    graph_control: str = ""  # the control graph replacing the artifact's (with_graph_control), e.g. "empty"

    def model_inputs(self, train_adjacency: bool, hidden_size: int, dropout: float | None,
                     prev_action: str = "index", graph_unit: str = "relu", graph_init: str = "default"
                     ) -> dict[str, Any]:
        """The registry factory's keyword arguments (``dropout`` None: the model's own default;
        ``graph_unit`` and ``graph_init`` only when not the release's, so earlier checkpoints' inputs stay as they
        were)."""
        return {
            "types": self.types, "adjacency": self.adjacency,
            "adjacency_weighted": self.adjacency_weighted if self.adjacency_weighted is not None else self.adjacency,
            "word_vectors": self.word_vectors, "train_adjacency": train_adjacency, "hidden_size": hidden_size,
            **({} if dropout is None else {"dropout": dropout}), "prev_action": prev_action,
            **({} if graph_unit == "relu" else {"graph_unit": graph_unit}),
            **({} if graph_init == "default" else {"graph_init": graph_init}),
            **self.extra_model_inputs,
        }

    def model_inputs_for(self, cfg: Any) -> dict[str, Any]:
        """The registry factory's keyword arguments for the TrainConfig ``cfg``: the graph, the word vectors and
        ``hidden_size``, then every option declared ``model_input`` (kgtool.train.options.model_options)."""
        return {**self.model_inputs(False, cfg.hidden_size, None), **model_options(cfg)}


def _read_lines(path: Path) -> list[str]:
    try:
        lines = [ln.strip() for ln in path.read_text(encoding="utf-8").splitlines()]
    except UnicodeDecodeError as exc:
        raise KgtoolError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    return [ln for ln in lines if ln]


def _load_npy(path: Path) -> np.ndarray:
    try:
        return np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise KgtoolError(f"{path}: cannot read .npy ({exc})") from None


def read_graph(artifact: Artifact) -> GraphInputs:
    types = tuple(_read_lines(artifact.file("objects.txt")))
    adj_path = artifact.file("adjacency.npy")
    adj = _load_npy(adj_path)
    v = len(types)
    if adj.shape != (v, v):
        raise KgtoolError(f"{adj_path}: adjacency is {adj.shape}, expected ({v}, {v}) for the {v} nodes of objects.txt")
    weighted = None
    wp = artifact.path / "adjacency_weighted.npy"
    if wp.is_file():
        weighted = _load_npy(wp)
        if weighted.shape != (v, v):
            raise KgtoolError(f"{wp}: weighted adjacency is {weighted.shape}, expected ({v}, {v})")
    return GraphInputs(types, adj.astype(np.int64), None if weighted is None else weighted.astype(np.int64), artifact)


def read_embeddings(artifact: Artifact, types: Sequence[str], graph_ref: str = "the graph") -> np.ndarray:
    """The word vectors of ``types`` (in that order) from an embeddings artifact; every type must be there."""
    vocab_path = artifact.file("vocab.txt")
    vocab = _read_lines(vocab_path)
    emb_path = artifact.file("embeddings.npy")
    emb = _load_npy(emb_path)
    if emb.ndim != 2 or emb.shape[0] != len(vocab):
        raise KgtoolError(f"{emb_path}: embeddings are {emb.shape}, expected ({len(vocab)}, D) for vocab.txt")
    if not np.all(np.isfinite(emb)):
        raise KgtoolError(f"{emb_path}: embeddings contain NaN or infinite values")
    index = {t: i for i, t in enumerate(vocab)}
    missing = [t for t in types if t not in index]
    if missing:
        shown = ", ".join(missing[:5]) + (" ..." if len(missing) > 5 else "")
        raise KgtoolError(
            f"{vocab_path}: {len(missing)} node type(s) of {graph_ref} objects.txt are not in the embedding "
            f"vocabulary ({shown}); the graph and the embeddings do not match"
        )
    return np.ascontiguousarray(emb[[index[t] for t in types]], dtype=np.float32)


def resolve_inputs(store: ArtifactStore, *, graph: str | None, embeddings: str | None, scenes: str | None,
                   rooms: Sequence[str], partial_reward: bool, max_episode_steps: int,
                   m_refs: dict[str, str] | None = None,
                   progress: Callable[[str, int, int], None] | None = None) -> TrainingInputs:
    """Resolve and check every upstream artifact; precompute the training and validation worlds."""
    from kgtool.train.envs import EnvWorld, prepare_world  # lazy: torch

    graph_art = store.resolve(graph, "graph")
    g = read_graph(graph_art)
    emb_art = store.resolve(embeddings, "embeddings")
    wv = read_embeddings(emb_art, g.types, graph_art.ref)
    room_types = tuple(DEFAULT_ROOMS[r] if r in DEFAULT_ROOMS else room_by_name(r) for r in rooms)
    index = {t: i for i, t in enumerate(g.types)}
    upstream: list[Artifact] = [graph_art, emb_art]

    scene_set = load_scene_set(store, scenes)
    assert scene_set.artifact is not None  # loaded from the store
    jobs: list[tuple[RoomType, int, str]] = []
    for room in room_types:
        present = set(scene_set.floorplans(room.name))
        for fp in room.split("rl-train"):
            if fp in present:
                jobs.append((room, fp, "train"))
        for fp in room.split("val"):
            if fp in present:
                jobs.append((room, fp, "val"))
    trained = {room.name for room, _, kind in jobs if kind == "train"}
    if not trained:
        raise KgtoolError(f"{scene_set.artifact.ref}: no training floorplans of {', '.join(rooms)} in the scene set")
    room_types = tuple(r for r in room_types if r.name in trained)  # rooms the scene set has
    jobs = [j for j in jobs if j[0].name in trained]
    for room in room_types:
        if not any(t in index for t in room.targets):
            raise KgtoolError(f"{graph_art.ref}: none of the {room.name} targets are graph nodes")
    prob_tables: dict[str, np.ndarray] = {}
    if partial_reward:
        for room in room_types:
            m = load_partial_reward_matrix(store, room.name, (m_refs or {}).get(room.name))
            prob_tables[room.name] = m.prob_table(g.types)
            if m.artifact is not None:
                upstream.append(m.artifact)
    upstream.append(scene_set.artifact)
    train_worlds: list[EnvWorld] = []
    val_worlds: list[EnvWorld] = []
    for i, (room, fp, kind) in enumerate(jobs):
        if progress is not None:
            progress(f"preparing {floorplan_id(fp)}", i, len(jobs))
        world = scene_set.world(fp)
        ew = prepare_world(world, g.types, room.name, fp, [t for t in room.targets if t in index])
        if ew.goal:
            (train_worlds if kind == "train" else val_worlds).append(ew)
    if progress is not None:
        progress("worlds ready", len(jobs), len(jobs))
    if not train_worlds:
        raise KgtoolError(f"{scene_set.artifact.ref}: no training floorplan has a reachable target")
    return TrainingInputs(g.types, g.adjacency, g.adjacency_weighted, wv, room_types, train_worlds, val_worlds,
                          prob_tables, upstream, scene_set.artifact.ref)


def hold_out_targets(inputs: TrainingInputs, held_out: Sequence[str]) -> TrainingInputs:
    """``inputs`` whose training and validation worlds have no goal of a ``held_out`` type (worlds left with
    no goal are dropped); the types stay in ``types``, the graph, the word vectors and the reward tables.

    The worlds are copied, never changed, so the inputs given stay usable for a run without held-out targets.
    """
    if not held_out:
        return inputs
    drop = {i for i, t in enumerate(inputs.types) if t in set(held_out)}

    def keep(worlds: list) -> list:
        out = []
        for w in worlds:
            goal = {t: g for t, g in w.goal.items() if t not in drop}
            if goal:
                out.append(replace(w, goal=goal, distance={t: d for t, d in w.distance.items() if t in goal}))
        return out

    train_worlds = keep(inputs.train_worlds)
    if not train_worlds:
        raise KgtoolError(f"--holdout-targets: no training floorplan has a reachable target left once "
                          f"{', '.join(held_out)} are held out")
    return replace(inputs, train_worlds=train_worlds, val_worlds=keep(inputs.val_worlds))


def with_vectors(inputs: TrainingInputs, mode: str) -> TrainingInputs:
    """``inputs`` whose word vectors (as read from the embeddings artifact) are prepared by ``mode``
    (kgtool.embeddings.transform); the model, its checkpoints and the environment's cosines all get these."""
    if inputs.vectors != "raw":
        raise KgtoolError(f"the word vectors are already prepared ({inputs.vectors}); give the inputs as read")
    if mode == "raw":
        return inputs
    return replace(inputs, word_vectors=prepare_vectors(inputs.word_vectors, mode), vectors=mode)


def with_graph_control(inputs: TrainingInputs, control: str | None, seed: int) -> TrainingInputs:
    """``inputs`` whose adjacency (both forms) is replaced by a control graph (kgtool.graph.controls): the
    nodes, word vectors, worlds and partial rewards stay; ``control`` None leaves them as they are."""
    if control is None:
        return inputs
    weighted = inputs.adjacency_weighted
    return replace(inputs, adjacency=control_adjacency(inputs.adjacency, control, seed),
                   adjacency_weighted=None if weighted is None else control_adjacency(weighted, control, seed),
                   graph_control=f"{control}" + (f", seed {seed}" if control == "rewired" else ""))


def inputs_line(inputs: TrainingInputs) -> str:
    """One line naming the graph, word vectors (with their width) and scenes a run trains on: ``--graph`` and
    ``--embeddings`` default to the store's latest, which need not be what ``kgtool pipeline`` built."""
    refs = {a.stage: a.ref for a in inputs.upstream if a.stage in ("graph", "embeddings", "scenes")}
    control = f" ({inputs.graph_control})" if inputs.graph_control else ""
    parts = [f"graph {refs.get('graph', 'given')}{control}",
             f"word vectors {refs.get('embeddings', 'given')} ({inputs.word_vectors.shape[1]}-d"
             + ("" if inputs.vectors == "raw" else f", {inputs.vectors}") + ")"]
    if "scenes" in refs or inputs.scenes_ref:
        parts.append(f"scenes {refs.get('scenes', inputs.scenes_ref)}")
    return "inputs: " + ", ".join(parts)


def missing_targets_note(inputs: TrainingInputs) -> str | None:
    """One line naming the rooms' targets (of the vocabulary) that no training floorplan shows from a reachable
    state (a scene set without some of the paper's types: ALFRED's kitchens have no toaster): no episode trains
    on them. None when every target of every trained room is there."""
    index = {t: i for i, t in enumerate(inputs.types)}
    parts = []
    for room in inputs.rooms:
        present = set().union(*(w.goal for w in inputs.train_worlds if w.room == room.name))
        missing = [t for t in room.targets if t in index and index[t] not in present]
        if missing:
            parts.append(f"{', '.join(missing)} ({room.name})")
    if not parts:
        return None
    where = inputs.scenes_ref or "the scene set"
    return f"note: the training floorplans of {where} never show {'; '.join(parts)}: no episode trains on them"
