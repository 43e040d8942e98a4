"""``build-graph --adjacency``: a released adjacency (MJOLNIR's adjmat.npy, SAVN's, a user's own) as a graph
artifact, so that training and evaluation read the paper's own graph where its VG counts cannot be rebuilt.

The version holds the files a counted graph has that depend only on the matrices (adjacency.npy,
adjacency_weighted.npy, objects.txt, adjacency.csv, edges.csv, graph.graphml, stats.json, adjacency.png and,
with ``--reference``, reference.json); the VG name mapping files do not exist for it.
"""

from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path

import numpy as np

from kgtool.artifacts import ArtifactStore, Build
from kgtool.errors import KgtoolError
from kgtool.figures import heatmap
from kgtool.graph.compare import compare_adjacency, load_matrix, load_reference
from kgtool.graph.config import GraphConfig
from kgtool.graph.inputs import ResolvedInputs
from kgtool.graph.outputs import structure_stats, write_matrices
from kgtool.graph.result import GraphResult
from kgtool.jsonio import load_json
from kgtool.vocab import Vocabulary, load_vocabulary

STAGE = "graph"
SOURCE = "imported"


def import_adjacency(cfg: GraphConfig, store: ArtifactStore, force: bool = False) -> GraphResult:
    """Build (or reuse) ``graph/<cfg.name>/vN`` from ``cfg.adjacency``."""
    assert cfg.adjacency is not None
    vocab = load_vocabulary(cfg.vocab)
    binary = (load_matrix(cfg.adjacency, vocab.types, "adjacency") != 0).astype(np.int64)
    if cfg.adjacency_weighted is not None:
        weighted = load_matrix(cfg.adjacency_weighted, vocab.types, "weighted adjacency")
        if (weighted < 0).any():
            raise KgtoolError(f"{cfg.adjacency_weighted}: weighted adjacency has negative entries")
        if weighted.dtype.kind in "biu" or np.array_equal(weighted, np.round(weighted)):
            weighted = weighted.astype(np.int64)
        if not ((weighted != 0) | (binary == 0)).all():
            i, j = map(int, np.argwhere((weighted == 0) & (binary != 0))[0])
            raise KgtoolError(f"{cfg.adjacency_weighted}: no weight for the edge {vocab.types[i]} -> "
                              f"{vocab.types[j]} of {cfg.adjacency}; the two files do not belong together")
    else:
        weighted = binary.copy()
    reference = load_reference(cfg.reference, vocab.types) if cfg.reference is not None else None
    inputs = ResolvedInputs(Path(cfg.adjacency), None, None, None, SOURCE)
    params = {"source": SOURCE, "vocabulary": vocab.source, "vocabulary_types": len(vocab),
              "vocabulary_sha256": hashlib.sha256("\n".join(vocab.types).encode()).hexdigest(),
              "weighted_given": cfg.adjacency_weighted is not None}
    build = store.begin(STAGE, cfg.name, params=params,
                        inputs={"adjacency": cfg.adjacency, "adjacency_weighted": cfg.adjacency_weighted,
                                "vocab": cfg.vocab, "reference": cfg.reference})
    if build.existing is not None and not force:
        stats = load_json(build.existing.file("stats.json"))
        return GraphResult(build.existing, True, stats, inputs, stats.get("reference"))
    comparison = compare_adjacency(binary, reference, vocab.types) if reference is not None else None
    stats = matrix_stats(binary, weighted, vocab)
    stats["inputs"] = {"source": SOURCE, "adjacency": str(cfg.adjacency),
                       "adjacency_weighted": str(cfg.adjacency_weighted) if cfg.adjacency_weighted else None}
    write_matrix_version(build, binary, weighted, vocab.types, stats, f"imported from {Path(cfg.adjacency).name}",
                         cfg.reference, comparison, extra={"imported": str(cfg.adjacency)})
    assert build.artifact is not None
    return GraphResult(build.artifact, False, stats, inputs, comparison)


def matrix_stats(binary: np.ndarray, weighted: np.ndarray, vocab: Vocabulary) -> dict:
    """Nodes, edges, self-loops, isolated nodes and degrees of a binary adjacency (and its weights' total)."""
    total = weighted.sum()
    return {**structure_stats(binary, vocab.types),
            "weighted_total": int(total) if weighted.dtype.kind in "iu" else float(total), "source": SOURCE}


def write_matrix_version(build: Build, binary: np.ndarray, weighted: np.ndarray, types, stats: dict, origin: str,
                         reference: Path | None, comparison: dict | None, extra: dict | None = None) -> None:
    """Finish a graph version made from its matrices alone (``--adjacency``, ``--from-scenes``): the
    comparison with ``reference`` (without its per-row detail) into ``stats``, :func:`write_matrix_graph`'s
    files into ``build``'s folder, and the graph's size (and ``extra``) into its manifest."""
    if comparison is not None:
        stats["reference"] = {"path": str(reference),
                              **{k: v for k, v in comparison.items() if k != "rows_differing_most"}}
    with build as workdir:
        write_matrix_graph(workdir, binary, weighted, types, stats, origin,
                           {"reference": str(reference), **comparison} if comparison is not None else None)
        build.extra["stats"] = {k: stats[k] for k in ("nodes", "edges", "self_loops")}
        build.extra.update(extra or {})


def write_matrix_graph(workdir: Path, binary: np.ndarray, weighted: np.ndarray, types, stats: dict, origin: str,
                       reference: dict | None = None) -> None:
    """Every file of a graph version that depends only on its matrices: adjacency.npy, adjacency_weighted.npy,
    objects.txt, adjacency.csv, edges.csv (by weight), graph.graphml, stats.json, adjacency.png (titled with
    ``origin``) and, given, reference.json."""
    import networkx as nx  # lazy: only the graph stage's outputs need it

    write_matrices(workdir, binary, weighted, types)
    edges = sorted(((int(i), int(j)) for i, j in zip(*np.nonzero(binary))), key=lambda e: (-weighted[e], e))
    with open(workdir / "edges.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["subject", "predicate", "object", "count"])
        for i, j in edges:
            w.writerow([types[i], "", types[j], weighted[i, j].item()])
    g = nx.DiGraph()
    for i, t in enumerate(types):
        g.add_node(t, index=i)
    for i, j in edges:
        g.add_edge(types[i], types[j], weight=weighted[i, j].item(), predicates="")
    nx.write_graphml(g, workdir / "graph.graphml")
    (workdir / "stats.json").write_text(json.dumps(stats, indent=2) + "\n", encoding="utf-8")
    if reference is not None:
        (workdir / "reference.json").write_text(json.dumps(reference, indent=2) + "\n", encoding="utf-8")
    heatmap(binary, types, types, workdir / "adjacency.png",
            title=f"knowledge graph: {stats['edges']} edges, {origin}; row = subject, column = object",
            annotate=False, cmap="Greys", vmin=0, vmax=1, colorbar_label="edge")
