"""The scenes artifact: writing, reuse, loading, precomputed worlds, the generate command."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from kgtool.artifacts import ArtifactStore
from kgtool.cli import app
from kgtool.errors import KgtoolError
from kgtool.scenes.store import ensure_builtin_scenes, load_scene_set, parse_floorplan_list
from kgtool.sim.world import SimConfig, World

runner = CliRunner()


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("scenes") / "outputs"
    store = ArtifactStore(root)
    art = ensure_builtin_scenes(store, seed=0, floorplans=(1, 2, 401))
    return store, art


def test_artifact_layout_and_reuse(built):
    store, art = built
    assert art.ref == "scenes/builtin-subset/v1"
    index = json.loads((art.path / "index.json").read_text())
    assert sorted(index["floorplans"]) == ["1", "2", "401"]
    for fp in ("1", "2", "401"):
        assert (art.path / index["floorplans"][fp]["scene"]).is_file()
        assert (art.path / index["floorplans"][fp]["world"]).is_file()
    stats = json.loads((art.path / "stats.json").read_text())
    assert stats["rooms"]["kitchen"]["floorplans"] == 2 and stats["rooms"]["bathroom"]["floorplans"] == 1
    again = ensure_builtin_scenes(store, seed=0, floorplans=(1, 2, 401))
    assert again == art  # reused
    assert art.manifest["params"]["generator"]["seed"] == 0


def test_load_and_worlds(built):
    store, art = built
    ss = load_scene_set(store, "builtin-subset")
    assert ss.artifact == art
    assert ss.floorplans() == [1, 2, 401]
    assert ss.floorplans("kitchen") == [1, 2] and ss.floorplans("bathroom", "train") == [401]
    assert ss.floorplans("kitchen", "test") == [] and ss.floorplans(split="train") == [1, 2, 401]
    w = ss.world(2)
    fresh = World(ss.scenes[2], SimConfig())
    for name in ("transitions", "visible_ptr", "visible_obj"):
        np.testing.assert_array_equal(getattr(w, name), getattr(fresh, name))
    np.testing.assert_allclose(w.visible_box, fresh.visible_box, atol=1e-3)
    assert ss.world(2) is w  # cached
    other = ss.world("FloorPlan2", SimConfig(visibility_distance=1.0))
    assert other is not w and len(other.visible_obj) < len(w.visible_obj)
    with pytest.raises(KgtoolError, match="unknown floorplan FloorPlan3"):
        ss.world(3)
    with pytest.raises(KgtoolError, match="unknown room type"):
        ss.floorplans("garage")
    # by folder
    assert load_scene_set(store, art.path).scenes.keys() == ss.scenes.keys()


def test_parse_floorplan_list():
    assert parse_floorplan_list("1-3,201,FloorPlan301") == (1, 2, 3, 201, 301)
    for bad, msg in (("31", "no known room type"), ("x", "not a floorplan id"), ("5-2", "runs backwards"),
                     (",", "no floorplan given")):
        with pytest.raises(KgtoolError, match=msg):
            parse_floorplan_list(bad)


def test_cli_generate_subset_reuse_force(tmp_path):
    out = tmp_path / "o"
    r = runner.invoke(app, ["scenes", "generate", "--floorplans", "401-402", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "wrote scenes/builtin-subset/v1: 2 floorplans" in r.output
    r = runner.invoke(app, ["scenes", "generate", "--floorplans", "401-402", "--out", str(out)])
    assert "reusing scenes/builtin-subset/v1" in r.output
    r = runner.invoke(app, ["scenes", "generate", "--floorplans", "401-402", "--out", str(out), "--force"])
    assert "wrote scenes/builtin-subset/v2" in r.output
    r = runner.invoke(app, ["scenes", "generate", "--floorplans", "402", "--seed", "3", "--out", str(out)])
    assert "builtin-subset/v3" in r.output


def test_cli_bad_floorplan_subprocess(tmp_path):
    out = tmp_path / "o"
    p = subprocess.run([sys.executable, "-m", "kgtool", "scenes", "generate", "--floorplans", "77", "--out", str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 2
    assert p.stderr.strip() == "error: floorplan 77 belongs to no known room type"
    assert not (out / "scenes").exists() or not any((out / "scenes").rglob("manifest.json"))


def test_stats_hand_computed():
    from kgtool.scenes.model import Scene, SceneObject
    from kgtool.scenes.stats import format_stats_table, scene_set_stats
    from kgtool.scenes.store import SceneSet

    def o(t, x, z):
        return SceneObject(f"{t}|{x:+.2f}|+1.00|{z:+.2f}", t, (x, 1.0, z), (0.1, 0.1, 0.1))

    a = Scene(1, "kitchen", np.array([[0, 0], [0, 0.25]]),
              (o("Toaster", 0, 0), o("StoveBurner", 0.6, 0), o("StoveBurner", 3, 0)))
    b = Scene(2, "kitchen", np.array([[0, 0], [0, 0.25], [0.25, 0], [0.5, 0]]),
              (o("Toaster", 0, 0), o("Toaster", 2, 0), o("StoveBurner", 0, 1.5), o("Mug", 0, 0)))
    st = scene_set_stats(SceneSet(None, {1: a, 2: b}))
    k = st["rooms"]["kitchen"]
    assert k["reachable_cells"] == {"n": 2, "median": 3.0, "min": 2.0, "max": 4.0}
    assert k["types_per_scene"]["median"] == 2.5
    assert k["presence"]["Toaster"] == 2 and k["presence"]["Mug"] == 1 and k["presence"]["Fridge"] == 0
    d = k["target_parent_distance"]["Toaster|StoveBurner"]
    # distances to the nearest burner: 0.6 (scene 1), 1.5 and 2.5 (scene 2)
    assert d["n"] == 3 and d["median"] == pytest.approx(1.5) and d["within_1m"] == pytest.approx(1 / 3)
    assert k["target_parent_distance"]["Mug|StoveBurner"]["median"] == pytest.approx(1.5)
    assert k["target_parent_distance"]["Bread|Fridge"]["n"] == 0
    table = format_stats_table({"x": st})
    assert "| kitchen | reachable cells, median (range) | 3 (2-4) |" in table
    assert "| kitchen | Toaster -> StoveBurner | 1.50 (33%) |" in table
