"""`kgtool episodes --targets`: episode lists of some target types only (a run's held-out targets), and
`kgtool eval` saying when a run trained on the targets it is evaluated on."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from eval_helpers import FakeSceneSet, corridor_scene, make_run
from kgtool.artifacts import ArtifactStore
from kgtool.cli import app
from kgtool.errors import KgtoolError
from kgtool.evaluate.episodes import EpisodesConfig, draw_episodes
from kgtool.vocab import MJOLNIR_OBJECT_TYPES

runner = CliRunner()


@pytest.fixture(scope="module")
def scene_set():
    return FakeSceneSet([corridor_scene(21), corridor_scene(25, target="Apple"),
                         corridor_scene(221, "living_room", target="Painting", parent="Sofa")])


def test_all_episodes_are_of_the_targets_given(scene_set):
    rooms = ("kitchen", "living_room")
    every = draw_episodes(scene_set, EpisodesConfig(per_room=30, seed=3, rooms=rooms))
    assert {e.target for e in every} == {"Mug", "Apple", "Painting"}  # so the checks below can fail
    mugs = draw_episodes(scene_set, EpisodesConfig(per_room=30, seed=3, rooms=rooms, targets=("Mug",)))
    assert len(mugs) == 30 and {(e.room, e.floorplan, e.target) for e in mugs} == {("kitchen", 21, "Mug")}
    two = draw_episodes(scene_set, EpisodesConfig(per_room=30, seed=3, rooms=rooms, targets=("Painting", "Apple")))
    assert len(two) == 60
    assert {(e.floorplan, e.target) for e in two} == {(25, "Apple"), (221, "Painting")}


def test_a_room_whose_given_targets_are_in_none_of_its_floorplans_is_skipped_with_the_reason(scene_set):
    skipped: dict[str, str] = {}
    eps = draw_episodes(scene_set, EpisodesConfig(per_room=5, seed=3, rooms=("kitchen", "living_room"),
                                                  targets=("Toaster", "Painting")), skipped=skipped)
    assert [(e.room, e.floorplan, e.target) for e in eps] == [("living_room", 221, "Painting")] * 5
    assert skipped == {"kitchen": "no kitchen floorplan among [21, 25] has a reachable target of ('Toaster',)"}


def test_no_room_left_to_draw_is_refused_with_each_rooms_reason(scene_set):
    with pytest.raises(KgtoolError) as exc:
        draw_episodes(scene_set, EpisodesConfig(per_room=5, rooms=("kitchen",), targets=("Toaster",)))
    assert str(exc.value) == "no episodes drawn: no kitchen floorplan among [21, 25] has a reachable target of " \
                             "('Toaster',)"


def test_without_targets_a_room_with_no_reachable_target_is_an_error():
    no_kitchen_target = FakeSceneSet([corridor_scene(21, target="Painting")])  # a living-room target
    with pytest.raises(KgtoolError) as exc:
        draw_episodes(no_kitchen_target, EpisodesConfig(per_room=2, rooms=("kitchen",), floorplans=(21,)))
    assert str(exc.value) == ("no kitchen floorplan among [21] has a reachable target of "
                              "('Toaster', 'Spatula', 'Bread', 'Mug', 'CoffeeMachine', 'Apple')")


@pytest.mark.parametrize("targets, message", [
    (("Fridge",), "--targets: Fridge is not a target of the rooms drawn (kitchen, living_room)"),
    (("Mug", "CD", "Gizmo"), "--targets: CD, Gizmo are not a target of the rooms drawn (kitchen, living_room)"),
    ((), "--targets: no target type given"),
])
def test_targets_outside_the_rooms_are_refused(scene_set, targets, message):
    with pytest.raises(KgtoolError) as exc:
        draw_episodes(scene_set, EpisodesConfig(per_room=3, rooms=("kitchen", "living_room"), targets=targets))
    assert str(exc.value) == message


@pytest.mark.parametrize("args, message", [
    (["--targets", "Fridge", "--rooms", "kitchen"], "error: --targets: Fridge is not a target of the rooms drawn "
                                                    "(kitchen)"),
    (["--targets", " , "], "error: --targets: no target type given"),
])
def test_cli_bad_targets_one_line(tmp_path, args, message):
    res = runner.invoke(app, ["episodes", "--out", str(tmp_path), *args])
    assert res.exit_code == 2
    assert res.output.strip().splitlines() == [message]
    assert not (tmp_path / "episodes").exists()


def test_cli_targets_with_savn_refused(tmp_path):
    savn = tmp_path / "kitchen_test.json"
    savn.write_text("[]")
    res = runner.invoke(app, ["episodes", "--out", str(tmp_path / "o"), "--savn", str(savn), "--targets", "Mug"])
    assert res.exit_code == 2
    assert res.output.strip() == "error: --targets cannot be given with --savn (SAVN's lists are read as they are)"


@pytest.fixture(scope="module")
def store_dir(tmp_path_factory):
    from kgtool.scenes.config import GenerateConfig
    from kgtool.scenes.store import generate_builtin

    root = tmp_path_factory.mktemp("holdout") / "outputs"
    store = ArtifactStore(root)
    generate_builtin(store, GenerateConfig(floorplans=(21,), name="small"))
    make_run(store, "trained", MJOLNIR_OBJECT_TYPES)  # a run from before the field: held nothing out
    make_run(store, "held", MJOLNIR_OBJECT_TYPES,
             config={"model": "mjolnir-o", "holdout_targets": ["Apple", "Mug"]})
    return root


def test_eval_on_held_out_targets_names_the_run_that_trained_on_them(store_dir):
    res = runner.invoke(app, ["episodes", "--out", str(store_dir), "--per-room", "4", "--rooms", "kitchen",
                              "--targets", "Mug,Apple", "--name", "heldout"])
    assert res.exit_code == 0, res.output
    store = ArtifactStore(store_dir)
    art = store.resolve("heldout", "episodes")
    eps = json.loads((art.path / "episodes.json").read_text())
    assert len(eps) == 4 and {e["target"] for e in eps} <= {"Mug", "Apple"}
    assert art.manifest["params"]["targets"] == ["Mug", "Apple"]
    targets = [t for t in ("Mug", "Apple") if any(e["target"] == t for e in eps)]
    res = runner.invoke(app, ["eval", "--out", str(store_dir), "--run", "trained", "--run", "held", "--episodes",
                              "heldout", "--workers", "1", "--bootstrap", "50", "--name", "heldout"])
    assert res.exit_code == 0, res.output
    notes = [line for line in res.output.splitlines() if line.startswith("note:")]
    assert notes == [f"note: run runs/trained/v1 trained on {', '.join(targets)} (not held out)"]
    results = json.loads((store.resolve("heldout", "eval").path / "results.json").read_text())
    assert results["episode_targets"] == ["Mug", "Apple"]
    by_label = {m["label"]: m for m in results["models"]}
    assert by_label["trained"]["holdout_targets"] == [] and by_label["trained"]["evaluated_held_out"] == []
    assert by_label["held"]["holdout_targets"] == ["Apple", "Mug"]
    assert by_label["held"]["evaluated_held_out"] == sorted(targets)
    again = runner.invoke(app, ["eval", "--out", str(store_dir), "--run", "trained", "--run", "held", "--episodes",
                                "heldout", "--workers", "1", "--bootstrap", "50", "--name", "heldout"])
    assert again.exit_code == 0 and [ln for ln in again.output.splitlines() if ln.startswith("note:")] == notes


def test_a_list_without_targets_keeps_its_fingerprint_and_gives_no_note(store_dir):
    res = runner.invoke(app, ["episodes", "--out", str(store_dir), "--per-room", "2", "--rooms", "kitchen",
                              "--name", "all"])
    assert res.exit_code == 0, res.output
    art = ArtifactStore(store_dir).resolve("all", "episodes")
    assert "targets" not in art.manifest["params"]
    res = runner.invoke(app, ["eval", "--out", str(store_dir), "--run", "trained", "--episodes", "all",
                              "--workers", "1", "--bootstrap", "50", "--name", "all"])
    assert res.exit_code == 0, res.output
    assert "note:" not in res.output
