"""From the counts to the graph: matrices, mapping rows and statistics (``assemble``, pure), and the files of a
``graph/<name>/vN`` version (``write_outputs``)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from kgtool.figures import BackgroundHeatmap
from kgtool.graph.config import GraphConfig
from kgtool.graph.counting import Counts
from kgtool.graph.names import NameMapper
from kgtool.graph.words import normalise
from kgtool.vocab import Vocabulary

UNMATCHED_NAMES_KEPT = 1000


def assemble(counts: Counts, vocab: Vocabulary, mapper: NameMapper, cfg: GraphConfig) -> dict:
    """Matrices, mapping rows and statistics from the counts (pure; no files)."""
    weighted, adjacency = _matrices(counts, len(vocab), cfg)
    rows, unmatched, object_unmatched = _mapping_rows(counts, mapper)
    mapping = sorted(
        ((vocab.types[i], name, rule, occ, obj, detail) for (i, name, rule), (occ, obj, detail) in rows.items()),
        key=lambda r: (vocab.index(r[0]), -r[3], -r[4], r[1]),
    )
    matched_types = {r[0] for r in mapping if r[3] > 0 or r[4] > 0}
    unmatched_types = [t for t in vocab.types if t not in matched_types]
    stats = _stats(counts, cfg, weighted, adjacency, vocab, mapping, len(unmatched), unmatched_types)
    top_unmatched = sorted(unmatched.items(), key=lambda kv: (-kv[1], kv[0]))[:UNMATCHED_NAMES_KEPT]
    return {
        "weighted": weighted, "adjacency": adjacency, "mapping": mapping, "stats": stats,
        "unmatched_names": top_unmatched, "object_unmatched": object_unmatched, "counts": counts,
        "unmatched_types": unmatched_types,
    }


def _matrices(counts: Counts, v: int, cfg: GraphConfig) -> tuple[np.ndarray, np.ndarray]:
    """The counts summed over predicates (made symmetric, diagonal zeroed as configured) and the thresholded
    binary adjacency."""
    weighted = np.zeros((v, v), dtype=np.int64)
    for (si, _pid, oi), n in counts.triples.items():
        weighted[si, oi] += n
    if cfg.symmetric:
        weighted = weighted + weighted.T - np.diag(np.diag(weighted))
    if not cfg.self_loops:
        np.fill_diagonal(weighted, 0)
    return weighted, (weighted >= cfg.threshold).astype(np.int64)


def _mapping_rows(
    counts: Counts, mapper: NameMapper,
) -> tuple[dict[tuple[int, str, str], list], dict[str, int], dict[str, int]]:
    """Mapping rows, (type, normalised VG name, rule) -> [occurrences, objects occurrences, detail], with the
    relationship ends and the object names that matched nothing."""
    rows: dict[tuple[int, str, str], list] = {}
    unmatched: dict[str, int] = {}
    synset_hits: dict[str, int] = {}
    for (raw, _syn), n in counts.synset_occurrences.items():
        synset_hits[raw] = synset_hits.get(raw, 0) + n
    for raw, n in counts.name_occurrences.items():
        m = counts.name_matches.get(raw)
        name = normalise(raw)
        if m is not None and m.index >= 0:
            row = rows.setdefault((m.index, name, m.rule), [0, 0, m.detail])
            row[0] += n
        else:
            left = n - synset_hits.get(raw, 0)
            if left > 0:
                unmatched[name] = unmatched.get(name, 0) + left
    for (raw, syn), m in counts.synset_matches.items():
        if m.index < 0:
            continue
        row = rows.setdefault((m.index, normalise(raw), m.rule), [0, 0, ""])
        row[0] += counts.synset_occurrences.get((raw, syn), 0)
        if m.detail and m.detail not in row[2].split("; "):
            row[2] = "; ".join(x for x in (row[2], m.detail) if x)
    object_unmatched: dict[str, int] = {}
    for raw, n in counts.object_occurrences.items():
        name = normalise(raw)
        m = counts.name_matches.get(raw) or mapper.map(name)
        if m.index >= 0:
            row = rows.setdefault((m.index, name, m.rule), [0, 0, m.detail])
            row[1] += n
        else:
            object_unmatched[name] = object_unmatched.get(name, 0) + n
    return rows, unmatched, object_unmatched


def _stats(counts: Counts, cfg: GraphConfig, weighted: np.ndarray, adjacency: np.ndarray, vocab: Vocabulary,
           mapping: list, unmatched_distinct: int, unmatched_types: list[str]) -> dict:
    """stats.json's body: the graph's structure, what was read and matched, and the rules that matched."""
    rule_counts: dict[str, int] = {}
    for r in mapping:
        rule_counts[r[2]] = rule_counts.get(r[2], 0) + r[3]
    return {
        **structure_stats(adjacency, vocab.types),
        "weighted_total": int(weighted.sum()),
        "threshold": cfg.threshold,
        "symmetric": cfg.symmetric,
        "self_loops_kept": cfg.self_loops,
        "images": counts.images,
        "relationships": {
            "read": counts.relationships,
            "matched": counts.matched,
            "skipped": dict(counts.skipped),
        },
        "predicates": {"raw": counts.raw_predicates, "canonical_counted": len(counts.predicates)},
        "names": {
            "distinct_raw": len(counts.name_occurrences),
            "mapped_rows": len(mapping),
            "occurrences_by_rule": dict(sorted(rule_counts.items(), key=lambda kv: -kv[1])),
            "unmatched_distinct": unmatched_distinct,
        },
        "unmatched_types": unmatched_types,
    }


def structure_stats(adjacency: np.ndarray, types) -> dict:
    """Nodes, edges, self-loops, isolated nodes (no edge to another node, no self-loop) and degrees of a binary
    adjacency, the first keys of every graph version's stats.json."""
    out_deg, in_deg = adjacency.sum(axis=1), adjacency.sum(axis=0)
    undirected = (adjacency + adjacency.T) > 0
    np.fill_diagonal(undirected, False)
    isolated = [t for i, t in enumerate(types) if not undirected[i].any() and not adjacency[i, i]]
    return {
        "nodes": len(types),
        "edges": int(adjacency.sum()),
        "self_loops": int(np.trace(adjacency)),
        "isolated_nodes": len(isolated),
        "isolated": isolated,
        "degree": {
            "out": _summary(out_deg), "in": _summary(in_deg),
            "zero_out_degree_rows": int((out_deg == 0).sum()),
        },
    }


