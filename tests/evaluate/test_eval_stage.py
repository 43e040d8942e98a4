"""The eval and episodes stages end to end on a small built-in scene set (2 floorplans), through the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from eval_helpers import make_run
from kgtool.artifacts import ArtifactStore
from kgtool.cli import app
from kgtool.evaluate.episodes import Episode, write_episodes
from kgtool.vocab import MJOLNIR_OBJECT_TYPES

runner = CliRunner()
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def store_dir(tmp_path_factory) -> Path:
    from kgtool.scenes.config import GenerateConfig
    from kgtool.scenes.store import generate_builtin

    root = tmp_path_factory.mktemp("evalstage") / "outputs"
    store = ArtifactStore(root)
    generate_builtin(store, GenerateConfig(floorplans=(21, 221), name="small"))
    make_run(store, "tiny", MJOLNIR_OBJECT_TYPES)
    make_run(store, "othervocab", ("Foo", "Bar", "Baz"))
    res = runner.invoke(app, ["episodes", "--out", str(root), "--per-room", "4", "--rooms", "kitchen,living_room"])
    assert res.exit_code == 0, res.output
    return root


def test_episodes_artifact_and_reuse(store_dir):
    store = ArtifactStore(store_dir)
    art = store.resolve("default", "episodes")
    eps = json.loads((art.path / "episodes.json").read_text())
    assert len(eps) == 8
    assert {e["floorplan"] for e in eps} == {21, 221}
    assert all(e["optimal_length"] >= 1 for e in eps)
    assert art.manifest["upstream"][0]["stage"] == "scenes"
    res = runner.invoke(app, ["episodes", "--out", str(store_dir), "--per-room", "4", "--rooms", "kitchen,living_room"])
    assert res.exit_code == 0
    assert res.output.startswith(f"reusing {art.ref} (inputs and parameters unchanged; --force rebuilds)")


def test_eval_report_md_and_html_then_reuse(store_dir):
    args = ["eval", "--out", str(store_dir), "--run", "tiny", "--random", "--workers", "1", "--report", "html",
            "--bootstrap", "100", "--name", "happy"]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    assert "wrote eval/happy/v1: 8 episodes from episodes/default/v1" in res.output
    folder = ArtifactStore(store_dir).resolve("happy", "eval").path
    for f in ("report.md", "report.html", "results.json", "episodes.csv", "trajectories.json",
              "figures/sr_spl_by_room.png", "figures/learning_curves.png", "figures/trajectories.png",
              "failures.csv", "figures/action_mix.png"):
        assert (folder / f).is_file(), f
    md = (folder / "report.md").read_text()
    assert "| tiny |" in md and "| Random |" in md
    # the failure breakdown: one row per model over all episodes, its outcomes adding up to 100 %
    assert "## Where episodes fail (stop: sampled)" in md
    fails = json.loads((folder / "results.json").read_text())["failures"]["sampled"]
    for label in ("tiny", "Random"):
        b = fails[label]["overall"]
        assert b["n"] == 8 and sum(b["outcomes"].values()) == pytest.approx(1.0)
        assert b["success"] + b["seen_not_stopped"] + b["never_seen"] == pytest.approx(1.0)
    assert "run tiny (mjolnir-o): `runs/tiny/v1`, checkpoint `checkpoint-ep000000020.pt` after 20" in md
    from kgtool.evaluate.versus_random import not_better_lines

    marked = not_better_lines(json.loads((folder / "results.json").read_text())["versus_random"])
    assert [line for line in res.output.splitlines() if line.startswith("  not better than Random: ")] == marked
    manifest = json.loads((folder / "manifest.json").read_text())
    assert {u["stage"] for u in manifest["upstream"]} == {"episodes", "scenes", "runs"}
    assert any(k.startswith("checkpoint_") for k in manifest["inputs"])
    again = runner.invoke(app, args)
    assert again.exit_code == 0
    assert again.output.startswith("reusing eval/happy/v1 (inputs and parameters unchanged; --force rebuilds)")
    assert [line for line in again.output.splitlines() if line.startswith("  not better than Random: ")] == marked
    # --workers does not change the fingerprint
    other = runner.invoke(app, [("2" if a == "1" else a) for a in args])
    assert other.exit_code == 0 and other.output.startswith("reusing eval/happy/v1")


def test_vocabulary_mismatch(store_dir):
    res = runner.invoke(app, ["eval", "--out", str(store_dir), "--run", "othervocab", "--name", "bad"])
    assert res.exit_code == 2
    line = res.output.strip()
    assert line.startswith("error: run runs/othervocab/v1 was trained on a vocabulary of 3 types without the "
                           "episode targets ")
    assert "\n" not in line
    assert not (store_dir / "eval" / "bad").exists()


def test_episode_list_for_other_floorplans(store_dir):
    store = ArtifactStore(store_dir)
    build = store.begin("episodes", "elsewhere", params={"test": 1})
    with build as wd:
        write_episodes(wd, [Episode("k-0", "kitchen", 25, "Mug", "0.00|0.00|0|0", 3)])
    res = runner.invoke(app, ["eval", "--out", str(store_dir), "--random", "--episodes", "elsewhere",
                              "--scenes", "small", "--name", "bad2"])
    assert res.exit_code == 2
    assert res.output.strip() == ("error: episodes episodes/elsewhere/v1: the episode list uses floorplans not in "
                                  "scenes scenes/small/v1: FloorPlan25")
    assert not (store_dir / "eval" / "bad2").exists()


def test_episode_start_not_a_state(store_dir):
    store = ArtifactStore(store_dir)
    build = store.begin("episodes", "badstart", params={"test": 2})
    with build as wd:
        write_episodes(wd, [Episode("k-0", "kitchen", 21, "Mug", "99.00|99.00|0|0", 3)])
    res = runner.invoke(app, ["eval", "--out", str(store_dir), "--random", "--episodes", "badstart", "--name", "b3"])
    assert res.exit_code == 2
    assert "episode k-0: start 99.00|99.00|0|0 is not a state of FloorPlan21" in res.output


def test_subprocess_eval_random(store_dir):
    proc = subprocess.run([sys.executable, "-m", "kgtool", "eval", "--random", "--out", str(store_dir),
                           "--name", "sub", "--bootstrap", "50", "--workers", "2"],
                          capture_output=True, text=True, cwd=REPO, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "wrote eval/sub/v1" in proc.stdout
    assert "Random" in proc.stdout
    assert (store_dir / "eval" / "sub" / "v1" / "report.md").is_file()


def test_import_savn_lists(store_dir, tmp_path):
    """SAVN's format, written from our own floorplan's states: optimal lengths come from the scene set."""
    from kgtool.scenes.store import load_scene_set
    from kgtool.sim.world import parse_state_key

    store = ArtifactStore(store_dir)
    world = load_scene_set(store, "small").world(21)
    target = next(t for t in ("Toaster", "Mug", "Apple", "Bread") if (world.distance_to(t) >= 1).any())
    d = world.distance_to(target)
    picks = [int(i) for i in (d >= 1).nonzero()[0][:3]]
    recs = []
    for s in picks:
        x, z, rot, hor = parse_state_key(world.states[s])
        recs.append({"scene": "FloorPlan21_physics", "goal_object_type": target, "task_data": [f"{target}|+0.00|+0.00|+0.00"],
                     "state": {"x": x, "y": 0.9, "z": z, "rotation": rot, "horizon": hor}})
    path = tmp_path / "kitchen_test.json"
    path.write_text(json.dumps(recs))
    res = runner.invoke(app, ["episodes", "--out", str(store_dir), "--savn", str(path), "--scenes", "small"])
    assert res.exit_code == 0, res.output
    eps = json.loads((store.resolve("savn", "episodes").path / "episodes.json").read_text())
    assert [e["optimal_length"] for e in eps] == [int(d[s]) for s in picks]
    assert [e["start"] for e in eps] == [world.states[s] for s in picks]
    assert eps[0]["id"] == "kitchen_test-0000" and eps[0]["source"] == "kitchen_test.json"


def test_real_savn_list_on_other_scenes(store_dir):
    """SAVN's real kitchen list names FloorPlans 22-30, which this scene set lacks: one line, exit 2."""
    from conftest import shared_path

    path = shared_path("savn", "kitchen_test.json")
    res = runner.invoke(app, ["episodes", "--out", str(store_dir), "--savn", str(path), "--scenes", "small",
                              "--name", "savnreal"])
    assert res.exit_code == 2
    assert res.output.strip() == f"error: {path}: record 1: FloorPlan28 is not in scenes scenes/small/v1"
    assert not (store_dir / "episodes" / "savnreal").exists()


def test_same_run_twice(store_dir):
    res = runner.invoke(app, ["eval", "--out", str(store_dir), "--run", "tiny", "--run", "tiny/v1", "--name", "dup"])
    assert res.exit_code == 2
    assert res.output.strip() == "error: the same run is given twice: tiny, tiny/v1"


def test_reuse_whatever_the_reference_form(store_dir):
    store = ArtifactStore(store_dir)
    ep = store.resolve("default", "episodes")
    base = ["eval", "--out", str(store_dir), "--random", "--bootstrap", "50", "--name", "forms", "--workers", "1"]
    first = runner.invoke(app, base)
    assert first.exit_code == 0 and "wrote eval/forms/v1" in first.output
    for extra in (["--episodes", "default"], ["--episodes", str(ep.path)], ["--episodes", "episodes/default/v1"]):
        again = runner.invoke(app, [*base, *extra])
        assert again.exit_code == 0 and again.output.startswith("reusing eval/forms/v1"), extra
