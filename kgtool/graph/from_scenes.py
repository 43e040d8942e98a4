"""``build-graph --from-scenes SCENES``: a knowledge graph from a scene set's own layouts, for a user whose
environment is not the one Visual Genome photographs.

Two object types are related in a floorplan when an instance of one stands within ``radius`` metres of an
instance of the other (3-D distance between centres, as build-m measures "near"), or stands on or in the
other, or both stand on or in one receptacle (the scene's ``receptacle`` of each object, where it is known).
A pair's count is the number of floorplans in which it is related; an edge joins the pairs counted in at least
``threshold`` floorplans. Relations in a scene have no direction, so the graph is symmetric; two instances of
one type make a self-loop (``--no-self-loops`` drops them). Only the ``split`` floorplans count (default:
every room type's training floorplans, so that the graph never sees the test floorplans).

The version has the layout of every graph version (kgtool.graph.imported.write_matrix_graph): adjacency.npy,
adjacency_weighted.npy (the counts, also below the threshold, as VG's counts are), objects.txt,
adjacency.csv, edges.csv, graph.graphml, stats.json and adjacency.png.
"""

from __future__ import annotations

import hashlib
from typing import Sequence

import numpy as np

from kgtool.artifacts import ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.graph.compare import compare_adjacency, load_reference
from kgtool.graph.config import GraphConfig
from kgtool.graph.imported import matrix_stats, write_matrix_version
from kgtool.graph.inputs import ResolvedInputs
from kgtool.graph.result import GraphResult
from kgtool.jsonio import load_json
from kgtool.scenes.store import load_scene_set
from kgtool.sim.scene import Scene
from kgtool.vocab import load_vocabulary

STAGE = "graph"
SOURCE = "scenes"


def related_types(scene: Scene, index: dict[str, int], radius: float) -> np.ndarray:
    """(V, V) bool: the type pairs related in ``scene`` (near, one on the other, or on one receptacle);
    symmetric, the diagonal True where two instances of a type are related."""
    v = len(index)
    objs = [o for o in scene.objects if o.type in index]
    out = np.zeros((v, v), dtype=bool)
    if len(objs) < 2:
        return out
    centres = np.array([o.center for o in objs], dtype=np.float64)
    d2 = ((centres[:, None, :] - centres[None, :, :]) ** 2).sum(axis=-1)
    rel = d2 <= radius * radius * (1 + 1e-12) + 1e-9
    position = {o.object_id: k for k, o in enumerate(objs)}
    by_receptacle: dict[str, list[int]] = {}
    for k, o in enumerate(objs):
        if o.receptacle:
            by_receptacle.setdefault(o.receptacle, []).append(k)
            if o.receptacle in position:  # stands on or in another object of the vocabulary
                r = position[o.receptacle]
                rel[k, r] = rel[r, k] = True
    for members in by_receptacle.values():
        rel[np.ix_(members, members)] = True
    np.fill_diagonal(rel, False)  # an instance is not related to itself
    onehot = np.zeros((len(objs), v), dtype=np.int64)
    onehot[np.arange(len(objs)), [index[o.type] for o in objs]] = 1
    return (onehot.T @ rel.astype(np.int64) @ onehot) > 0


def count_related(scenes: Sequence[Scene], types: Sequence[str], radius: float) -> np.ndarray:
    """(V, V) int64: in how many of ``scenes`` each type pair is related (:func:`related_types`)."""
    index = {t: i for i, t in enumerate(types)}
    counts = np.zeros((len(types), len(types)), dtype=np.int64)
    for scene in scenes:
        counts += related_types(scene, index, radius)
    return counts


def graph_from_scenes(cfg: GraphConfig, store: ArtifactStore, force: bool = False) -> GraphResult:
    """Build (or reuse) ``graph/<cfg.name>/vN`` from the layouts of ``cfg.from_scenes``."""
    assert cfg.from_scenes is not None
    vocab = load_vocabulary(cfg.vocab)
    scene_set = load_scene_set(store, cfg.from_scenes)
    rooms = scene_set.rooms
    floorplans = sorted({fp for room in rooms for fp in scene_set.floorplans(room, cfg.scene_split)})
    if not floorplans:
        raise KgtoolError(f"--from-scenes {cfg.from_scenes}: no floorplan of the {cfg.scene_split!r} split in "
                          f"scenes {scene_set.artifact.ref if scene_set.artifact else cfg.from_scenes}")
    reference = load_reference(cfg.reference, vocab.types) if cfg.reference is not None else None
    params = {"source": SOURCE, "scenes": scene_set.artifact.ref if scene_set.artifact else str(cfg.from_scenes),
              "split": cfg.scene_split, "floorplans": floorplans, "radius": cfg.radius, "threshold": cfg.threshold,
              "self_loops": cfg.self_loops, "vocabulary": vocab.source, "vocabulary_types": len(vocab),
              "vocabulary_sha256": hashlib.sha256("\n".join(vocab.types).encode()).hexdigest()}
    upstream = [scene_set.artifact] if scene_set.artifact is not None else []
    build = store.begin(STAGE, cfg.name, params=params, inputs={"vocab": cfg.vocab, "reference": cfg.reference},
                        upstream=upstream)
    inputs = ResolvedInputs(None, None, None, None, SOURCE)
    if build.existing is not None and not force:
        stats = load_json(build.existing.file("stats.json"))
        return GraphResult(build.existing, True, stats, inputs, stats.get("reference"))
    counts = count_related([scene_set.scenes[fp] for fp in floorplans], vocab.types, cfg.radius)
    if not cfg.self_loops:
        np.fill_diagonal(counts, 0)
    binary = (counts >= cfg.threshold).astype(np.int64)
    comparison = compare_adjacency(binary, reference, vocab.types) if reference is not None else None
    stats = matrix_stats(binary, counts, vocab)
    stats["source"] = SOURCE
    stats["inputs"] = {"source": SOURCE, "scenes": params["scenes"], "split": cfg.scene_split,
                       "floorplans": len(floorplans), "radius": cfg.radius, "threshold": cfg.threshold}
    write_matrix_version(build, binary, counts, vocab.types, stats,
                         f"from {len(floorplans)} floorplans of {params['scenes']} ({cfg.scene_split})",
                         cfg.reference, comparison)
    assert build.artifact is not None
    return GraphResult(build.artifact, False, stats, inputs, comparison)
