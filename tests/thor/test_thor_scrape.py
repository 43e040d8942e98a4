"""`kgtool scenes scrape` over the simulator double: the recorder, the round trip against `scenes export
--format savn`, AI2-THOR's metadata schema, resuming after a controller crash, and every bad input."""

from __future__ import annotations

import json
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
from kgtool.scenes.model import Scene, SceneObject
from kgtool.scenes.store import ensure_builtin_scenes, load_scene_set
from kgtool.sim.thor_double import ThorDouble
from kgtool.thor.controller import DoubleSource
from kgtool.thor.record import next_state, reachable_cells, record_floorplan
from kgtool.thor.scrape import ScrapeConfig, scrape_scenes

runner = CliRunner()
PLANS = (401, 402)  # two small bathrooms: seconds, not minutes


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    """A store holding scenes/builtin-subset with the two floorplans."""
    root = tmp_path_factory.mktemp("thor") / "outputs"
    ensure_builtin_scenes(ArtifactStore(root), floorplans=PLANS)
    return root


def _copy_store(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def tiny_scene() -> Scene:
    """Two cells, (0, 0) and (0.25, 0), and a mug 1 m east of the first, at counter height."""
    mug = SceneObject("Mug|+1.00|+0.90|+0.00", "Mug", (1.0, 0.9, 0.0), (0.1, 0.1, 0.1))
    return Scene(1, "kitchen", np.array([[0.0, 0.0], [0.25, 0.0]]), (mug,))


# ----------------------------------------------------------------- the recorder, hand-computed
def test_next_state_on_the_lattice():
    hs = (0, 30)
    assert next_state(0.0, 0.0, 0, 0, "MoveAhead", 0.25, 45, hs) == (0.0, 0.25, 0, 0)
    assert next_state(0.0, 0.0, 45, 0, "MoveAhead", 0.25, 45, hs) == (0.25, 0.25, 45, 0)  # diagonal cell
    assert next_state(0.0, 0.0, 225, 30, "MoveAhead", 0.25, 45, hs) == (-0.25, -0.25, 225, 30)
    assert next_state(0.0, 0.0, 0, 0, "RotateLeft", 0.25, 45, hs) == (0.0, 0.0, 315, 0)
    assert next_state(0.0, 0.0, 0, 0, "RotateRight", 0.25, 90, hs) == (0.0, 0.0, 90, 0)
    assert next_state(0.0, 0.0, 0, 0, "LookUp", 0.25, 45, hs) is None
    assert next_state(0.0, 0.0, 0, 0, "LookDown", 0.25, 45, hs) == (0.0, 0.0, 0, 30)
    assert next_state(0.0, 0.0, 0, 30, "LookDown", 0.25, 45, hs) is None


def test_record_tiny_scene(tmp_path):
    ctrl = ThorDouble({1: tiny_scene()}, scene="FloorPlan1", fieldOfView=90)
    counts = record_floorplan(ctrl, 1, tmp_path, grid=0.25, rotation_step=45, horizons=(0, 30), state_metadata=True)
    # 2 cells x 8 headings x 2 horizons; links: 2 rotations + 1 look per state, MoveAhead only east/west (2 x 2)
    assert counts == {"states": 32, "failed_teleports": 0, "links": 32 * 2 + 32 + 4, "cells": 2, "objects": 1,
                      "visible_objects": 1}
    graph = json.loads((tmp_path / "graph.json").read_text())
    moves = sorted((e["source"], e["target"]) for e in graph["links"] if e["action"] == "MoveAhead")
    assert moves == [("0.00|0.00|90|0", "0.25|0.00|90|0"), ("0.00|0.00|90|30", "0.25|0.00|90|30"),
                     ("0.25|0.00|270|0", "0.00|0.00|270|0"), ("0.25|0.00|270|30", "0.00|0.00|270|30")]
    assert json.loads((tmp_path / "grid.json").read_text()) == [{"x": 0.0, "y": 0.901, "z": 0.0},
                                                               {"x": 0.25, "y": 0.901, "z": 0.0}]
    seen = set(json.loads((tmp_path / "visible_object_map.json").read_text())["Mug|+1.00|+0.90|+0.00"])
    assert {"0.00|0.00|90|0", "0.00|0.00|90|30", "0.25|0.00|90|0"} <= seen  # facing it, 0.75-0.95 m away
    assert not any(k.split("|")[2] in ("270", "0", "180") for k in seen)  # back or side turned
    meta = json.loads((tmp_path / "metadata.json").read_text())
    assert meta["objects"] == [{"objectId": "Mug|+1.00|+0.90|+0.00", "objectType": "Mug",
                                "center": [1.0, 0.9, 0.0], "size": [0.1, 0.1, 0.1]}]
    states = json.loads((tmp_path / "state_metadata.json").read_text())
    assert len(states) == 32 and states["0.00|0.00|90|0"]["agent"]["rotation"]["y"] == 90.0
    bb = json.loads((tmp_path / "objects_bb.json").read_text())
    assert set(bb) == seen  # a box for every visible state (the double's detections are the visible objects)


def test_reachable_positions_off_the_lattice():
    class Ev:
        metadata = {"lastActionSuccess": True, "actionReturn": [{"x": 0.1, "y": 0.9, "z": 0.0}]}

    with pytest.raises(KgtoolError, match=r"FloorPlan7: reachable position \(0.1, 0\) is off the 0.25 m lattice"):
        reachable_cells(Ev(), 7, 0.25)
    Ev.metadata = {"lastActionSuccess": True, "actionReturn": [{"x": 0.5, "y": 0.9, "z": -0.25}] * 2}
    assert reachable_cells(Ev(), 7, 0.25) == ([(0.5, -0.25)], 0.9)


# ----------------------------------------------------------------- schema
def test_double_events_validate_against_ai2thor_schema():
    jsonschema = pytest.importorskip("jsonschema", reason="the schema test needs the jsonschema package (kgtool[dev])")
    schema = json.loads(shared_path("thor-metadata", "metadata-schema.json").read_text())
    ctrl = ThorDouble({1: tiny_scene()}, scene="FloorPlan1")
    for r, h in ((90, 0), (270, 30)):
        ev = ctrl.step(action="TeleportFull", x=0.0, y=0.901, z=0.0, rotation=dict(x=0, y=r, z=0), horizon=h,
                       standing=True)
        jsonschema.validate(json.loads(json.dumps(ev.metadata)), schema)
        assert ev.metadata["lastActionSuccess"] and ev.metadata["sceneName"] == "FloorPlan1_physics"
    assert [o["visible"] for o in ctrl.step(action="TeleportFull", x=0.0, y=0.9, z=0.0, rotation=dict(x=0, y=90, z=0),
                                            horizon=0).metadata["objects"]] == [True]
    bad = ctrl.step(action="TeleportFull", x=5.0, y=0.9, z=0.0, rotation=dict(x=0, y=0, z=0), horizon=0)
    assert bad.metadata["lastActionSuccess"] is False
    jsonschema.validate(json.loads(json.dumps(bad.metadata)), schema)



def test_recorded_state_metadata_validates(tmp_path):
    jsonschema = pytest.importorskip("jsonschema", reason="the schema test needs the jsonschema package (kgtool[dev])")
    schema = json.loads(shared_path("thor-metadata", "metadata-schema.json").read_text())
    ctrl = ThorDouble({1: tiny_scene()}, scene="FloorPlan1")
    record_floorplan(ctrl, 1, tmp_path, grid=0.25, rotation_step=45, horizons=(0, 30))
    states = json.loads((tmp_path / "state_metadata.json").read_text())
    validator = jsonschema.Draft7Validator(schema)
    assert len(states) == 32 and all(validator.is_valid(m) for m in states.values())


# ----------------------------------------------------------------- round trip against the SAVN export
def test_round_trip_matches_savn_export(built, tmp_path):
    root = _copy_store(built, tmp_path / "outputs")
    r = runner.invoke(app, ["scenes", "scrape", "--floorplans", "401,402", "--double", "builtin-subset",
                            "--fov", "90", "--no-state-metadata", "--out", str(root)])
    assert r.exit_code == 0, r.output
    assert "FloorPlan401:" in r.output and "wrote savn/thor/v1" in r.output and "wrote scenes/thor/v1" in r.output
    r = runner.invoke(app, ["scenes", "export", "--format", "savn", "--scenes", "builtin-subset", "--out", str(root)])
    assert r.exit_code == 0, r.output
    for fp in PLANS:
        scraped, exported = root / "savn/thor/v1" / f"FloorPlan{fp}", root / "savn/builtin-subset/v1" / f"FloorPlan{fp}"
        g1, g2 = (json.loads((d / "graph.json").read_text()) for d in (scraped, exported))
        assert [n["id"] for n in g1["nodes"]] == [n["id"] for n in g2["nodes"]]
        assert sorted(map(json.dumps, g1["links"])) == sorted(map(json.dumps, g2["links"]))
        v1, v2 = (json.loads((d / "visible_object_map.json").read_text()) for d in (scraped, exported))
        assert v1 == v2 and len(v1) > 5
        b1, b2 = (json.loads((d / "objects_bb.json").read_text()) for d in (scraped, exported))
        assert b1 == b2
    # the scene artifact every stage reads reproduces the source's worlds
    store = ArtifactStore(root)
    src, got = load_scene_set(store, "builtin-subset"), load_scene_set(store, "thor")
    for fp in PLANS:
        w1, w2 = src.world(fp), got.world(fp)
        assert w1.states == w2.states
        assert np.array_equal(w1.transitions, w2.transitions)
        assert np.array_equal(w1.visible_ptr, w2.visible_ptr) and np.array_equal(w1.visible_obj, w2.visible_obj)
        assert np.allclose(w1.visible_box, w2.visible_box, atol=5e-4)
    # rerunning reuses both artifacts
    r = runner.invoke(app, ["scenes", "scrape", "--floorplans", "401,402", "--double", "builtin-subset",
                            "--fov", "90", "--no-state-metadata", "--out", str(root)])
    assert r.exit_code == 0 and "reusing savn/thor/v1" in r.output and "reusing scenes/thor/v1" in r.output


def test_images_and_state_metadata(built, tmp_path):
    import h5py

    root = _copy_store(built, tmp_path / "outputs")
    store = ArtifactStore(root)
    cfg = ScrapeConfig(floorplans=(401,), name="img", images=True, image_size=64)
    res = scrape_scenes(store, cfg, DoubleSource(load_scene_set(store, "builtin-subset")))
    folder = res.savn.path / "FloorPlan401"
    n = res.counts["FloorPlan401"]["states"]
    with h5py.File(folder / "images.hdf5", "r") as f:
        assert len(f) == n and f[next(iter(f))].shape == (64, 64, 3) and f[next(iter(f))].dtype == np.uint8
    states = json.loads((folder / "state_metadata.json").read_text())
    assert len(states) == n and all(v["lastActionSuccess"] for v in states.values())


# ----------------------------------------------------------------- a controller that crashes mid-floorplan
class CrashingDouble(ThorDouble):
    """Raises like AI2-THOR after a Unity crash, at the given TeleportFull of the given floorplan."""

    def __init__(self, *a, crash_in: int, crash_at: int, **kw):
        self.crash_in, self.crash_at, self.teleports = crash_in, crash_at, 0
        super().__init__(*a, **kw)

    def step(self, action=None, **args):
        if action == "TeleportFull" and self.world is not None and self.world.scene.floorplan == self.crash_in:
            self.teleports += 1
            if self.teleports == self.crash_at:
                raise RuntimeError("Error encountered when running action TeleportFull in scene FloorPlan402_physics.")
        return super().step(action, **args)


class CrashingSource(DoubleSource):
    def start(self, config, first_scene):
        ctrl = CrashingDouble(self.scene_set.scenes, crash_in=402, crash_at=30, gridSize=config.grid_size,
                              fieldOfView=config.fov, visibilityDistance=config.visibility_distance,
                              width=config.width, height=config.height)
        ctrl.reset(first_scene)
        return ctrl


def test_crash_mid_floorplan_then_resume(built, tmp_path):
    root = _copy_store(built, tmp_path / "outputs")
    store = ArtifactStore(root)
    ss = load_scene_set(store, "builtin-subset")
    cfg = ScrapeConfig(floorplans=PLANS, state_metadata=False)
    with pytest.raises(KgtoolError) as exc:
        scrape_scenes(store, cfg, CrashingSource(ss))
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("FloorPlan402: the controller failed at TeleportFull to ")
    assert "RuntimeError" in msg and "rerun the same command to resume from FloorPlan402" in msg
    assert not (root / "savn").exists() and not (root / "scenes" / "thor").exists()  # nothing half-written
    [work] = (root / ".scrape").iterdir()
    assert sorted(p.name for p in work.iterdir()) == ["FloorPlan401"]  # the finished one is kept, no partial
    lines: list[str] = []
    res = scrape_scenes(store, cfg, DoubleSource(ss), log=lines.append)
    assert res.resumed == [401] and res.scraped == [402]
    assert lines[0].startswith("resuming: 1 floorplans already recorded") and lines[1].startswith("FloorPlan402:")
    assert not (root / ".scrape" / work.name).exists()
    # identical to an uninterrupted run
    other = ArtifactStore(_copy_store(built, tmp_path / "clean"))
    clean = scrape_scenes(other, cfg, DoubleSource(load_scene_set(other, "builtin-subset")))
    for fp in PLANS:
        for f in ("graph.json", "visible_object_map.json", "objects_bb.json", "grid.json"):
            a = (res.savn.path / f"FloorPlan{fp}" / f).read_bytes()
            assert a == (clean.savn.path / f"FloorPlan{fp}" / f).read_bytes(), f


# ----------------------------------------------------------------- bad input
def test_unknown_scene_one_line_nothing_written(built, tmp_path):
    root = _copy_store(built, tmp_path / "outputs")
    r = runner.invoke(app, ["scenes", "scrape", "--floorplans", "401,403", "--double", "builtin-subset",
                            "--no-state-metadata", "--out", str(root)])
    assert r.exit_code == 2
    assert r.output.strip().splitlines() == [
        "error: the controller does not know scene FloorPlan403 (2 scenes in its build)"]
    assert not (root / "savn").exists() and not (root / "scenes" / "thor").exists()
    assert not (root / ".scrape").exists() or not any((root / ".scrape").rglob("*.json"))


@pytest.mark.parametrize("args, message", [
    (["--floorplans", "999"], "error: floorplan 999 belongs to no known room type"),
    (["--floorplans", "401", "--rotation-step", "30"], "error: rotation step must be 45 or 90 degrees, got 30"),
    (["--floorplans", "401", "--fov", "200"], "error: field of view must be between 0 and 180 degrees, got 200.0"),
    (["--floorplans", "401", "--horizons", "30,0"], "error: horizons must be distinct ascending angles"),
    (["--floorplans", "401", "--horizons", "a"], "error: --horizons 'a': expected integers like 0,30"),
    (["--floorplans", "401", "--platform", "wayland"], "error: unknown platform 'wayland'; use one of: x11, cloud"),
])
def test_bad_options(tmp_path, args, message):
    r = runner.invoke(app, ["scenes", "scrape", *args, "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and r.output.strip().startswith(message), r.output
    assert len(r.output.strip().splitlines()) == 1 and not (tmp_path / "o" / "savn").exists()


def test_without_ai2thor_one_line_says_how(tmp_path):
    pytest.importorskip("kgtool")
    try:
        import ai2thor  # noqa: F401
        pytest.skip("ai2thor is installed here; this test checks the message a user without it sees")
    except ModuleNotFoundError:
        pass
    r = subprocess.run([sys.executable, "-m", "kgtool", "scenes", "scrape", "--floorplans", "1",
                        "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip() == ("error: AI2-THOR is not installed; install it with: pip install 'kgtool[thor]' "
                                "(ai2thor 5.x)")
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").rglob("manifest.json"))


def test_help_documents_the_real_use():
    r = runner.invoke(app, ["scenes", "scrape", "--help"], env={"COLUMNS": "200"})
    assert r.exit_code == 0
    for word in ("AI2-THOR", "kgtool[thor]", "--platform", "cloud", "Resumable", "--fov", "--visibility-distance",
                 "--images", "--double", "kgtool scenes scrape --floorplans 21-30,221-230,321-330,421-430",
                 "--x-display :99", "offline_data_dir = outputs/savn/thor/v1", "kgtool episodes --scenes thor"):
        assert word in " ".join(r.output.replace("│", " ").split()), word


def test_cli_images_through_the_double_are_rendered(built, tmp_path):
    import h5py

    root = _copy_store(built, tmp_path / "outputs")
    r = runner.invoke(app, ["scenes", "scrape", "--floorplans", "401", "--double", "builtin-subset", "--images",
                            "--image-size", "16", "--no-state-metadata", "--name", "img", "--out", str(root)])
    assert r.exit_code == 0, r.output
    with h5py.File(root / "savn/img/v1/FloorPlan401/images.hdf5", "r") as f:
        frame = f[next(iter(f))][()]
    assert frame.shape == (16, 16, 3) and frame.dtype == np.uint8 and frame.std() > 0  # kgtool's renderer, not black
