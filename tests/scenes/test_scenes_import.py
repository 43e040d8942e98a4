"""Importers (ALFRED, AI2-THOR metadata, SAVN), the SAVN export round trip, stats/show, and bad inputs."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from _scene_fakes import make_alfred
from conftest import shared_path
from kgtool.artifacts import ArtifactStore
from kgtool.cli import app
from kgtool.errors import KgtoolError
from kgtool.scenes.import_alfred import import_alfred
from kgtool.scenes.import_savn import import_savn
from kgtool.scenes.import_thor import import_thor_metadata
from kgtool.scenes.savn import export_savn
from kgtool.scenes.store import ensure_builtin_scenes, load_scene_set
from kgtool.scenes.typemap import TypeMapper, load_type_map
from kgtool.sim.world import World

runner = CliRunner()


# ----------------------------------------------------------------- tiny hand-made sources
def test_alfred_hand_made(tmp_path):
    mapper = TypeMapper()
    warnings: list[str] = []
    [scene] = import_alfred(make_alfred(tmp_path / "a"), mapper=mapper, warnings=warnings)
    assert scene.scene_id == "FloorPlan1" and scene.room_type == "kitchen" and len(scene.reachable) == 25
    by_type = {o.type: o for o in scene.objects}
    assert set(by_type) == {"Cabinet", "TableTop", "Sink", "SinkBasin", "Mug"}  # SideTable -> TableTop
    assert by_type["Cabinet"].object_id == "Cabinet|+01.00|+00.50|+00.00"
    assert by_type["Cabinet"].center == (1.0, 0.5, 0.0)
    mug = by_type["Mug"]
    assert mug.center[1] == pytest.approx(0.9 + mug.size[1] / 2)  # pivot at the bottom -> box centre
    assert any("Toaster" in w for w in warnings)  # listed, but ALFRED gives no position


def test_bedroom_side_table_maps_to_night_stand(tmp_path):
    [scene] = import_alfred(make_alfred(tmp_path / "a", fp=301))
    assert "NightStand" in scene.types and "TableTop" not in scene.types


def test_type_map_override(tmp_path):
    f = tmp_path / "map.json"
    f.write_text(json.dumps({"SideTable": "Desk", "Mug": None}))
    [scene] = import_alfred(make_alfred(tmp_path / "a"), mapper=TypeMapper(load_type_map(f)))
    assert "Desk" in scene.types and "Mug" not in scene.types
    f.write_text(json.dumps({"SideTable": "Spaceship"}))
    with pytest.raises(KgtoolError, match="not in the vocabulary"):
        load_type_map(f)


@pytest.mark.shared
def test_alfred_real_data():
    root = shared_path("alfred")
    mapper = TypeMapper()
    scenes = import_alfred(root, mapper=mapper, floorplans=(1, 301))
    assert [s.floorplan for s in scenes] == [1, 301]
    k = scenes[0]
    assert len(k.reachable) == len(np.load(root / "layouts" / "FloorPlan1-layout.npy"))
    assert {"Fridge", "CounterTop", "Sink", "Mug", "Apple", "Bread"} <= set(k.types)
    assert "Bed" in scenes[1].types
    assert not mapper.unmapped
    w = World(k)
    assert w.goal_mask("Fridge").any() and w.goal_mask("Mug").any()


@pytest.mark.shared
def test_thor_metadata_real_data():
    f = shared_path("thor-metadata", "default-layout-10-scenes.json")
    mapper = TypeMapper()
    scenes = import_thor_metadata(f, mapper=mapper)
    assert sorted(s.floorplan for s in scenes) == [6, 9, 14, 21, 207, 230, 306, 320, 404, 425]
    s6 = next(s for s in scenes if s.floorplan == 6)
    apple = next(o for o in s6.objects if o.object_id == "Apple|-00.48|+00.97|+00.41")
    assert apple.size == pytest.approx((0.1288, 0.1406, 0.1288), abs=2e-3)
    assert apple.receptacle == "CounterTop|-00.36|+00.95|+01.09"
    assert "Floor" not in s6.types
    by_fp = {s.floorplan: s for s in scenes}
    assert "TableTop" in by_fp[207].types and not {"CoffeeTable", "SideTable", "TVStand"} & set(by_fp[207].types)
    assert "NightStand" in by_fp[306].types  # a bedroom's SideTable
    assert mapper.dropped.get("Faucet", 0) > 0
    assert len(s6.reachable) > 50
    # with ALFRED's layouts as the reachable grid
    alfred = shared_path("alfred", "layouts")
    s6b = next(s for s in import_thor_metadata(f, layouts=alfred) if s.floorplan == 6)
    assert len(s6b.reachable) == len(np.load(alfred / "FloorPlan6-layout.npy"))


def test_thor_metadata_plain_list_and_defaults(tmp_path):
    f = tmp_path / "FloorPlan402-objects.json"
    f.write_text(json.dumps([{"objectType": "Toilet", "objectId": "Toilet|+00.50|+00.00|+00.50",
                              "position": {"x": 0.5, "y": 0.0, "z": 0.5}},
                             {"objectType": "Floor", "objectId": "Floor|+00.00|+00.00|+00.00",
                              "position": {"x": 0, "y": 0, "z": 0},
                              "axisAlignedBoundingBox": {"center": {"x": 0, "y": -0.05, "z": 0},
                                                         "size": {"x": 3, "y": 0.1, "z": 3}}}]))
    [s] = import_thor_metadata(f)
    assert s.floorplan == 402 and s.types == ["Toilet"]
    toilet = s.objects[0]
    assert toilet.size == (0.45, 0.80, 0.70) and toilet.center[1] == pytest.approx(0.40)
    assert s.extras["floor_y"] == 0.0 and len(s.reachable) > 40


def test_savn_round_trip(tmp_path):
    store = ArtifactStore(tmp_path / "o")
    ensure_builtin_scenes(store, floorplans=(402,))
    ss = load_scene_set(store)
    art, reused = export_savn(store, ss)
    assert not reused and art.ref == "savn/builtin-subset/v1"
    folder = art.path / "FloorPlan402"
    for f in ("graph.json", "grid.json", "visible_object_map.json", "objects_bb.json", "metadata.json"):
        assert (folder / f).is_file()
    graph = json.loads((folder / "graph.json").read_text())
    assert graph["directed"] and graph["nodes"][0]["id"].count("|") == 3
    [scene] = import_savn(art.path)
    w0, w1 = ss.world(402), World(scene)
    assert w1.states == w0.states
    np.testing.assert_array_equal(w1.transitions, w0.transitions)
    np.testing.assert_array_equal(w1.visible_ptr, w0.visible_ptr)
    assert [w1.objects[i].object_id for i in w1.visible_obj] == [w0.objects[i].object_id for i in w0.visible_obj]
    np.testing.assert_allclose(w1.visible_box, w0.visible_box, atol=1e-3)
    for t in ("Toilet", "Mirror", "SoapBar"):
        np.testing.assert_array_equal(w1.distance_to(t), w0.distance_to(t))
    # the graph restricts moves: drop one MoveAhead link and that move fails after import
    s = next(i for i in range(w0.n_states) if w0.transitions[i, 0] != i)
    graph["links"] = [link for link in graph["links"]
                      if not (link["source"] == w0.states[s] and link["action"] == "MoveAhead")]
    (folder / "graph.json").write_text(json.dumps(graph))
    [scene2] = import_savn(folder)
    assert World(scene2).transitions[s, 0] == s
    assert export_savn(store, ss)[1]  # reused


def test_cli_import_stats_show_export(tmp_path):
    out = tmp_path / "o"
    src = make_alfred(tmp_path / "a")
    r = runner.invoke(app, ["scenes", "import", "--from", "alfred", str(src), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "wrote scenes/alfred/v1: 1 floorplans" in r.output and "Toaster" in r.output
    r = runner.invoke(app, ["scenes", "import", "--from", "alfred", str(src), "--out", str(out)])
    assert "reusing scenes/alfred/v1" in r.output
    r = runner.invoke(app, ["scenes", "generate", "--floorplans", "1", "--out", str(out)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["scenes", "stats", "--out", str(out), "--json", str(tmp_path / "s.json")])
    assert r.exit_code == 0, r.output
    header = r.output.splitlines()[0]
    assert "scenes/alfred/v1" in header and "scenes/builtin-subset/v1" in header
    assert "| kitchen | reachable cells, median (range) | 25 (25-25) |" in r.output
    assert "Toaster -> StoveBurner" in r.output
    r2 = runner.invoke(app, ["scenes", "stats", "--room", "bathroom", "--out", str(out)])
    assert r2.exit_code == 0 and "kitchen" not in r2.output
    r2 = runner.invoke(app, ["scenes", "stats", "--room", "garage", "--out", str(out)])
    assert r2.exit_code == 2 and "unknown room type 'garage'" in r2.output
    stats = json.loads((tmp_path / "s.json").read_text())
    assert stats["scenes/alfred/v1"]["rooms"]["kitchen"]["reachable_cells"]["median"] == 25
    png = tmp_path / "map.png"
    r = runner.invoke(app, ["scenes", "show", "FloorPlan1", "--png", str(png), "--pose", "0.00|0.00|90|0",
                            "--scenes", "alfred", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert png.stat().st_size > 5000 and "Cabinet" in r.output  # the cabinet 1 m to the east is seen
    r = runner.invoke(app, ["scenes", "show", "FloorPlan1", "--png", str(png), "--pose", "9.00|0.00|90|0",
                            "--scenes", "alfred", "--out", str(out)])
    assert r.exit_code == 2 and "is not a state of FloorPlan1" in r.output
    r = runner.invoke(app, ["scenes", "show", "FloorPlan7", "--png", str(png), "--out", str(out)])
    assert r.exit_code == 2 and "unknown floorplan FloorPlan7" in r.output
    r = runner.invoke(app, ["scenes", "export", "--format", "savn", "--scenes", "alfred", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert (out / "savn" / "alfred" / "v1" / "FloorPlan1" / "graph.json").is_file()
    r = runner.invoke(app, ["scenes", "export", "--format", "habitat", "--out", str(out)])
    assert r.exit_code == 2 and "unknown export format" in r.output


# ----------------------------------------------------------------- bad inputs: one line, exit 2, nothing left
def _run(args, out, subprocess_: bool = False):
    if subprocess_:
        p = subprocess.run([sys.executable, "-m", "kgtool", *args, "--out", str(out)], capture_output=True, text=True)
        code, text = p.returncode, p.stderr
    else:
        r = runner.invoke(app, [*args, "--out", str(out)])
        code, text = r.exit_code, r.output
    assert code == 2, text
    lines = text.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), text
    assert not list((out / "scenes").rglob("manifest.json")) if (out / "scenes").exists() else True
    assert not list((out / "scenes").rglob(".building-*")) if (out / "scenes").exists() else True
    return lines[0]


def _alfred_bad(tmp_path, **kw) -> Path:
    return make_alfred(tmp_path / "bad", **kw)


@pytest.mark.parametrize("case, expect", [
    ("unknown-format", "unknown scene format 'habitat'"),
    ("unknown-floorplan", "FloorPlan99: unknown floorplan"),
    ("missing-openable", "missing required file FloorPlan1-openable.json"),
    ("no-layouts", "missing required files: no FloorPlan<N>-layout.npy"),
    ("bad-object-id", "objectId 'Cabinet|left|+00.50' does not parse"),
    ("empty-grid", "FloorPlan1: the reachable grid is empty"),
    ("off-lattice", "is off the 0.25 m lattice"),
    ("nan-grid", "NaN or infinite positions"),
    ("nan-pose", "scene.object_poses[0] (Mug_1a2b): NaN or infinite position"),
])
def test_bad_alfred_inputs(tmp_path, case, expect):
    out = tmp_path / "o"
    fmt = "alfred"
    if case == "unknown-format":
        src, fmt = _alfred_bad(tmp_path), "habitat"
    elif case == "unknown-floorplan":
        src = _alfred_bad(tmp_path, fp=99)
    elif case == "missing-openable":
        src = _alfred_bad(tmp_path)
        (src / "layouts" / "FloorPlan1-openable.json").unlink()
    elif case == "no-layouts":
        src = tmp_path / "empty"
        src.mkdir()
    elif case == "bad-object-id":
        src = _alfred_bad(tmp_path, openable={"Cabinet|left|+00.50": [0, 0, 0, 0]})
    elif case == "empty-grid":
        src = _alfred_bad(tmp_path, layout=np.zeros((0, 2)))
    elif case == "off-lattice":
        src = _alfred_bad(tmp_path, layout=np.array([[0.0, 0.0], [0.1, 0.25]]))
    elif case == "nan-grid":
        src = _alfred_bad(tmp_path, layout=np.array([[0.0, 0.0], [np.nan, 0.25]]))
    else:
        src = _alfred_bad(tmp_path, poses=[{"objectName": "Mug_1a2b", "position": {"x": float("nan"), "y": 1, "z": 0}}])
    line = _run(["scenes", "import", "--from", fmt, str(src)], out, subprocess_=case == "nan-pose")
    assert expect in line, line
    if case not in ("unknown-format", "no-layouts"):
        assert str(src) in line or "FloorPlan" in line


def test_bad_savn_inputs(tmp_path):
    store = ArtifactStore(tmp_path / "src")
    ensure_builtin_scenes(store, floorplans=(401,))
    art, _ = export_savn(store, load_scene_set(store))
    out = tmp_path / "o"
    bad = tmp_path / "savn"
    shutil.copytree(art.path, bad, ignore=shutil.ignore_patterns("manifest.json"))
    folder = bad / "FloorPlan401"
    graph = json.loads((folder / "graph.json").read_text())
    graph["nodes"][3]["id"] = "kitchen-corner"
    (folder / "graph.json").write_text(json.dumps(graph))
    line = _run(["scenes", "import", "--from", "savn", str(bad)], out)
    assert "graph.json: node 3 id 'kitchen-corner' is not a state key" in line
    (folder / "visible_object_map.json").unlink()
    line = _run(["scenes", "import", "--from", "savn", str(bad)], out)
    assert "FloorPlan401: missing required file visible_object_map.json" in line
    vis = {"Mirror|+0.5|1.5": ["0.00|0.00|0|0"]}
    (folder / "visible_object_map.json").write_text(json.dumps(vis))
    (folder / "metadata.json").unlink()
    (folder / "objects_bb.json").unlink()
    graph["nodes"][3]["id"] = graph["nodes"][2]["id"]
    (folder / "graph.json").write_text(json.dumps(graph))
    line = _run(["scenes", "import", "--from", "savn", str(bad)], out)
    assert "visible_object_map.json: objectId 'Mirror|+0.5|1.5' does not parse" in line


def test_bad_thor_metadata(tmp_path):
    out = tmp_path / "o"
    f = tmp_path / "meta.json"
    f.write_text(json.dumps({"garage": []}))
    assert "key 'garage' is not a floorplan" in _run(["scenes", "import", "--from", "thor-metadata", str(f)], out)
    f.write_text(json.dumps({"6": [{"objectType": "Mug", "objectId": "Mug|+0.1|+0.2|+0.3",
                                    "position": {"x": float("nan"), "y": 0, "z": 0}}]}))
    assert "floorplan 6, object 0: NaN or infinite position" in _run(["scenes", "import", "--from", "thor-metadata", str(f)], out)
    f.write_text(json.dumps({"6": [{"objectType": "Mug", "objectId": "Mug|x|y", "position": {"x": 0, "y": 0, "z": 0}}]}))
    assert "objectId 'Mug|x|y' does not parse" in _run(["scenes", "import", "--from", "thor-metadata", str(f)], out)
    f.write_text(json.dumps({"777": []}))
    assert "FloorPlan777: unknown floorplan" in _run(["scenes", "import", "--from", "thor-metadata", str(f)], out)


@pytest.mark.shared
def test_cli_real_alfred_and_stats_side_by_side(tmp_path):
    root = shared_path("alfred")
    out = tmp_path / "o"
    r = runner.invoke(app, ["scenes", "import", "--from", "alfred", str(root), "--floorplans", "1,201", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "wrote scenes/alfred/v1: 2 floorplans" in r.output
    assert "FloorPlan1: " in r.output and "Toaster" in r.output  # ALFRED has no toaster positions: reported
    r = runner.invoke(app, ["scenes", "generate", "--floorplans", "1,201", "--out", str(out)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["scenes", "stats", "--scenes", "builtin-subset", "--scenes", "alfred", "--out", str(out)])
    assert r.exit_code == 0, r.output
    n1 = len(np.load(root / "layouts" / "FloorPlan1-layout.npy"))
    assert f"| {n1} ({n1}-{n1}) |" in r.output
    assert r.output.splitlines()[0] == "| room | measure | scenes/builtin-subset/v1 | scenes/alfred/v1 |"


def test_savn_features_passed_through(tmp_path):
    store = ArtifactStore(tmp_path / "o")
    ensure_builtin_scenes(store, floorplans=(401,))
    art, _ = export_savn(store, load_scene_set(store))
    src = tmp_path / "savn"
    shutil.copytree(art.path, src, ignore=shutil.ignore_patterns("manifest.json"))
    payload = b"\x89HDF\r\n\x1a\n" + bytes(range(256)) * 64  # stands in for a feature file: never parsed
    (src / "FloorPlan401" / "resnet18_featuremap.hdf5").write_bytes(payload)
    r = runner.invoke(app, ["scenes", "import", "--from", "savn", str(src), "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    ss = load_scene_set(store, "savn")
    assert ss.scenes[401].extras["savn_features"].endswith("resnet18_featuremap.hdf5")
    art2, _ = export_savn(store, ss)
    assert (art2.path / "FloorPlan401" / "resnet18_featuremap.hdf5").read_bytes() == payload


@pytest.mark.shared
def test_savn_real_episodes_reachable_in_alfred_import():
    """SAVN's real bathroom test episodes, on ALFRED's layouts of the same floorplans: wherever the start pose
    is a state and the target type has a position, the simulator finds a path to seeing it."""
    from kgtool.sim.world import format_state_key
    from kgtool.vocab import floorplan_number

    episodes = json.loads(shared_path("savn", "bathroom_test.json").read_text())
    scenes = {s.floorplan: s for s in import_alfred(shared_path("alfred"), floorplans=(421, 422))}
    worlds = {fp: World(s) for fp, s in scenes.items()}
    checked = reachable = 0
    for e in episodes:
        fp = floorplan_number(e["scene"])
        if fp not in worlds or e["goal_object_type"] not in scenes[fp].types:
            continue
        w = worlds[fp]
        st = e["state"]
        key = format_state_key(st["x"], st["z"], st["rotation"], st["horizon"])
        if key not in w.state_index:
            continue
        checked += 1
        reachable += int(w.distance_to(e["goal_object_type"])[w.state_index[key]] >= 1)
    assert checked >= 20
    assert reachable / checked >= 0.9, (reachable, checked)


def test_savn_without_boxes_projects_them(tmp_path):
    store = ArtifactStore(tmp_path / "o")
    ensure_builtin_scenes(store, floorplans=(401,))
    ss = load_scene_set(store)
    art, _ = export_savn(store, ss)
    folder = tmp_path / "FloorPlan401"
    shutil.copytree(art.path / "FloorPlan401", folder)
    (folder / "objects_bb.json").unlink()
    [scene] = import_savn(folder)
    w0, w1 = ss.world(401), World(scene)
    np.testing.assert_array_equal(w1.visible_obj, w0.visible_obj)
    np.testing.assert_allclose(w1.visible_box, w0.visible_box, atol=1e-3)  # the same projection


def test_savn_other_horizons(tmp_path):
    from kgtool.scenes.generator import generate_scene
    from kgtool.scenes.savn import write_savn_scene
    from kgtool.sim.world import SimConfig

    cfg = SimConfig(horizons=(-30, 0, 30, 60))
    w0 = World(generate_scene(403), cfg)
    write_savn_scene(w0, tmp_path / "data" / "FloorPlan403")
    out = tmp_path / "o"
    r = runner.invoke(app, ["scenes", "import", "--from", "savn", str(tmp_path / "data"), "--out", str(out)])
    assert r.exit_code == 0, r.output
    ss = load_scene_set(ArtifactStore(out), "savn")
    w1 = ss.world(403)  # the set's own configuration by default
    assert w1.config.horizons == (-30, 0, 30, 60) and w1.states == w0.states
    np.testing.assert_array_equal(w1.visible_obj, w0.visible_obj)
    with pytest.raises(KgtoolError, match="horizons"):
        ss.world(403, SimConfig())
