"""Episode lists: the seeded draw, the episodes.json format and its validation, SAVN's real lists."""

from __future__ import annotations

import json

import pytest

from conftest import shared_path
from eval_helpers import FakeSceneSet, corridor_scene
from kgtool.errors import KgtoolError
from kgtool.evaluate.episodes import (
    Episode,
    EpisodesConfig,
    StateLookup,
    draw_episodes,
    episodes_from_records,
    read_episodes_file,
    write_episodes,
)
from kgtool.evaluate.savn_episodes import read_savn_episodes


@pytest.fixture(scope="module")
def scene_set():
    # two kitchens of the test split, one living room; the living room's target is a Painting
    return FakeSceneSet([corridor_scene(21), corridor_scene(25, target="Apple"),
                         corridor_scene(221, "living_room", target="Painting", parent="Sofa")])


def test_draw_counts_targets_and_lengths(scene_set):
    cfg = EpisodesConfig(per_room=40, seed=3, rooms=("kitchen", "living_room"))
    eps = draw_episodes(scene_set, cfg)
    assert len(eps) == 80
    assert sum(e.room == "kitchen" for e in eps) == 40
    assert {e.floorplan for e in eps if e.room == "kitchen"} == {21, 25}
    assert {(e.floorplan, e.target) for e in eps} <= {(21, "Mug"), (25, "Apple"), (221, "Painting")}
    for e in eps:
        w = scene_set.world(e.floorplan)
        s = w.state_index[e.start]
        assert e.optimal_length == w.distance_to(e.target)[s] >= 1
        assert e.start.endswith("|0")  # horizon 0 at the start
    assert len({e.id for e in eps}) == 80


def test_draw_is_seeded_and_rooms_independent(scene_set):
    a = draw_episodes(scene_set, EpisodesConfig(per_room=20, seed=1, rooms=("kitchen", "living_room")))
    b = draw_episodes(scene_set, EpisodesConfig(per_room=20, seed=1, rooms=("kitchen", "living_room")))
    c = draw_episodes(scene_set, EpisodesConfig(per_room=20, seed=2, rooms=("kitchen", "living_room")))
    only_kitchen = draw_episodes(scene_set, EpisodesConfig(per_room=20, seed=1, rooms=("kitchen",)))
    assert a == b
    assert a != c
    assert [e for e in a if e.room == "kitchen"] == only_kitchen


def test_draw_user_floorplans_and_errors(scene_set):
    eps = draw_episodes(scene_set, EpisodesConfig(per_room=5, rooms=("kitchen",), floorplans=(25,)))
    assert {e.floorplan for e in eps} == {25}
    with pytest.raises(KgtoolError, match="not in scenes"):
        draw_episodes(scene_set, EpisodesConfig(per_room=5, rooms=("kitchen",), floorplans=(22,)))
    with pytest.raises(KgtoolError, match="belong to no room"):
        draw_episodes(scene_set, EpisodesConfig(per_room=5, floorplans=(999,)))
    with pytest.raises(KgtoolError, match="none of the bedroom test floorplans"):
        draw_episodes(scene_set, EpisodesConfig(per_room=5, rooms=("bedroom",)))


def test_episodes_json_roundtrip(tmp_path):
    eps = [Episode("kitchen-000", "kitchen", 21, "Mug", "0.00|0.00|0|0", 3),
           Episode("savn-1", "kitchen", 22, "Box", "-1.25|1.75|225|0", 7, ("Box|-02.27|+00.00|-03.55",), "x.json")]
    write_episodes(tmp_path, eps)
    assert read_episodes_file(tmp_path / "episodes.json") == eps
    rows = (tmp_path / "episodes.csv").read_text().splitlines()
    assert rows[0].startswith("id,room,floorplan,target,start,optimal_length")
    assert len(rows) == 3
    rec = json.loads((tmp_path / "episodes.json").read_text())[0]
    assert set(rec) >= {"id", "room", "floorplan", "target", "start", "optimal_length"}


@pytest.mark.parametrize("records, message", [
    ({"id": 1}, "expected a JSON list"),
    ([{"id": "a", "room": "kitchen"}], "record 1 lacks floorplan"),
    ([{"id": "a", "room": "kitchen", "floorplan": "FloorPlanX", "target": "Mug", "start": "0|0|0|0",
       "optimal_length": 1}], "record 1"),
    ([{"id": "a", "room": "kitchen", "floorplan": 21, "target": "Mug", "start": "0|0|0", "optimal_length": 1}],
     "not a state key"),
    ([{"id": "a", "room": "kitchen", "floorplan": 21, "target": "Mug", "start": "0|0|0|0", "optimal_length": 1}] * 2,
     "appears twice"),
    ([], "empty"),
])
def test_bad_episode_records(records, message):
    with pytest.raises(KgtoolError, match=message):
        episodes_from_records(records, "e.json")


def test_bad_episode_file(tmp_path):
    p = tmp_path / "e.json"
    p.write_text("[\n{")
    with pytest.raises(KgtoolError, match=r"e.json: invalid JSON: .* \(line 2\)"):
        read_episodes_file(p)


def test_state_lookup_ignores_number_format():
    lookup = StateLookup(["-1.25|1.75|225|0", "0.00|0.50|0|30"])
    assert lookup.get("-1.250|1.75|225|0") == 0
    assert lookup.get("0|0.5|0|30") == 1
    assert lookup.get("0|0.5|0|0") is None


def test_read_savn_real_lists():
    path = shared_path("savn", "kitchen_test.json")
    recs = read_savn_episodes(path)
    raw = json.loads(path.read_text())
    assert len(recs) == len(raw) == 991
    first = recs[0]
    assert first["floorplan"] == 28 and first["room"] == "kitchen" and first["target"] == "Box"
    assert first["target_ids"] == ("Box|-02.27|+00.00|-03.55",)
    assert first["start"] == "-2.25|-0.75|225|0"
    assert {r["floorplan"] for r in recs} == {22, 24, 26, 28, 30}
    bath = read_savn_episodes(shared_path("savn", "bathroom_test.json"))
    assert {r["room"] for r in bath} == {"bathroom"}
    assert max(len(r["target_ids"]) for r in bath) == 2


def test_read_savn_bad_record(tmp_path):
    p = tmp_path / "kitchen_test.json"
    p.write_text(json.dumps([{"scene": "FloorPlan22_physics", "goal_object_type": "Box", "task_data": [],
                              "state": {"x": 0, "y": 0.9, "z": 0, "rotation": 0, "horizon": 0}},
                             {"scene": "FloorPlan22_physics", "goal_object_type": "Box"}]))
    with pytest.raises(KgtoolError, match="record 2 is malformed"):
        read_savn_episodes(p)
