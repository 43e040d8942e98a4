"""export-glove through the command line: CliRunner, one subprocess, and every bad input as one line + exit 2."""

from __future__ import annotations

import gzip
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from kgtool.cli import app

runner = CliRunner()
REPO = Path(__file__).resolve().parents[2]

TEXT = "coffee 1 2 3\nmachine 3 2 1\napple 0.5 0.25 -1\ncd 1 1 1\n"


@pytest.fixture
def files(tmp_path: Path):
    glove = tmp_path / "g.txt"
    glove.write_text(TEXT)
    vocab = tmp_path / "vocab.txt"
    vocab.write_text("CoffeeMachine\nApple\n")
    return tmp_path, glove, vocab


def run(*args: str):
    return runner.invoke(app, list(args))


def versions(out: Path) -> list[str]:
    root = out / "embeddings"
    return sorted(str(p.relative_to(out)) for p in root.glob("*/*")) if root.exists() else []


def test_export_reuse_force(files):
    tmp, glove, vocab = files
    out = tmp / "o"
    r = run("export-glove", "--glove", str(glove), "--vocab", str(vocab), "--words", "CD", "--out", str(out))
    assert r.exit_code == 0, r.output
    assert "built embeddings/glove/v1" in r.output
    assert "3 types x 3 dims; rules: lower 2, compound 1" in r.output
    assert "4 lines read, 0 malformed skipped, 0 duplicate tokens" in r.output
    table = np.load(out / "embeddings/glove/v1/embeddings.npy")
    np.testing.assert_array_equal(table, np.float32([[2, 2, 2], [0.5, 0.25, -1], [1, 1, 1]]))
    r = run("export-glove", "--glove", str(glove), "--vocab", str(vocab), "--words", "CD", "--out", str(out))
    assert r.exit_code == 0 and r.output.startswith(
        "reusing embeddings/glove/v1 (inputs and parameters unchanged; --force rebuilds)")
    r = run("export-glove", "--glove", str(glove), "--vocab", str(vocab), "--words", "CD", "--out", str(out),
            "--force", "--name", "mine")
    assert r.exit_code == 0 and "built embeddings/mine/v1" in r.output


def test_allow_missing_and_aliases(files):
    tmp, glove, vocab = files
    out = tmp / "o"
    r = run("export-glove", "--glove", str(glove), "--vocab", str(vocab), "--words", "Toaster", "--out", str(out))
    assert r.exit_code == 2
    assert r.output.strip().splitlines() == [
        f"error: {glove}: no vector for 1 of 3 types: Toaster (tried Toaster, toaster, toa+ster, toas+ter). "
        "Add them to an --aliases file, or pass --allow-missing for zero vectors"]
    assert versions(out) == []
    al = tmp / "al.txt"
    al.write_text("Toaster -> cd\n")
    r = run("export-glove", "--glove", str(glove), "--vocab", str(vocab), "--words", "Toaster", "--aliases", str(al),
            "--out", str(out))
    assert r.exit_code == 0 and "alias 1" in r.output
    r = run("export-glove", "--glove", str(glove), "--vocab", str(vocab), "--words", "Toaster,Bread", "--aliases",
            str(al), "--allow-missing", "--out", str(out))
    assert r.exit_code == 0 and "missing (zero vectors): Bread" in r.output


def _zip_without_text(p: Path) -> Path:
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("LICENSE", "no vectors")
    return p


BAD = {
    "missing file": (lambda t: t / "absent.txt", [], r"absent.txt: GloVe file not found"),
    "empty file": (lambda t: _write(t / "empty.txt", ""), [], r"empty.txt: empty file \(no vectors\)"),
    "wrong number of values": (lambda t: _write(t / "b.txt", "coffee 1 2 3\nmachine 1 2\nx 1 2 3\n"), [],
                               r"b.txt: wrong number of values for 'machine': expected 3, got 2 \(line 2\)"),
    "non-numeric": (lambda t: _write(t / "b.txt", "coffee 1 2 3\nmachine 1 two 3\n"), [],
                    r"b.txt: non-numeric value 'two' for 'machine', value 2 \(line 2\)"),
    "nan": (lambda t: _write(t / "b.txt", "coffee 1 2 3\nmachine NaN 2 3\n"), [],
            r"b.txt: NaN or infinity in the vector of 'machine', value 1 \(line 2\)"),
    "inf": (lambda t: _write(t / "b.txt", "coffee 1 2 inf\nmachine 1 2 3\n"), [],
            r"b.txt: NaN or infinity in the vector of 'coffee', value 3 \(line 1\)"),
    "zip with no text member": (lambda t: _zip_without_text(t / "v.zip"), [],
                                r"v.zip: the zip holds no text member \(.txt/.vec\); it holds: LICENSE"),
    "wrong --dim": (lambda t: _write(t / "b.txt", TEXT), ["--dim", "300"],
                    r"b.txt: --dim 300 does not match the file: 3 values \(line 1\)"),
    "corrupt gzip": (lambda t: _write_bytes(t / "b.txt.gz", gzip.compress(TEXT.encode())[:30]), [],
                     r"b.txt.gz: corrupt gzip data"),
}


def _write(p: Path, text: str) -> Path:
    p.write_text(text)
    return p


def _write_bytes(p: Path, data: bytes) -> Path:
    p.write_bytes(data)
    return p


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_one_line_exit_2_no_version(tmp_path: Path, case: str):
    make, extra, pattern = BAD[case]
    path = make(tmp_path)
    vocab = _write(tmp_path / "vocab.txt", "CoffeeMachine\n")
    out = tmp_path / "o"
    r = run("export-glove", "--glove", str(path), "--vocab", str(vocab), "--out", str(out), *extra)
    assert r.exit_code == 2, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.output
    import re

    assert re.search(pattern, lines[0]), lines[0]
    assert versions(out) == []


def test_duplicates_are_counted_not_fatal(files):
    tmp, _glove, vocab = files
    g = _write(tmp / "dup.txt", "coffee 1 2 3\nmachine 3 2 1\ncoffee 9 9 9\napple 1 1 1\napple 2 2 2\n")
    r = run("export-glove", "--glove", str(g), "--vocab", str(vocab), "--out", str(tmp / "o"))
    assert r.exit_code == 0, r.output
    assert "2 duplicate tokens (first kept)" in r.output
    np.testing.assert_array_equal(np.load(tmp / "o/embeddings/glove/v1/embeddings.npy")[0], [2, 2, 2])


def test_subprocess_export_and_error(files):
    tmp, glove, vocab = files
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = tmp / "o"
    p = subprocess.run([sys.executable, "-m", "kgtool", "export-glove", "--glove", str(glove), "--vocab", str(vocab),
                        "--out", str(out)], capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "built embeddings/glove/v1" in p.stdout and "2 types x 3 dims" in p.stdout
    np.testing.assert_array_equal(np.load(out / "embeddings/glove/v1/embeddings.npy"), [[2, 2, 2], [0.5, 0.25, -1]])
    tmp_path = tmp
    p = subprocess.run([sys.executable, "-m", "kgtool", "export-glove", "--glove", str(tmp_path / "no.txt"),
                        "--out", str(out)], capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 2 and p.stderr.strip() == f"error: {tmp_path / 'no.txt'}: GloVe file not found"
    assert p.stdout == ""
