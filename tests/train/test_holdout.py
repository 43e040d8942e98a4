"""`kgtool train --holdout-targets`: no training or validation episode of a held-out type; bad input is one line."""

from __future__ import annotations

import csv
from dataclasses import fields

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

import _train_world as tw
from kgtool.artifacts import ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.train.config import ADDED_FIELDS, TrainConfig
from kgtool.train.inputs import hold_out_targets

torch.set_num_threads(1)
MUG, TOASTER = tw.TYPES.index("Mug"), tw.TYPES.index("Toaster")


def _cfg(**kw):
    base = dict(model="mjolnir-o", episodes=32, workers=1, hidden_size=16, envs_per_worker=8, checkpoint_every=16,
                val_episodes_per_room=12, val_max_steps=5, lr=1e-3, keep_checkpoints=2, rooms=("kitchen",))
    base.update(kw)
    return TrainConfig(**base)


def test_the_field_is_kept_in_vocabulary_order_and_earlier_runs_load_as_before():
    cfg = TrainConfig(holdout_targets=("Vase", "Mug", "CD", "Towel"))
    assert cfg.holdout_targets == ("CD", "Mug", "Towel", "Vase")  # vocabulary (node) order, so one fingerprint
    d = cfg.to_dict()
    assert d["holdout_targets"] == ["CD", "Mug", "Towel", "Vase"]
    assert TrainConfig.from_dict(d).holdout_targets == ("CD", "Mug", "Towel", "Vase")
    plain = TrainConfig().to_dict()
    assert "holdout_targets" not in plain and ADDED_FIELDS["holdout_targets"] == ()
    # the options added later, at the value of runs from before them, are left out (kgtool.train.options)
    added_later = {name for name, before in ADDED_FIELDS.items() if getattr(TrainConfig(), name) == before}
    assert {"holdout_targets", "graph_unit", "graph_control"} <= added_later
    assert set(plain) == {f.name for f in fields(TrainConfig)} - added_later
    assert TrainConfig.from_dict(plain).holdout_targets == ()  # a run recorded before the field


def test_held_out_targets_leave_the_worlds_but_not_the_graph():
    inputs = tw.tiny_inputs()
    assert [w.targets for w in inputs.train_worlds] == [[MUG, TOASTER], [MUG, TOASTER]]
    held = hold_out_targets(inputs, ("Mug",))
    assert [w.targets for w in held.train_worlds] == [[TOASTER], [TOASTER]]
    assert [sorted(w.distance) for w in held.train_worlds + held.val_worlds] == [[TOASTER]] * 3
    assert [w.targets for w in held.val_worlds] == [[TOASTER]]
    assert held.types == tw.TYPES and held.word_vectors.shape == (len(tw.TYPES), 8)
    assert held.prob_tables["kitchen"][MUG].sum() == pytest.approx(1.0)  # the table keeps its rows
    assert [w.targets for w in inputs.train_worlds] == [[MUG, TOASTER], [MUG, TOASTER]]  # the inputs given stay
    assert hold_out_targets(inputs, ()) is inputs
    with pytest.raises(KgtoolError, match=r"^--holdout-targets: no training floorplan has a reachable target left "
                                          r"once Mug, Toaster are held out$"):
        hold_out_targets(inputs, ("Mug", "Toaster"))


@pytest.mark.parametrize("held, seen", [((), {"Mug", "Toaster"}), (("Mug",), {"Toaster"})])
def test_no_training_or_validation_episode_has_a_held_out_target(tmp_path, monkeypatch, held, seen):
    """Without held-out targets both targets occur (so the check can fail); with Mug held out none is Mug."""
    import kgtool.train.validation as validation
    from kgtool.train.runs import train

    drawn = []
    original = validation.draw_validation_episodes

    def spy(*args, **kwargs):
        episodes = original(*args, **kwargs)
        drawn.extend(episodes)
        return episodes

    monkeypatch.setattr(validation, "draw_validation_episodes", spy)  # imported by the loop when it starts
    r = train(ArtifactStore(tmp_path / "out"), _cfg(holdout_targets=held), inputs=tw.tiny_inputs(), progress=False)
    assert r.status == "finished" and r.episodes == 32
    with open(r.artifact.path / "episodes.csv", newline="") as fh:
        trained = [row["target"] for row in csv.DictReader(fh)]
    assert len(trained) == 32 and set(trained) == seen
    assert len(drawn) == 12 and {tw.TYPES[e.target] for e in drawn} == seen
    m = r.artifact.manifest
    assert m["holdout_targets"] == list(held)
    assert m["params"].get("holdout_targets", []) == list(held)


