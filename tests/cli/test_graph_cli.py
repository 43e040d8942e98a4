"""`kgtool build-graph` through Typer's runner and as a subprocess; every bad-input class of the issue."""

from __future__ import annotations

import gzip
import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from kgtool.cli import app
from kgtool.graph.inputs import DEMO_OBJECT_ALIASES, DEMO_PREDICATE_ALIASES, DEMO_RELATIONSHIPS

runner = CliRunner()


@pytest.fixture(autouse=True)
def _quick_figures(monkeypatch):
    """The 101 x 101 heatmap takes a second or two to draw; these tests do not look at it (test_graph.py does)."""
    import kgtool.figures

    monkeypatch.setattr(kgtool.figures, "heatmap", lambda m, r, c, path, **kw: Path(path).write_bytes(b"stub"))


def invoke(*args):
    return runner.invoke(app, ["build-graph", *map(str, args)])


def versions(out: Path) -> list[Path]:
    root = out / "graph"
    return [p for p in root.rglob("*") if p.is_dir() and (p.name.startswith("v") or p.name.startswith(".building"))] \
        if root.exists() else []


TINY = [{"image_id": 1, "relationships": [
    {"predicate": "on", "subject": {"name": "cup", "object_id": 1}, "object": {"name": "plate", "object_id": 2}},
] * 6}]


@pytest.fixture
def tiny(tmp_path) -> Path:
    p = tmp_path / "relationships.json"
    p.write_text(json.dumps(TINY), encoding="utf-8")
    return p


def test_demo_build_reuse_and_show(tmp_path):
    out = tmp_path / "outputs"
    empty = tmp_path / "nodata"
    empty.mkdir()
    r = invoke("--out", out, "--data-dir", empty, "-q")
    assert r.exit_code == 0, r.output
    assert "built graph/default/v1" in r.output and "DEMO corpus" in r.output
    assert "using the bundled DEMO corpus" in r.output  # the note (stderr is mixed into output)
    a = np.load(out / "graph/default/v1/adjacency.npy")
    # the demo graph: deterministic, non-trivial
    assert a.shape == (101, 101) and int(a.sum()) == 363
    assert int((a.sum(axis=0) + a.sum(axis=1) > 0).sum()) >= 60
    r = invoke("--out", out, "--data-dir", empty)
    assert r.exit_code == 0
    assert "reusing graph/default/v1 (inputs and parameters unchanged; --force rebuilds)" in r.output
    r = invoke("--out", out, "--data-dir", empty, "--force", "-q")
    assert "built graph/default/v2" in r.output
    r = runner.invoke(app, ["artifacts", "show", "graph", "--out", str(out)])
    assert r.exit_code == 0 and "graph/default/v2" in r.output and "demo_relationships.json.gz" in r.output
    assert "threshold = 5" in r.output


def test_demo_files_are_reproducible(tmp_path):
    from kgtool.graph.demo import write_demo_corpus

    written = write_demo_corpus(tmp_path)
    for new, committed in zip(written, (DEMO_RELATIONSHIPS, DEMO_OBJECT_ALIASES, DEMO_PREDICATE_ALIASES)):
        assert hashlib.sha256(new.read_bytes()).hexdigest() == hashlib.sha256(committed.read_bytes()).hexdigest(), \
            f"{committed} is stale: rerun python -m kgtool.graph.demo kgtool/data/vg"
    data = json.loads(gzip.decompress(DEMO_RELATIONSHIPS.read_bytes()))
    assert len(data) == 1600 and sum(len(r["relationships"]) for r in data) == 14263


def test_data_dir_files_are_found(tmp_path, tiny):
    data = tmp_path / "data" / "vg"
    data.mkdir(parents=True)
    (data / "relationships.json.gz").write_bytes(gzip.compress(tiny.read_bytes()))
    (data / "relationship_alias.txt").write_text("on,sitting on\n", encoding="utf-8")
    out = tmp_path / "outputs"
    r = invoke("--out", out, "--data-dir", data, "--threshold", "6", "-q")
    assert r.exit_code == 0, r.output
    assert str(data / "relationships.json.gz") in r.output
    assert "no object alias file given" in r.output
    assert "1 edges (count >= 6)" in r.output
    man = json.loads((out / "graph/default/v1/manifest.json").read_text())
    assert man["inputs"]["predicate_aliases"]["path"] == str(data / "relationship_alias.txt")


