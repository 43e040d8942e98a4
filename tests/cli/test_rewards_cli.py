"""`kgtool build-m` through the CLI: output, reuse, --room all, --reference, and one-line errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import kgtool.scenes.sources as sources_mod
from _scene_fakes import hand_scenes, obj, scene
from kgtool.cli import app
from kgtool.scenes.sources import SceneSource

REPO = Path(__file__).resolve().parents[2]
runner = CliRunner()


def all_rooms_scenes() -> dict:
    sc = hand_scenes()
    sc.update({
        202: scene(202, [obj("Laptop", 0, 1, 0), obj("Sofa", 0, 0.5, 0)], room="living_room"),
        301: scene(301, [obj("Pillow", 0, 1, 0), obj("Bed", 0, 0.5, 0)], room="bedroom"),
        401: scene(401, [obj("Towel", 0, 1, 0), obj("ShowerDoor", 0, 0.5, 0)], room="bathroom"),
    })
    return sc


@pytest.fixture
def hand_source(monkeypatch):
    """Serve hand-made scenes as the scene source (the scene store is another stage's)."""
    calls = []

    def fake(store, spec=None, fmt="auto", seed=0):
        calls.append((spec, fmt))
        return SceneSource(all_rooms_scenes(), "hand-made")

    monkeypatch.setattr(sources_mod, "load_scene_source", fake)
    return calls


def run(*args: str):
    return runner.invoke(app, list(args))


def test_build_m_kitchen_then_reuse(tmp_path: Path, hand_source):
    out = str(tmp_path / "o")
    args = ["build-m", "--room", "kitchen", "--targets", "Mug,Apple,Bread", "--parents", "Sink,CounterTop,Fridge",
            "--out", out]
    r = run(*args)
    assert r.exit_code == 0, r.output
    assert "built m/kitchen/v1: 3 targets x 3 parents from hand-made, 2 floorplans" in r.output
    assert "warning: target Bread is never within 1 m of a parent: its row is all zero" in r.output
    assert "Mug     0.33        0.33    0.33" in r.output
    r = run(*args)
    assert r.exit_code == 0
    assert "reusing m/kitchen/v1 (inputs and parameters unchanged; --force rebuilds)" in r.output
    r = run(*args, "--force")
    assert "built m/kitchen/v2" in r.output
    r = run(*args, "--distance", "floor", "--count", "pairs", "--radius", "0.5", "--floorplans", "1")
    assert r.exit_code == 0 and "built m/kitchen/v3" in r.output
    man = json.loads((tmp_path / "o/m/kitchen/v3/manifest.json").read_text())
    assert man["params"]["distance"] == "floor" and man["params"]["count"] == "pairs"
    assert man["params"]["radius"] == 0.5 and man["params"]["floorplans"] == [1]


def test_room_all_and_paper_reference(tmp_path: Path, hand_source):
    out = tmp_path / "o"
    r = run("build-m", "--room", "all", "--reference", "paper", "--out", str(out))
    assert r.exit_code == 0, r.output
    assert "--room all: one artifact per room (kitchen, living_room, bedroom, bathroom)" in r.output
    for room in ("kitchen", "living_room", "bedroom", "bathroom"):
        v1 = out / "m" / room / "v1"
        for f in ("M.csv", "M.npy", "counts.csv", "c2p_prob.json", "M.md", "M.png", "reference.md",
                  "reference.json", "manifest.json"):
            assert (v1 / f).is_file(), (room, f)
    assert "living_room vs paper (Appendix B)" in r.output
    assert "Laptop" in r.output and "Sofa vs TableTop" in r.output


def test_reference_file(tmp_path: Path, hand_source):
    ref = tmp_path / "c2p.json"
    ref.write_text(json.dumps({"Kitchen": {"Mug": {"Sink": 0.5}, "Apple": {"Fridge": 0.4}}}))
    r = run("build-m", "--targets", "Mug,Apple", "--parents", "Sink,CounterTop,Fridge", "--reference", str(ref),
            "--out", str(tmp_path / "o"))
    assert r.exit_code == 0, r.output
    assert "mean L1 1.67, most likely parent agrees 1/2" in r.output
    assert "Apple  L1 2.000  Sink vs Fridge  DIFFER" in r.output


@pytest.mark.parametrize("args, message", [
    (["--room", "garage"], "error: unknown room type 'garage'"),
    (["--radius", "0"], "error: --radius must be a positive number of metres, not 0"),
    (["--radius", "-2"], "error: --radius must be a positive number of metres, not -2"),
    (["--targets", "Mug,Teapot"], "error: target 'Teapot' is not in the vocabulary"),
    (["--parents", "Sinkhole"], "error: parent 'Sinkhole' is not in the vocabulary"),
    (["--room", "bedroom", "--floorplans", "1"], "error: hand-made: FloorPlan1 is a kitchen floorplan"),
    (["--floorplans", "30-1"], "error: --floorplans: range '30-1' runs backwards"),
    (["--room", "all", "--targets", "Mug"], "error: --floorplans, --targets and --parents need a single --room"),
    (["--reference", "paper", "--room", "bedroom", "--floorplans", "1-2"], "is a kitchen floorplan"),
    (["--split", "dev"], "error: unknown split 'dev'"),
    (["--radius", "inf"], "error: --radius must be a positive number of metres"),
])
def test_bad_input_one_line_exit_2(tmp_path: Path, hand_source, args, message):
    out = tmp_path / "o"
    r = run("build-m", *args, "--out", str(out))
    assert r.exit_code == 2, r.output
    assert message in r.output
    assert "Traceback" not in r.output
    assert len([ln for ln in r.output.splitlines() if ln.startswith("error:")]) == 1
    assert not (out / "m").exists() or not any((out / "m").rglob("manifest.json"))


def test_no_training_floorplans_in_source(tmp_path: Path, monkeypatch):
    monkeypatch.setattr(sources_mod, "load_scene_source",
                        lambda store, spec=None, fmt="auto", seed=0: SceneSource(hand_scenes(), "hand-made"))
    r = run("build-m", "--room", "bedroom", "--out", str(tmp_path / "o"))
    assert r.exit_code == 2
    assert "error: hand-made: no train floorplans of bedroom (FloorPlan301-320) in this scene source" in r.output
    r = run("build-m", "--room", "all", "--out", str(tmp_path / "o"))
    assert r.exit_code == 2 and "no train floorplans of bedroom" in r.output  # checked before kitchen is written
    assert not (tmp_path / "o" / "m").exists() or not any((tmp_path / "o" / "m").rglob("manifest.json"))


def test_malformed_reference_cli(tmp_path: Path, hand_source):
    bad = tmp_path / "bad.json"
    bad.write_text('{"Kitchen": ')
    r = run("build-m", "--reference", str(bad), "--out", str(tmp_path / "o"))
    assert r.exit_code == 2 and "error: " in r.output and "bad.json: invalid JSON" in r.output
    assert hand_source == []  # rejected before the scene source was even loaded


def test_subprocess_bad_room(tmp_path: Path):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    for args, msg in ((["--room", "attic", "--radius", "-1"], "error: unknown room type 'attic'"),):
        p = subprocess.run([sys.executable, "-m", "kgtool", "build-m", *args, "--out", str(tmp_path / "o")],
                           capture_output=True, text=True, env=env, timeout=120)
        assert p.returncode == 2, p.stderr
        assert p.stderr.strip().splitlines() == [p.stderr.strip()] and msg in p.stderr


# ----- with the real scene store (a 3-floorplan built-in subset) -----
@pytest.fixture(scope="module")
def subset_store(tmp_path_factory) -> Path:
    from kgtool.artifacts import ArtifactStore
    from kgtool.scenes.store import ensure_builtin_scenes

    root = tmp_path_factory.mktemp("subset") / "o"
    ensure_builtin_scenes(ArtifactStore(root), floorplans=(1, 2, 3), precompute=False)
    return root


def test_builtin_subset_through_the_scene_store(subset_store: Path):
    r = run("build-m", "--scenes", "builtin-subset", "--out", str(subset_store))
    assert r.exit_code == 0, r.output
    assert "built m/kitchen/v1: 6 targets x 7 parents from scenes/builtin-subset/v1, 3 floorplans" in r.output
    assert "warning: 17 of the 20 train floorplans of kitchen are not in scenes/builtin-subset/v1" in r.output
    man = json.loads((subset_store / "m/kitchen/v1/manifest.json").read_text())
    assert [u["stage"] + "/" + u["name"] for u in man["upstream"]] == ["scenes/builtin-subset"]
    assert man["missing_floorplans"] == list(range(4, 21))
    r = run("build-m", "--scenes", "builtin-subset", "--room", "bedroom", "--out", str(subset_store))
    assert r.exit_code == 2
    assert "error: scenes/builtin-subset/v1: no train floorplans of bedroom (FloorPlan301-320)" in r.output
    r = run("build-m", "--scenes", "no-such-set", "--out", str(subset_store))
    assert r.exit_code == 2 and "error: no scenes/no-such-set artifact" in r.output


def test_subprocess_build_m_and_reuse(subset_store: Path):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    cmd = [sys.executable, "-m", "kgtool", "build-m", "--scenes", "builtin-subset", "--floorplans", "1-3",
           "--count", "pairs", "--out", str(subset_store)]
    first = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    assert first.returncode == 0, first.stderr
    assert "built m/kitchen/" in first.stdout
    again = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    assert again.returncode == 0 and "reusing m/kitchen/" in again.stdout
    from kgtool.artifacts import ArtifactStore
    from kgtool.rewards.matrix import load_partial_reward_matrix

    m = load_partial_reward_matrix(ArtifactStore(subset_store), "kitchen")
    sums = m.values.sum(axis=1)
    assert np.all((np.abs(sums - 1) < 1e-9) | (sums == 0))


def test_cli_choices_and_defaults_come_from_the_stage():
    from kgtool.cli.rewards import CountUnit, Distance, SceneFormat
    from kgtool.rewards.config import COUNT_UNITS, DISTANCES
    from kgtool.scenes.config import FORMATS
    from kgtool.scenes.sources import SCENE_FORMATS

    assert tuple(f.value for f in SceneFormat) == SCENE_FORMATS == ("auto", "artifact", *FORMATS)
    assert tuple(d.value for d in Distance) == DISTANCES and tuple(c.value for c in CountUnit) == COUNT_UNITS
    res = CliRunner().invoke(app, ["build-m", "--help"], env={"COLUMNS": "240"})
    assert "[default: kitchen]" in res.output and "[default: 1.0]" in res.output and "[default: 3d]" in res.output