def test_sampler_draws_no_held_out_target():
    from kgtool.train.envs import TaskSampler

    held = hold_out_targets(tw.tiny_inputs(), ("Toaster",))
    episodes = TaskSampler(held.train_worlds, ["kitchen"], 30, np.random.default_rng(0)).sample_many(200)
    assert {e.target for e in episodes} == {MUG}


@pytest.mark.parametrize("value, message", [
    ("Mug,Gizmo", "error: --holdout-targets: unknown type 'Gizmo' (not in the vocabulary)"),
    ("Mug,Fridge", "error: --holdout-targets: Fridge is not a target of any room "
                   "(kitchen, living_room, bedroom, bathroom)"),
    ("Toaster,Spatula,Bread,Mug,CoffeeMachine,Apple",
     "error: --holdout-targets: every target of kitchen would be held out "
     "(Toaster, Spatula, Bread, Mug, CoffeeMachine, Apple); keep at least one to train on"),
    ("Toaster,Mug,Bread", "error: --holdout-targets: no training floorplan has a reachable target left once "
                          "Bread, Mug, Toaster are held out"),  # the tiny kitchens have no other target
])
def test_cli_bad_input_is_one_line_and_leaves_no_run(tmp_path, value, message):
    from kgtool.cli import app

    out = tmp_path / "out"
    tw.tiny_store(out)
    res = CliRunner().invoke(app, ["train", "--holdout-targets", value, "--episodes", "8", "--workers", "1",
                                   "--val-episodes", "0", "--rooms", "kitchen", "--out", str(out), "--quiet"])
    assert res.exit_code == 2, res.output
    assert res.output.strip().splitlines() == [message]
    assert not (out / "runs").exists()


def test_every_target_of_a_room_not_trained_may_be_held_out():
    cfg = TrainConfig(rooms=("kitchen",), holdout_targets=("Blinds", "DeskLamp", "Pillow", "AlarmClock", "CD"))
    assert cfg.holdout_targets == ("AlarmClock", "Blinds", "CD", "DeskLamp", "Pillow")
    with pytest.raises(KgtoolError, match="every target of bedroom would be held out"):
        TrainConfig(holdout_targets=cfg.holdout_targets)


def test_resume_refuses_the_option(tmp_path):
    from kgtool.cli import app

    res = CliRunner().invoke(app, ["train", "--resume", "mjolnir-o", "--holdout-targets", "Mug", "--out",
                                   str(tmp_path)])
    assert res.exit_code == 2
    assert res.output.strip().startswith("error: mjolnir-o: --holdout-targets cannot be given with --resume")
    assert not (tmp_path / "runs").exists()


def test_targets_no_training_floorplan_shows_are_named_in_one_line():
    from kgtool.train.inputs import missing_targets_note

    # the kitchen's paper targets in the tiny vocabulary: Toaster, Bread, Mug; the worlds' goals: Mug, Toaster
    assert missing_targets_note(tw.tiny_inputs()) == \
        "note: the training floorplans of the scene set never show Bread (kitchen): no episode trains on them"
    assert missing_targets_note(tw.tiny_inputs(targets=("Mug", "Toaster", "Bread"))) is None


def test_the_inputs_line_names_graph_vectors_with_their_width_and_scenes(tmp_path):
    from kgtool.artifacts import Artifact
    from kgtool.train.inputs import inputs_line

    inputs = tw.tiny_inputs()
    assert inputs_line(inputs) == f"inputs: graph given, word vectors given ({inputs.word_vectors.shape[1]}-d)"
    inputs.upstream = [Artifact("graph", "release", 1, tmp_path), Artifact("embeddings", "glove300", 2, tmp_path),
                       Artifact("m", "kitchen", 1, tmp_path), Artifact("scenes", "builtin", 1, tmp_path)]
    assert inputs_line(inputs) == (f"inputs: graph graph/release/v1, word vectors embeddings/glove300/v2 "
                                   f"({inputs.word_vectors.shape[1]}-d), scenes scenes/builtin/v1")