def test_subprocess_outside_the_repository(tmp_path):
    """`python -m kgtool build-graph` from a folder without data/vg/ builds the bundled demo graph."""
    (tmp_path / "kitchen.txt").write_text("Toaster\nCounterTop\nFridge\nCabinet\n")  # a small figure to draw
    r = subprocess.run([sys.executable, "-m", "kgtool", "build-graph", "--out", "o", "-q", "--vocab", "kitchen.txt"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "built graph/default/v1" in r.stdout and "DEMO corpus" in r.stdout
    a = np.load(tmp_path / "o/graph/default/v1/adjacency.npy")
    assert a.shape == (4, 4) and a[0, 1] == 1  # toaster on counter
    assert (tmp_path / "o/graph/default/v1/adjacency.png").stat().st_size > 1000
    bad = subprocess.run([sys.executable, "-m", "kgtool", "build-graph", "--out", "o", "--threshold", "0"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0
    assert bad.stderr.startswith("error: --threshold must be an integer >= 1")


def _bad(tmp_path: Path, kind: str) -> tuple[list, str]:
    """(extra CLI arguments, expected text of the one error line) for each bad-input class of the issue."""
    rel = tmp_path / "relationships.json"
    ok_rel = json.dumps(TINY)
    rel.write_text(ok_rel, encoding="utf-8")
    if kind == "missing file":
        return ["--relationships", tmp_path / "nope.json"], f"{tmp_path / 'nope.json'}: relationships file not found"
    if kind == "folder instead of file":
        return ["--relationships", tmp_path], f"{tmp_path}: relationships file is not a file"
    if kind == "missing alias file":
        return ["--relationships", rel, "--object-aliases", tmp_path / "x.txt"], "object alias file not found"
    if kind == "truncated JSON":
        rel.write_text(ok_rel[:-20], encoding="utf-8")
        return ["--relationships", rel], f"{rel}: truncated JSON: the file ends inside image record 1"
    if kind == "record missing keys":
        rel.write_text(json.dumps([{"image_id": 4, "relationships": [{"predicate": "on", "subject": {"name": "a"}}]}]))
        return ["--relationships",
                rel], "image record 1 (image id 4), relationship 1 is missing the required key 'object'"
    if kind == "not VG schema":
        rel.write_text(json.dumps({"relationships": []}))
        return ["--relationships", rel], f"{rel}: not Visual Genome's schema"
    if kind == "not VG schema (records)":
        rel.write_text(json.dumps([{"image_id": 1, "regions": []}]))
        return ["--relationships", rel], "image record 1 has no 'relationships' list"
    if kind == "non-UTF-8":
        rel.write_bytes(ok_rel.replace("cup", "c\xf6p").encode("latin-1"))
        return ["--relationships", rel], f"{rel}: not UTF-8 text: invalid byte 0xf6 at byte offset"
    if kind == "empty corpus":
        rel.write_text("[]")
        return ["--relationships", rel], f"{rel}: empty corpus"
    if kind == "bad alias file":
        a = tmp_path / "object_alias.txt"
        a.write_text("tv,television\njust one term\n")
        return ["--relationships", rel, "--object-aliases", a], f"{a}: line 2 is not a comma-separated alias group"
    if kind == "threshold below 1":
        return ["--relationships", rel, "--threshold", "0"], "--threshold must be an integer >= 1 (got 0)"
    if kind == "unknown vocabulary format":
        v = tmp_path / "types.csv"
        v.write_text("Cup\n")
        return ["--relationships", rel, "--vocab", v], f"{v}: unknown vocabulary format '.csv'"
    if kind == "bad reference":
        ref = tmp_path / "ref.npy"
        np.save(ref, np.zeros((3, 3)))
        return ["--relationships", rel, "--reference", ref], "reference adjacency is (3, 3), expected 101 x 101"
    if kind == "bad overrides":
        ov = tmp_path / "ov.txt"
        ov.write_text("Teapot = teapot\n")
        return ["--relationships", rel, "--mapping-overrides", ov], "line 1: 'Teapot' is not a vocabulary type"
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", [
    "missing file", "folder instead of file", "missing alias file", "truncated JSON", "record missing keys",
    "not VG schema", "not VG schema (records)", "non-UTF-8", "empty corpus", "bad alias file", "threshold below 1",
    "unknown vocabulary format", "bad reference", "bad overrides",
])
def test_bad_input_is_one_line_exit_2_no_version(tmp_path, kind):
    args, expected = _bad(tmp_path, kind)
    out = tmp_path / "outputs"
    r = invoke(*args, "--out", out, "--data-dir", tmp_path / "none", "-q")
    assert r.exit_code == 2, r.output
    lines = [line for line in r.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), r.output
    assert expected in lines[0]
    assert "Traceback" not in r.output
    assert versions(out) == []


def test_ctrl_c_in_the_cli_leaves_no_version(tmp_path, tiny, monkeypatch):
    import kgtool.graph.build as b

    real = b.write_outputs

    def interrupted(workdir, *args, **kwargs):
        real(workdir, *args, **kwargs)  # every file written, the rename not yet done
        raise KeyboardInterrupt

    monkeypatch.setattr(b, "write_outputs", interrupted)
    out = tmp_path / "outputs"
    r = invoke("--relationships", tiny, "--out", out, "-q", "--data-dir", tmp_path)
    assert r.exit_code == 130 and "interrupted; no partial artifact was kept" in r.output
    assert versions(out) == []


def test_predicates_option_and_help():
    r = runner.invoke(app, ["build-graph", "--help"])
    assert r.exit_code == 0
    for opt in ("--relationships", "--object-aliases", "--predicate-aliases", "--vocab", "--mapping-overrides",
                "--predicates", "--threshold", "--symmetric", "--no-self-loops", "--reference", "--out", "--force"):
        assert opt in r.output
    r = invoke("--predicates", " , ")
    assert r.exit_code == 2 and "error: --predicates: give at least one predicate" in r.output
