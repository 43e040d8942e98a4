"""The second test set: ALFRED's real iTHOR floorplans through `scenes import`, `episodes` and `eval`
(docs/eval.md, "The second test set: ALFRED's real floorplans")."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from conftest import shared_path
from kgtool.cli import app

runner = CliRunner()


def test_alfred_second_test_set(tmp_path):
    root = shared_path("alfred")
    out = str(tmp_path / "o")
    r = runner.invoke(app, ["scenes", "import", "--from", "alfred", str(root), "--floorplans", "21,421", "--out", out])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["episodes", "--scenes", "alfred", "--name", "alfred", "--rooms", "kitchen,bathroom",
                            "--per-room", "3", "--out", out])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["eval", "--random", "--episodes", "alfred", "--scenes", "alfred", "--name", "alfred",
                            "--workers", "1", "--bootstrap", "50", "--out", out])
    assert r.exit_code == 0, r.output
    folder = tmp_path / "o" / "eval" / "alfred" / "v1"
    results = json.loads((folder / "results.json").read_text())
    assert results["scenes"] == "scenes/alfred/v1" and results["episodes"] == "episodes/alfred/v1"
    eps = json.loads((tmp_path / "o" / "episodes" / "alfred" / "v1" / "episodes.json").read_text())
    eps = eps["episodes"] if isinstance(eps, dict) else eps
    assert sorted({e["floorplan"] for e in eps}) == [21, 421] and len(eps) == 6
    # ALFRED has positions for pickupable targets only: no Toaster or CoffeeMachine episode
    assert {e["target"] for e in eps if e["room"] == "kitchen"} <= {"Spatula", "Bread", "Mug", "Apple"}
    fails = results["failures"]["sampled"]["Random"]
    assert fails["overall"]["n"] == 6 and set(fails["rooms"]) == {"kitchen", "bathroom"}
    assert "## Where episodes fail (stop: sampled)" in (folder / "report.md").read_text()


def test_a_target_alfred_lacks_skips_its_room_and_says_why(tmp_path):
    root = shared_path("alfred")
    out = str(tmp_path / "o")
    r = runner.invoke(app, ["scenes", "import", "--from", "alfred", str(root), "--floorplans", "21,421", "--out", out])
    assert r.exit_code == 0, r.output
    args = ["episodes", "--scenes", "alfred", "--name", "split", "--rooms", "kitchen,bathroom",
            "--per-room", "3", "--targets", "Toaster,ToiletPaper", "--out", out]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    why = "  skipped kitchen: no kitchen floorplan among [21] has a reachable target of ('Toaster',)"
    assert why in r.output.splitlines()
    eps = json.loads((tmp_path / "o" / "episodes" / "split" / "v1" / "episodes.json").read_text())
    assert [(e["room"], e["target"]) for e in eps] == [("bathroom", "ToiletPaper")] * 3
    again = runner.invoke(app, args)  # reusing the list says the same
    assert again.exit_code == 0 and why in again.output.splitlines()
