"""Is the graph alive, in training: validation.csv's graph-activity columns, the dead-stage warning, and the
options that change the graph stages (--graph-unit) or train on a control graph (--graph-control)."""

from __future__ import annotations

import csv
import re

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

import _train_world as tw
from kgtool.agents import graph_activity
from kgtool.artifacts import ArtifactStore
from kgtool.cli import app
from kgtool.errors import KgtoolError
from kgtool.graph.controls import rewire_degree_preserving
from kgtool.train.checkpoints import load_checkpoint, resolve_checkpoint
from kgtool.train.config import TrainConfig, preset_config, train_command
from kgtool.train.inputs import inputs_line, with_graph_control
from kgtool.train.run_folder import GRAPH_ACTIVE_FIELDS, VAL_FIELDS

torch.set_num_threads(1)
runner = CliRunner()


def rows(path):
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_each_validation_records_every_graph_stage(tmp_path):
    from kgtool.train.runs import train

    r = train(ArtifactStore(tmp_path / "out"), tw.tiny_config(name="alive"), inputs=tw.tiny_inputs(), progress=False)
    got = rows(r.artifact.path / "validation.csv")
    assert list(got[0]) == VAL_FIELDS and VAL_FIELDS[-5:] == GRAPH_ACTIVE_FIELDS and len(got) == 2
    for row in got:
        stages = [float(row[f"active_{s}"]) for s in ("gcn1", "gcn2", "gcn3", "context")]
        assert all(0.0 <= f <= 1.0 for f in stages)
        assert row["graph_active"] == f"{min(stages):.4f}"
    fractions = r.artifact.manifest["validation"]["graph_activity"]
    assert list(fractions) == ["gcn1", "gcn2", "gcn3", "context"]
    assert got[-1]["graph_active"] == f"{min(fractions.values()):.4f}"


def test_no_g_has_no_context_stage_and_random_no_graph(tmp_path):
    from kgtool.train.runs import train

    store = ArtifactStore(tmp_path / "out")
    r = train(store, tw.tiny_config(model="mjolnir-o-no-g", name="nog"), inputs=tw.tiny_inputs(), progress=False)
    row = rows(r.artifact.path / "validation.csv")[-1]
    assert row["active_context"] == "" and row["active_gcn3"] != ""
    assert row["graph_active"] == min(row["active_gcn1"], row["active_gcn2"], row["active_gcn3"], key=float)
    r = train(store, tw.tiny_config(model="random", name="rnd"), inputs=tw.tiny_inputs(), progress=False)
    assert all(rows(r.artifact.path / "validation.csv")[-1][k] == "" for k in GRAPH_ACTIVE_FIELDS)


def test_a_dead_stage_is_one_warning_line_in_the_log_and_the_result(tmp_path, monkeypatch):
    from kgtool.train.runs import train

    monkeypatch.setattr(graph_activity, "DEAD_FRACTION", 1.01)  # every stage counts as dead
    r = train(ArtifactStore(tmp_path / "out"), tw.tiny_config(name="dead"), inputs=tw.tiny_inputs(), progress=False)
    warnings = [m for m in r.messages if m.startswith("warning: graph stage ")]
    assert len(warnings) == 1 and "\n" not in warnings[0]  # at the first of two validations, once
    assert re.match(r"warning: graph stage (gcn1|gcn2|gcn3|context) is dead at \d+ episodes \(", warnings[0])


