"""`kgtool build-graph --adjacency`: a released adjacency (MJOLNIR's adjmat.npy) as the graph artifact."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import shared_path
from kgtool.artifacts import ArtifactStore
from kgtool.cli import app
from kgtool.errors import KgtoolError
from kgtool.graph.build import build_graph
from kgtool.graph.config import GraphConfig
from kgtool.train.inputs import read_graph

REPO = Path(__file__).resolve().parents[2]
BINARY = np.array([[0, 1, 0], [0, 0, 2], [0, 0, 1]])  # A->B, B->C, C->C (any non-zero is an edge)
COUNTS = np.array([[0, 7, 0], [0, 0, 3], [0, 0, 9]])


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    (tmp_path / "vocab.txt").write_text("A\nB\nC\n")
    np.save(tmp_path / "adj.npy", BINARY)
    np.save(tmp_path / "adj_w.npy", COUNTS)
    return {"vocab": tmp_path / "vocab.txt", "adj": tmp_path / "adj.npy", "w": tmp_path / "adj_w.npy"}


def test_imported_version_holds_the_matrices_as_given(tmp_path, files):
    store = ArtifactStore(tmp_path / "out")
    r = build_graph(GraphConfig(adjacency=files["adj"], adjacency_weighted=files["w"], vocab=files["vocab"],
                                name="released"), store)
    assert not r.reused and r.artifact.ref == "graph/released/v1"
    folder = r.artifact.path
    assert np.load(folder / "adjacency.npy").tolist() == [[0, 1, 0], [0, 0, 1], [0, 0, 1]]
    assert np.load(folder / "adjacency_weighted.npy").tolist() == COUNTS.tolist()
    assert (folder / "objects.txt").read_text() == "A\nB\nC\n"
    rows = list(csv.reader(open(folder / "edges.csv")))
    assert rows == [["subject", "predicate", "object", "count"], ["C", "", "C", "9"], ["A", "", "B", "7"],
                    ["B", "", "C", "3"]]  # heaviest first
    stats = json.loads((folder / "stats.json").read_text())
    assert (stats["nodes"], stats["edges"], stats["self_loops"], stats["isolated"], stats["weighted_total"]) == \
        (3, 3, 1, [], 19)
    assert stats["degree"]["out"] == {"min": 1, "mean": 1.0, "median": 1.0, "max": 1}
    assert {p.name for p in folder.iterdir()} >= {"adjacency.csv", "graph.graphml", "adjacency.png", "manifest.json"}
    g = read_graph(r.artifact)  # what training reads
    assert g.types == ("A", "B", "C") and g.adjacency.tolist() == [[0, 1, 0], [0, 0, 1], [0, 0, 1]]
    assert g.adjacency_weighted.tolist() == COUNTS.tolist()
    again = build_graph(GraphConfig(adjacency=files["adj"], adjacency_weighted=files["w"], vocab=files["vocab"],
                                    name="released"), store)
    assert again.reused and again.artifact.version == 1


def test_without_counts_the_weights_are_the_binary_graph(tmp_path, files):
    (tmp_path / "adj.csv").write_text(",A,B,C\nA,0,1,0\nB,0,0,1\nC,0,0,0\n")  # a labelled CSV
    r = build_graph(GraphConfig(adjacency=tmp_path / "adj.csv", vocab=files["vocab"]), ArtifactStore(tmp_path / "o"))
    assert np.load(r.artifact.path / "adjacency_weighted.npy").tolist() == [[0, 1, 0], [0, 0, 1], [0, 0, 0]]
    assert r.stats["isolated"] == [] and r.stats["edges"] == 2


@pytest.mark.parametrize("kw, message", [
    ({"adjacency_weighted": "w"}, "--adjacency-weighted needs --adjacency (the binary graph it belongs to)"),
    ({"adjacency": "adj", "threshold": 3, "symmetric": True},
     "--adjacency is the graph as it is; --threshold, --symmetric (options of counting VG relationships) cannot be "
     "given with it"),
])
def test_conflicting_options(files, kw, message):
    with pytest.raises(KgtoolError) as info:
        GraphConfig(**{k: files.get(v, v) if isinstance(v, str) else v for k, v in kw.items()}, vocab=files["vocab"])
    assert str(info.value) == message


def _bad(tmp_path: Path, case: str) -> tuple[list[str], str]:
    d = tmp_path
    if case == "shape":
        np.save(d / "big.npy", np.zeros((4, 4)))
        return ["--adjacency", str(d / "big.npy")], f"{d / 'big.npy'}: adjacency is (4, 4), expected 3 x 3 (vocabulary size)"
    if case == "missing":
        return ["--adjacency", str(d / "nope.npy")], f"{d / 'nope.npy'}: adjacency not found"
    if case == "nan":
        np.save(d / "nan.npy", np.array([[0, np.nan, 0], [0, 0, 0], [0, 0, 0]]))
        return ["--adjacency", str(d / "nan.npy")], f"{d / 'nan.npy'}: adjacency must hold finite numbers (dtype float64)"
    if case == "negative":
        np.save(d / "neg.npy", -COUNTS)
        return ["--adjacency", str(d / "adj.npy"), "--adjacency-weighted", str(d / "neg.npy")], \
            f"{d / 'neg.npy'}: weighted adjacency has negative entries"
    if case == "unweighted-edge":
        np.save(d / "w0.npy", np.array([[0, 7, 0], [0, 0, 0], [0, 0, 9]]))
        return ["--adjacency", str(d / "adj.npy"), "--adjacency-weighted", str(d / "w0.npy")], \
            f"{d / 'w0.npy'}: no weight for the edge B -> C of {d / 'adj.npy'}; the two files do not belong together"
    if case == "text":
        (d / "adj.csv").write_text("0,x,1\n0,0,1\n0,0,0\n")
        return ["--adjacency", str(d / "adj.csv")], \
            f"{d / 'adj.csv'}: non-numeric cell in the adjacency CSV (could not convert string to float: 'x')"
    raise AssertionError(case)


@pytest.mark.parametrize("case", ["shape", "missing", "nan", "negative", "unweighted-edge", "text"])
def test_bad_input_is_one_line_and_leaves_nothing(tmp_path, files, case):
    args, message = _bad(tmp_path, case)
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["build-graph", *args, "--vocab", str(files["vocab"]), "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert res.output.strip().splitlines()[-1] == f"error: {message}"
    assert not (out / "graph").exists() or not any((out / "graph").rglob("manifest.json"))


def test_cli_subprocess(tmp_path, files):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "kgtool", "build-graph", "--adjacency", str(files["adj"]),
                           "--adjacency-weighted", str(files["w"]), "--vocab", str(files["vocab"]), "--name",
                           "released", "--out", str(out)], capture_output=True, text=True, cwd=REPO,
                          env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[:3] == [
        "built graph/released/v1", f"  source        {files['adj']} (imported as it is)",
        "  graph         3 nodes, 3 edges, 1 self-loops, 0 isolated"]


def test_mjolnir_released_adjacency():
    adj = shared_path("mjolnir", "adjmat.npy")
    weighted = shared_path("mjolnir", "adjmat_w.npy")
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        r = build_graph(GraphConfig(adjacency=adj, adjacency_weighted=weighted, name="mjolnir"), ArtifactStore(tmp))
        g = read_graph(r.artifact)
        assert np.array_equal(g.adjacency, np.load(adj)) and np.array_equal(g.adjacency_weighted, np.load(weighted))
        assert (r.stats["edges"], r.stats["self_loops"]) == (614, 54)  # MJOLNIR's graph, with VG's "X near X"
