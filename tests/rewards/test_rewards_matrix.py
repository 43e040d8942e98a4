"""build-m on hand-made scenes: counts, normalisation, files, reuse, bad input."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from _scene_fakes import hand_scenes, obj, scene
from kgtool.artifacts import ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.rewards.config import MConfig
from kgtool.rewards.counting import count_near
from kgtool.rewards.matrix import PartialRewardMatrix, load_partial_reward_matrix, matrix_from_c2p, read_matrix_csv
from kgtool.rewards.stage import build_partial_reward_matrices, build_partial_reward_matrix
from kgtool.scenes.model import Scene
from kgtool.scenes.sources import SceneSource

TARGETS = ("Mug", "Apple", "Bread")
PARENTS = ("Sink", "CounterTop", "Fridge")


def source() -> SceneSource:
    return SceneSource(hand_scenes(), "hand-made")


def cfg(**kw) -> MConfig:
    base = dict(room="kitchen", targets=TARGETS, parents=PARENTS, floorplans=(1, 2))
    base.update(kw)
    return MConfig(**base)


def test_counts_targets_unit_3d():
    sc = hand_scenes()
    c = count_near([sc[1], sc[2]], TARGETS, PARENTS, 1.0, "3d", "targets")
    assert c.total.tolist() == [[1, 1, 1], [2, 0, 0], [0, 0, 0]]
    assert c.by_floorplan[0].tolist() == [[1, 1, 1], [1, 0, 0], [0, 0, 0]]
    assert c.by_floorplan[1].tolist() == [[0, 0, 0], [1, 0, 0], [0, 0, 0]]
    assert c.target_instances.tolist() == [3, 2, 1]
    assert c.parent_instances.tolist() == [2, 2, 2]
    assert c.lonely_targets.tolist() == [1, 0, 1]


def test_counts_pairs_unit_and_floor_distance():
    sc = hand_scenes()
    pairs = count_near([sc[1], sc[2]], TARGETS, PARENTS, 1.0, "3d", "pairs")
    assert pairs.total.tolist() == [[1, 2, 1], [2, 0, 0], [0, 0, 0]]
    floor = count_near([sc[1], sc[2]], TARGETS, PARENTS, 1.0, "floor", "targets")
    assert floor.total.tolist() == [[1, 1, 1], [2, 0, 1], [0, 0, 0]]
    small = count_near([sc[1], sc[2]], TARGETS, PARENTS, 0.7, "3d", "targets")
    assert small.total.tolist() == [[1, 0, 0], [1, 0, 0], [0, 0, 0]]


def test_an_object_is_never_near_itself():
    one = scene(1, [obj("CounterTop", 0, 1, 0)])
    two = scene(2, [obj("CounterTop", 0, 1, 0), obj("CounterTop", 0.5, 1, 0)])
    c = count_near([one, two], ("CounterTop",), ("CounterTop",), 1.0)
    assert c.total.tolist() == [[2]]


def test_build_writes_every_file(store_root: Path):
    store = ArtifactStore(store_root)
    res = build_partial_reward_matrix(store, cfg(), source())
    a = res.artifact
    assert a.ref == "m/kitchen/v1" and not res.reused
    third = 1 / 3
    expected = np.array([[third, third, third], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert np.allclose(np.load(a.path / "M.npy"), expected)
    assert res.zero_rows == ["Bread"]
    assert any("Bread" in w for w in res.warnings)
    sums = res.matrix.values.sum(axis=1)
    assert sums[0] == pytest.approx(1.0) and sums[1] == pytest.approx(1.0) and sums[2] == 0
    targets, parents, values = read_matrix_csv(a.path / "M.csv")
    assert targets == list(TARGETS) and parents == list(PARENTS)
    assert np.allclose(values, expected, atol=1e-6)
    rows = list(csv.DictReader(open(a.path / "counts.csv")))
    mug_sink = next(r for r in rows if r["target"] == "Mug" and r["parent"] == "Sink")
    assert mug_sink["count"] == "1" and mug_sink["floorplans"] == "FloorPlan1:1"
    apple_sink = next(r for r in rows if r["target"] == "Apple" and r["parent"] == "Sink")
    assert apple_sink["floorplans"] == "FloorPlan1:1;FloorPlan2:1" and apple_sink["n_floorplans"] == "2"
    c2p = json.loads((a.path / "c2p_prob.json").read_text())
    assert c2p == {"Kitchen": {"Mug": {"Sink": 0.333333, "CounterTop": 0.333333, "Fridge": 0.333333},
                               "Apple": {"Sink": 1.0}, "Bread": {}}}
    md = (a.path / "M.md").read_text()
    assert "| Mug | **0.33** | **0.33** | **0.33** |" in md          # a three-way tie: all bold
    assert "| Apple | **1.00** | - | - |" in md
    assert "| Bread | - | - | - |" in md and "all-zero row" in md
    assert (a.path / "M.png").stat().st_size > 1000
    man = a.manifest
    assert man["zero_rows"] == ["Bread"] and man["params"]["floorplans"] == [1, 2]
    assert man["stats"]["target_instances"] == {"Mug": 3, "Apple": 2, "Bread": 1}


def test_rebuild_reuses_and_force_rebuilds(store_root: Path):
    store = ArtifactStore(store_root)
    first = build_partial_reward_matrix(store, cfg(), source())
    again = build_partial_reward_matrix(store, cfg(), source())
    assert again.reused and again.artifact.ref == first.artifact.ref
    forced = build_partial_reward_matrix(store, cfg(), source(), force=True)
    assert forced.artifact.version == 2
    other = build_partial_reward_matrix(store, cfg(distance="floor"), source())
    assert other.artifact.version == 3
    assert np.allclose(other.matrix.values[1], [2 / 3, 0, 1 / 3])


def test_moved_object_changes_the_fingerprint(store_root: Path):
    store = ArtifactStore(store_root)
    build_partial_reward_matrix(store, cfg(), source())
    sc = hand_scenes()
    sc[2] = scene(2, [obj("Apple", 0, 0, 0), obj("Sink", 5, 0, 0)])
    res = build_partial_reward_matrix(store, cfg(), SceneSource(sc, "hand-made"))
    assert not res.reused and res.artifact.version == 2


def test_loader_and_parent_probs(store_root: Path):
    store = ArtifactStore(store_root)
    build_partial_reward_matrix(store, cfg(), source())
    m = load_partial_reward_matrix(store, "kitchen")
    assert m.room == "kitchen" and m.targets == TARGETS and m.parents == PARENTS
    types = ["Apple", "Fridge", "Mug", "Sink", "CounterTop"]
    assert m.parent_probs("Apple", types).tolist() == [0, 0, 0, 1.0, 0]
    table = m.prob_table(types)
    assert table.shape == (5, 5) and np.allclose(table[2], [0, 1 / 3, 0, 1 / 3, 1 / 3])
    assert not table[0 + 1].any()  # Fridge is not a target
    with pytest.raises(KgtoolError, match="not a target"):
        m.parent_probs("Toaster", types)
    with pytest.raises(KgtoolError, match="not in the vocabulary"):
        m.parent_probs("Mug", ["Mug", "Sink"])
    assert load_partial_reward_matrix(store, "kitchen", "kitchen/v1").values.shape == (3, 3)


def test_c2p_json_round_trip(store_root: Path):
    store = ArtifactStore(store_root)
    res = build_partial_reward_matrix(store, cfg(), source())
    back = matrix_from_c2p(res.artifact.path / "c2p_prob.json", "kitchen", TARGETS, PARENTS, renormalise=False)
    assert np.allclose(back.values, res.matrix.values, atol=1e-6)
    assert back.to_c2p() == json.loads((res.artifact.path / "c2p_prob.json").read_text())


def test_default_floorplans_are_the_training_split(store_root: Path):
    sc = hand_scenes()
    sc[25] = scene(25, [obj("Mug", 0, 0, 0), obj("Sink", 0, 0, 0.1)])  # a test floorplan: left out
    res = build_partial_reward_matrix(ArtifactStore(store_root), cfg(floorplans=None), SceneSource(sc, "hand"))
    assert res.artifact.manifest["params"]["floorplans"] == [1, 2]
    assert res.missing_floorplans == list(range(3, 21))
    assert any("18 of the 20 train floorplans" in w for w in res.warnings)


def test_paper_lists_by_default_and_room_all(store_root: Path):
    sc = {
        1: scene(1, [obj("Toaster", 0, 1, 0), obj("StoveBurner", 0.3, 1, 0)]),
        201: scene(201, [obj("Laptop", 0, 1, 0), obj("Sofa", 0, 0.5, 0)], room="living_room"),
        301: scene(301, [obj("Pillow", 0, 1, 0), obj("Bed", 0, 0.5, 0)], room="bedroom"),
        401: scene(401, [obj("Towel", 0, 1, 0), obj("ShowerDoor", 0, 0.5, 0)], room="bathroom"),
    }
    store = ArtifactStore(store_root)
    results = build_partial_reward_matrices(store, ["kitchen", "living_room", "bedroom", "bathroom"], MConfig(),
                                            SceneSource(sc, "hand"))
    assert [r.artifact.ref for r in results] == ["m/kitchen/v1", "m/living_room/v1", "m/bedroom/v1", "m/bathroom/v1"]
    k = results[0].matrix
    assert k.parents == ("Fridge", "StoveBurner", "Microwave", "TableTop", "Sink", "CounterTop", "Shelf")
    assert k.row("Toaster")["StoveBurner"] == 1.0
    assert set(k.zero_rows) == {"Spatula", "Bread", "Mug", "CoffeeMachine", "Apple"}
    assert load_partial_reward_matrix(store, "living-room").row("Laptop")["Sofa"] == 1.0


# ----- bad input: one clear error, nothing written -----
def _nothing_written(store_root: Path) -> bool:
    m = store_root / "m"
    return not m.exists() or not any(p.name.startswith("v") for p in m.rglob("v*"))


@pytest.mark.parametrize("kw, match", [
    (dict(room="garage"), "unknown room type 'garage'"),
    (dict(radius=0.0), "positive"),
    (dict(radius=-1.0), "positive"),
    (dict(radius=float("nan")), "positive"),
    (dict(targets=("Mug", "Teapot")), "target 'Teapot' is not in the vocabulary"),
    (dict(parents=("Sink", "Counter")), "parent 'Counter' is not in the vocabulary"),
    (dict(floorplans=(1, 7)), "has no floorplan FloorPlan7"),
    (dict(floorplans=(1, 201)), "FloorPlan201 is a living_room floorplan"),
    (dict(distance="manhattan"), "unknown --distance"),
    (dict(count="both"), "unknown --count"),
])
def test_bad_config(store_root: Path, kw, match):
    with pytest.raises(KgtoolError, match=match):
        build_partial_reward_matrix(ArtifactStore(store_root), cfg(**kw), source())
    assert _nothing_written(store_root)


def test_no_training_floorplans_of_that_room(store_root: Path):
    with pytest.raises(KgtoolError, match=r"no train floorplans of bedroom \(FloorPlan301-320\)"):
        build_partial_reward_matrix(ArtifactStore(store_root), MConfig("bedroom"), source())
    # --room all validates every room before writing any
    with pytest.raises(KgtoolError, match="no train floorplans of living_room"):
        build_partial_reward_matrices(ArtifactStore(store_root), ["kitchen", "living_room"], MConfig(),
                                      SceneSource({k: v for k, v in hand_scenes().items() if k < 200}, "hand"))
    assert _nothing_written(store_root)


def test_scene_source_without_positions(store_root: Path):
    sc = hand_scenes()
    sc[2] = scene(2, [])
    with pytest.raises(KgtoolError, match="FloorPlan2 has no object positions"):
        build_partial_reward_matrix(ArtifactStore(store_root), cfg(), SceneSource(sc, "layouts-only"))
    sc[2] = Scene(2, "kitchen", np.array([[0.0, 0.0]]), (obj("Mug", 0, 0, 0),), extras={"positions": False})
    with pytest.raises(KgtoolError, match="no object positions"):
        build_partial_reward_matrix(ArtifactStore(store_root), cfg(), SceneSource(sc, "layouts-only"))
    assert _nothing_written(store_root)


def test_matrix_shape_checked():
    with pytest.raises(KgtoolError, match="expected 2 targets x 1 parents"):
        PartialRewardMatrix("kitchen", ("A", "B"), ("P",), np.zeros((1, 1)))


def test_scene_source_path_detection(tmp_path: Path, store_root: Path):
    from kgtool.scenes.sources import load_scene_source

    odd = tmp_path / "odd"
    odd.mkdir()
    (odd / "readme.txt").write_text("hi")
    with pytest.raises(KgtoolError, match="cannot tell which scene format"):
        load_scene_source(ArtifactStore(store_root), str(odd))
    with pytest.raises(KgtoolError, match="must be an existing path"):
        load_scene_source(ArtifactStore(store_root), str(tmp_path / "missing"), "alfred")
    with pytest.raises(KgtoolError, match="unknown scene format"):
        load_scene_source(ArtifactStore(store_root), None, "obj")