def test_the_options_are_checked_and_left_out_of_earlier_runs_parameters():
    assert TrainConfig().graph_unit == "relu" and TrainConfig().graph_control is None
    assert preset_config("paper").graph_unit == "relu"  # the release's architecture
    for bad, message in ((dict(graph_unit="tanh"), "--graph-unit must be relu, leaky or norm, not 'tanh'"),
                         (dict(graph_control="full"), "--graph-control must be rewired or empty, not 'full'"),
                         (dict(graph_init="ones"), "--graph-init must be default or zero, not 'ones'"),
                         (dict(graph_control_seed=-1), "--graph-control-seed must be a whole number >= 0 (got -1)")):
        with pytest.raises(KgtoolError) as exc:
            TrainConfig(**bad)
        assert str(exc.value) == message
    plain = TrainConfig().to_dict()
    assert not {"graph_unit", "graph_init", "graph_control", "graph_control_seed"} & set(plain)  # fingerprints kept
    old = TrainConfig.from_dict(plain)
    assert (old.graph_unit, old.graph_init, old.graph_control, old.graph_control_seed) == ("relu", "default", None, 0)
    assert "--graph-init zero" in train_command(TrainConfig(graph_init="zero"))
    cfg = TrainConfig(graph_unit="norm", graph_control="rewired", graph_control_seed=3)
    assert cfg.to_dict()["graph_unit"] == "norm" and cfg.to_dict()["graph_control"] == "rewired"
    assert ("--graph-unit norm" in train_command(cfg) and "--graph-control rewired" in train_command(cfg)
            and "--graph-control-seed 3" in train_command(cfg))


def test_with_graph_control_replaces_both_adjacencies_and_says_so():
    inputs = tw.tiny_inputs()
    empty = with_graph_control(inputs, "empty", 0)
    assert not empty.adjacency.any() and not empty.adjacency_weighted.any()
    assert empty.types == inputs.types and empty.word_vectors is inputs.word_vectors
    assert inputs.adjacency.any()  # the inputs given are not changed
    rewired = with_graph_control(inputs, "rewired", 4)
    assert np.array_equal(rewired.adjacency, rewire_degree_preserving(inputs.adjacency, 4))
    assert "graph given (rewired, seed 4)" in inputs_line(rewired) and "graph given (empty)" in inputs_line(empty)
    assert with_graph_control(inputs, None, 0) is inputs


def test_train_on_an_empty_graph_through_the_cli(tmp_path):
    root = tmp_path / "out"
    tw.tiny_store(root)
    res = runner.invoke(app, ["train", "--out", str(root), "--episodes", "16", "--workers", "1", "--envs-per-worker",
                              "8", "--val-episodes", "2", "--checkpoint-every", "16", "--graph-control", "empty",
                              "--graph-unit", "leaky", "--name", "emptyg", "--quiet"])
    assert res.exit_code == 0, res.output
    run = ArtifactStore(root).resolve("emptyg", "runs")
    data = load_checkpoint(resolve_checkpoint(run.path, "last"))
    assert not np.asarray(data["model_inputs"]["adjacency"]).any()
    assert data["model_inputs"]["graph_unit"] == "leaky"
    assert run.manifest["params"]["graph_control"] == "empty"
    # with no edge every stage is 0: the run says so, one line per validation
    assert res.output.startswith("warning: graph stage gcn1 is dead at 16 episodes (0.0% of its values active on "
                                 "the validation states): only its leak passes on")
    bad = runner.invoke(app, ["train", "--out", str(root), "--graph-control", "shuffled", "--name", "x"])
    assert bad.exit_code == 2
    assert bad.output.strip() == "error: --graph-control must be rewired or empty, not 'shuffled'"


def test_a_zero_initialised_graph_embedding_adds_nothing_at_first():
    from kgtool.agents.base import ObsBatch
    from kgtool.agents.registry import make_model

    inputs = tw.tiny_inputs()
    kw = inputs.model_inputs(False, 16, None, "probs", "relu", "zero")
    assert kw["graph_init"] == "zero" and "graph_init" not in inputs.model_inputs(False, 16, None)
    torch.manual_seed(0)
    model = make_model("mjolnir-o", **kw)
    assert not model.final_mapping.weight.any() and not model.final_mapping.bias.any()
    ctx = torch.rand(3, len(inputs.types), 5)
    assert not model.graph_embedding(ctx).any()
    obs = ObsBatch(ctx, torch.zeros(3, dtype=torch.int64), torch.zeros(3, dtype=torch.int64))
    logits, value, _ = model(obs)
    logits.sum().add(value.sum()).backward()
    assert model.final_mapping.weight.grad.abs().sum() > 0  # it grows from the first update
    assert not model.W3.weight.grad.any()  # and the stages behind it wait for it