def _summary(deg: np.ndarray) -> dict:
    return {"min": int(deg.min()), "mean": round(float(deg.mean()), 4), "median": float(np.median(deg)),
            "max": int(deg.max())}


def write_matrices(workdir: Path, adjacency: np.ndarray, weighted: np.ndarray, types) -> None:
    """The files training reads (adjacency.npy, adjacency_weighted.npy, objects.txt) and adjacency.csv."""
    np.save(workdir / "adjacency.npy", adjacency)
    np.save(workdir / "adjacency_weighted.npy", weighted)
    (workdir / "objects.txt").write_text("\n".join(types) + "\n", encoding="utf-8")
    with open(workdir / "adjacency.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["subject\\object", *types])
        for i, t in enumerate(types):
            w.writerow([t, *adjacency[i].tolist()])


def heatmap_style() -> dict:
    """The adjacency heatmap's frame (``kgtool.figures.HeatmapFrame``'s options but the labels)."""
    return dict(annotate=False, cmap="Greys", vmin=0, vmax=1, colorbar_label="edge",
                title="knowledge graph: edges")


def heatmap_title(stats: dict, cfg: GraphConfig) -> str:
    """The adjacency heatmap's title (one line, as the frame's)."""
    return f"knowledge graph: {stats['edges']} edges (count >= {cfg.threshold}); row = subject, column = object"


def write_outputs(workdir: Path, result: dict, vocab: Vocabulary, cfg: GraphConfig, comparison: dict | None,
                  painter: BackgroundHeatmap) -> None:
    """Every file of the version folder; ``painter``, started with :func:`heatmap_style`, draws the heatmap
    (in a second process where it can) while the other files are written."""
    types = vocab.types
    adjacency, weighted, counts = result["adjacency"], result["weighted"], result["counts"]
    painter.save(adjacency, workdir / "adjacency.png", heatmap_title(result["stats"], cfg))
    write_matrices(workdir, adjacency, weighted, types)
    triples = sorted(counts.triples.items(), key=lambda kv: (-kv[1], kv[0][0], counts.predicates[kv[0][1]], kv[0][2]))
    with open(workdir / "edges.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["subject", "predicate", "object", "count"])
        for (si, pid, oi), n in triples:
            w.writerow([types[si], counts.predicates[pid], types[oi], n])
    with open(workdir / "mapping.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["type", "vg_name", "rule", "occurrences", "object_occurrences", "detail"])
        w.writerows(result["mapping"])
    with open(workdir / "unmatched_names.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["vg_name", "occurrences"])
        w.writerows(result["unmatched_names"])
    (workdir / "unmatched_types.txt").write_text(
        "# vocabulary types that no Visual Genome name matched (add them with --mapping-overrides)\n"
        + "".join(t + "\n" for t in result["unmatched_types"]), encoding="utf-8")
    _write_graphml(workdir / "graph.graphml", adjacency, weighted, counts, types, cfg.symmetric)
    stats = dict(result["stats"])
    (workdir / "stats.json").write_text(json.dumps(stats, indent=2) + "\n", encoding="utf-8")
    if comparison is not None:
        (workdir / "reference.json").write_text(
            json.dumps({"reference": str(cfg.reference), **comparison}, indent=2) + "\n", encoding="utf-8")
    painter.wait()


def _write_graphml(path: Path, adjacency, weighted, counts: Counts, types, symmetric: bool) -> None:
    import networkx as nx  # lazy: networkx

    g = nx.Graph() if symmetric else nx.DiGraph()
    for i, t in enumerate(types):
        g.add_node(t, index=i)
    by_pair: dict[tuple[int, int], list[tuple[int, str]]] = {}
    for (si, pid, oi), n in counts.triples.items():
        by_pair.setdefault((si, oi), []).append((n, counts.predicates[pid]))
    for i, j in zip(*np.nonzero(adjacency)):
        if symmetric and j < i:
            continue
        preds = sorted(by_pair.get((int(i), int(j)), [])
                       + (by_pair.get((int(j), int(i)), []) if symmetric and i != j else []),
                       key=lambda x: (-x[0], x[1]))
        top = ";".join(f"{p}:{n}" for n, p in preds[:5])
        g.add_edge(types[i], types[j], weight=int(weighted[i, j]), predicates=top)
    nx.write_graphml(g, path)
