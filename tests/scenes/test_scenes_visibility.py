"""Target visibility of a scene set (`kgtool scenes stats`) and the generator's extra target instances."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from eval_helpers import FakeSceneSet
from kgtool.cli import app
from kgtool.scenes import generator
from kgtool.scenes.model import Scene, SceneObject
from kgtool.scenes.stats import format_stats_table, scene_set_stats, target_visibility
from kgtool.vocab import DEFAULT_ROOMS

ANGLE = math.radians(22.5)  # halfway between headings 0 and 45: both see it, no other heading does


def _small(t: str, angle: float) -> SceneObject:
    """A 5 cm box 1 m from the origin at ``angle`` (0 = +z), 1 m up: inside the frustum of the two headings
    within 45 degrees of it, at both horizons (0 and 30)."""
    x, z = math.sin(angle), math.cos(angle)
    return SceneObject(f"{t}|{x:+.2f}|+1.00|{z:+.2f}", t, (x, 1.0, z), (0.05, 0.05, 0.05))


def _one_cell(fp: int, *objects: SceneObject, room: str = "kitchen") -> Scene:
    """One reachable cell: 8 rotations x 2 horizons = 16 states."""
    return Scene(fp, room, np.array([[0.0, 0.0]]), tuple(objects))


@pytest.fixture()
def scene_set():
    # FloorPlan1: a Mug and an Apple, each seen from 2 headings x 2 horizons = 4 of 16 states (0.25);
    # FloorPlan2: two Mugs on opposite sides, 8 of 16 (0.5); FloorPlan3: no target (not counted).
    return FakeSceneSet([
        _one_cell(1, _small("Mug", ANGLE), _small("Apple", -ANGLE - math.radians(90))),
        _one_cell(2, _small("Mug", ANGLE), _small("Mug", ANGLE + math.pi)),
        _one_cell(3, _small("Pen", ANGLE)),
    ])


def test_the_worlds_are_as_documented(scene_set):
    w = scene_set.world(1)
    seen = [w.states[i] for i in np.flatnonzero(w.goal_mask("Mug"))]
    assert seen == ["0.00|0.00|0|0", "0.00|0.00|0|30", "0.00|0.00|45|0", "0.00|0.00|45|30"]
    assert int(w.goal_mask("Apple").sum()) == 4 and int(scene_set.world(2).goal_mask("Mug").sum()) == 8


def test_target_visibility_exact(scene_set):
    v = target_visibility(scene_set, DEFAULT_ROOMS["kitchen"])
    assert v["targets"] == {"Mug": {"n": 2, "mean": 0.375, "min": 0.25, "max": 0.5},
                            "Apple": {"n": 1, "mean": 0.25, "min": 0.25, "max": 0.25}}
    assert list(v["targets"]) == ["Mug", "Apple"]  # the room's target order
    assert v["mean"] == pytest.approx(0.3125)  # (0.375 + 0.25) / 2: over the targets present
    assert target_visibility(scene_set, DEFAULT_ROOMS["bathroom"]) == {"mean": None, "targets": {}}


def test_stats_table_rows(scene_set):
    stats = scene_set_stats(scene_set)
    assert stats["rooms"]["kitchen"]["target_visibility"]["mean"] == pytest.approx(0.3125)
    table = format_stats_table({"a": stats}, distances=False)
    assert "| kitchen | states seeing a target, mean over targets (%) | 31.2 |" in table
    assert "| kitchen | states seeing Mug (%) | 37.5 |" in table
    assert "| kitchen | states seeing Toaster (%) | - |" in table
    without = scene_set_stats(scene_set, visibility=False)
    assert "target_visibility" not in without["rooms"]["kitchen"]
    assert "states seeing" not in format_stats_table({"a": without}, distances=False)


def test_cli_stats_visibility(tmp_path):
    runner = CliRunner()
    out = tmp_path / "out"
    r = runner.invoke(app, ["scenes", "generate", "--floorplans", "1,401", "--out", str(out)])
    assert r.exit_code == 0, r.output
    stored = json.loads(next((out / "scenes" / "builtin-subset").glob("v*/stats.json")).read_text())
    r = runner.invoke(app, ["scenes", "stats", "--out", str(out), "--no-distances", "--json", str(tmp_path / "s.json")])
    assert r.exit_code == 0, r.output
    printed = json.loads((tmp_path / "s.json").read_text())["scenes/builtin-subset/v1"]
    for room in ("kitchen", "bathroom"):
        v = printed["rooms"][room]["target_visibility"]
        assert v == stored["rooms"][room]["target_visibility"]  # the stored stats are the printed ones
        assert 0 < v["mean"] < 1
        line = next(x for x in r.output.splitlines() if x.startswith(f"| {room} | states seeing a target"))
        assert line.endswith(f"| {100 * v['mean']:.1f} |")
    r = runner.invoke(app, ["scenes", "stats", "--out", str(out), "--no-visibility"])
    assert r.exit_code == 0 and "states seeing" not in r.output


def _on_open_receptacle(scene: Scene, t: str) -> list[SceneObject]:
    closed = {o.object_id for o in scene.objects if o.type in ("Fridge", "Cabinet", "Drawer", "Microwave")}
    return [o for o in scene.objects_of_type(t) if o.receptacle and o.receptacle not in closed]


def test_extra_instances_add_only_the_table_types(monkeypatch):
    with_extra = generator.generate_scene(7, seed=0, visibility_check=False)
    monkeypatch.setattr(generator, "EXTRA_INSTANCE_PROBABILITY", {})
    plain = generator.generate_scene(7, seed=0, visibility_check=False)
    # the layout and every other object are unchanged (the extras draw from their own stream)
    np.testing.assert_array_equal(with_extra.reachable, plain.reachable)
    ids = {o.object_id for o in plain.objects}
    assert ids <= {o.object_id for o in with_extra.objects}
    added = [o for o in with_extra.objects if o.object_id not in ids]
    table = {"Spatula": 1.0, "Bread": 1.0, "Apple": 0.5}  # the kitchen entry
    assert added and {o.type for o in added} <= set(table)
    # probability 1: every Spatula and Bread on an open receptacle got its second (FloorPlan7 has the counter
    # space; on a full counter, as in FloorPlan2, the extra finds no place and is not added)
    for t in ("Spatula", "Bread"):
        assert len(_on_open_receptacle(with_extra, t)) == 2 * len(_on_open_receptacle(plain, t)) > 0
    by_id = {o.object_id: o for o in with_extra.objects}
    for o in added:
        assert by_id[o.receptacle].type in ("CounterTop", "TableTop")  # the recipe's kinds for these types


def test_bathrooms_have_no_extra_instances(monkeypatch):
    # no bathroom entry in the table: a bathroom is what it was before the extra instances existed
    s = generator.generate_scene(402, seed=0)
    monkeypatch.setattr(generator, "EXTRA_INSTANCE_PROBABILITY", {})
    assert generator.generate_scene(402, seed=0).to_dict() == s.to_dict()


def test_floorplans_sized_like_ithor():
    from kgtool.scenes.calibration import ITHOR_REACHABLE_CELLS

    # one test floorplan of each room type: iTHOR's 105, 118, 82 and 31 reachable cells, met within 10 %
    for fp in (21, 221, 321, 421):
        cells = len(generator.generate_scene(fp, seed=0, visibility_check=False).reachable)
        assert abs(cells / ITHOR_REACHABLE_CELLS[fp] - 1) <= generator.SIZE_TOLERANCE, (fp, cells)
    assert [ITHOR_REACHABLE_CELLS[f] for f in (21, 221, 321, 421)] == [105, 118, 82, 31]
