"""`kgtool eval` / `kgtool episodes` through the CLI: one-line errors, exit code 2, nothing left behind."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from eval_helpers import make_run
from kgtool.artifacts import ArtifactStore
from kgtool.cli import app

runner = CliRunner()
REPO = Path(__file__).resolve().parents[2]


def _err_line(result) -> str:
    text = (result.stderr if hasattr(result, "stderr") else result.output).strip()
    return text


@pytest.mark.parametrize("args, message", [
    (["--random", "--report", "pdf"], "error: unknown report format 'pdf'; use md or html"),
    (["--random", "--stop", "always"], "error: unknown stopping rule always; use sampled or sampled+env"),
    ([], "error: nothing to evaluate: give --run RUN (repeatable) and/or --random"),
    (["--random", "--seeds", "0"], "error: --seeds must be at least 1, got 0"),
])
def test_bad_options_one_line(tmp_path, args, message):
    res = runner.invoke(app, ["eval", "--out", str(tmp_path), *args])
    assert res.exit_code == 2
    assert _err_line(res) == message
    assert not (tmp_path / "eval").exists()


def test_run_without_checkpoints(tmp_path):
    store = ArtifactStore(tmp_path)
    make_run(store, "empty", ("Mug", "CounterTop"), with_checkpoint=False)
    res = runner.invoke(app, ["eval", "--out", str(tmp_path), "--run", "empty"])
    assert res.exit_code == 2
    line = _err_line(res)
    assert line.startswith("error: ") and line.endswith("the run has no checkpoints") and "\n" not in line
    assert not (tmp_path / "eval").exists()


def test_unknown_run(tmp_path):
    res = runner.invoke(app, ["eval", "--out", str(tmp_path), "--run", "nope"])
    assert res.exit_code == 2
    assert _err_line(res).startswith("error: no runs/nope artifact")


def test_subprocess_unknown_report_format(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "kgtool", "eval", "--random", "--report", "pdf", "--out",
                           str(tmp_path)], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "error: unknown report format 'pdf'; use md or html"
    assert proc.stdout == ""


def test_episodes_cli_bad_savn_file(tmp_path):
    bad = tmp_path / "kitchen_test.json"
    bad.write_text('[{"scene": "FloorPlan22_physics"}]')
    res = runner.invoke(app, ["episodes", "--out", str(tmp_path / "o"), "--savn", str(bad)])
    assert res.exit_code == 2
    assert "record 1 is malformed" in _err_line(res)
    assert not (tmp_path / "o" / "episodes").exists()
