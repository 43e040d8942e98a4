"""`kgtool pipeline`: budgets, bad options, and the whole pipeline end to end with the tiny budget."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from kgtool.cli import app
from kgtool.errors import KgtoolError
from kgtool.pipeline import BUDGETS, budget_from

runner = CliRunner()


def test_budgets():
    assert budget_from("tiny") is BUDGETS["tiny"]
    assert budget_from("PAPER").train_episodes == 3_000_000
    assert budget_from("paper").eval_per_room == 250
    custom = budget_from("600")
    assert custom.train_episodes == 600 and custom.eval_per_room == BUDGETS["small"].eval_per_room
    assert custom.checkpoint_every == 200
    with pytest.raises(KgtoolError, match="unknown budget 'huge'"):
        budget_from("huge")
    with pytest.raises(KgtoolError):
        budget_from("0")


@pytest.mark.parametrize("args, message", [
    (["--budget", "huge"], "error: unknown budget 'huge'; use tiny, small, paper or a number of training episodes"),
    (["--models", "nope"], "error: unknown model 'nope'"),
    (["--models", "baseline"], "error: model 'baseline' needs visual features"),
    (["--report", "pdf"], "error: unknown report format 'pdf'; use md or html"),
    (["--models", "mjolnir-o,random"], "error: model 'random' has nothing to train"),
    (["--models", "", "--no-random"], "error: nothing to evaluate: no models and no Random"),
])
def test_bad_options(tmp_path, args, message):
    res = runner.invoke(app, ["pipeline", "--out", str(tmp_path), *args])
    assert res.exit_code == 2, res.output
    assert res.output.strip().splitlines()[-1].startswith(message)
    assert not any(tmp_path.iterdir())  # validated before any stage ran


@pytest.mark.slow
def test_pipeline_tiny_end_to_end(tmp_path):
    out = tmp_path / "outputs"
    args = ["pipeline", "--budget", "tiny", "--workers", "2", "--out", str(out)]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    stages = [ln.split()[0] for ln in lines if re.match(r"^\w+ +\S+/\S+/v\d+ +(built|reused)", ln)]
    assert stages == ["graph", "embeddings", "scenes", "m", "m", "m", "m", "train", "train", "train", "episodes",
                      "eval"]
    assert all(" built " in ln for ln in lines if re.match(r"^(graph|train|eval) +\S+/\S+/v\d+ ", ln))
    report = Path(lines[-1].removeprefix("report: "))
    md = report.read_text()
    for label in ("| mjolnir-o |", "| mjolnir-o-no-g |", "| mjolnir-o-w |", "| Random |"):
        assert label in md
    assert "Table 3: ablations" in md and "| sampled+env | mjolnir-o |" in md
    for link in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md):
        assert (report.parent / link).is_file()
    results = json.loads((report.parent / "results.json").read_text())
    assert set(results["table1"]) == {"mjolnir-o", "mjolnir-o-no-g", "mjolnir-o-w", "Random"}
    manifest = json.loads((report.parent / "manifest.json").read_text())
    assert sum(u["stage"] == "runs" for u in manifest["upstream"]) == 3

    # a second run reuses every stage and is fast
    t = time.perf_counter()
    again = runner.invoke(app, args)
    assert again.exit_code == 0, again.output
    reused = [ln for ln in again.output.splitlines() if re.match(r"^\w+ +\S+/\S+/v\d+ +reused", ln)]
    assert len(reused) == 12
    assert time.perf_counter() - t < 60
