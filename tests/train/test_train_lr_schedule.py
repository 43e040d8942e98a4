"""`kgtool train --lr-schedule linear`: the learning rate falls from --lr to zero over the run's budget."""

from __future__ import annotations

import json
from dataclasses import fields

import pytest
import torch
from typer.testing import CliRunner

import _train_world as tw
from kgtool.artifacts import ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.train.checkpoints import list_checkpoints, load_checkpoint
from kgtool.train.config import ADDED_FIELDS, TrainConfig, lr_scale

torch.set_num_threads(1)


def _cfg(**kw):
    return tw.tiny_config(**{"episodes": 16, "checkpoint_every": 8, "val_episodes_per_room": 1, "val_max_steps": 5,
                             "keep_checkpoints": 9, **kw})


def test_scale_along_the_budget():
    assert [lr_scale("linear", p) for p in (0.0, 0.25, 0.5, 1.0, 1.5, -0.5)] == [1.0, 0.75, 0.5, 0.0, 0.0, 1.0]
    assert [lr_scale("constant", p) for p in (0.0, 0.7, 1.0)] == [1.0, 1.0, 1.0]


def test_bad_schedule_is_one_line():
    with pytest.raises(KgtoolError, match=r"^--lr-schedule must be constant or linear, not 'cosine'$"):
        TrainConfig(lr_schedule="cosine")


def test_the_new_field_leaves_earlier_runs_parameters_unchanged():
    """At the value that behaves as before it existed the field is not in the parameters, so a run recorded
    before it keeps its fingerprint; a run recorded without it reads back as constant."""
    d = TrainConfig(lr_schedule="constant", refill=False, vectors="raw").to_dict()
    assert "lr_schedule" not in d
    assert set(d) == {f.name for f in fields(TrainConfig)} - set(ADDED_FIELDS)
    linear = TrainConfig().to_dict()  # the default since the refilled rows' trials
    assert linear["lr_schedule"] == "linear"
    assert TrainConfig.from_dict(linear).lr_schedule == "linear"
    assert TrainConfig.from_dict(d).lr_schedule == "constant"


def test_resumed_half_way_the_first_updates_take_half_the_rate(tmp_path, monkeypatch):
    from kgtool.train import local_pool
    from kgtool.train.runs import train

    store = ArtifactStore(tmp_path / "out")
    train(store, _cfg(), inputs=tw.tiny_inputs(), progress=False)
    seen: list[float] = []
    real = local_pool.LocalWorkers.set_lr
    monkeypatch.setattr(local_pool.LocalWorkers, "set_lr", lambda self, lr: (seen.append(lr), real(self, lr)))
    again = train(store, TrainConfig(), resume="mjolnir-o", inputs=tw.tiny_inputs(), progress=False,
                  overrides={"episodes": 32, "lr_schedule": "linear"})
    assert again.status == "finished" and again.episodes == 32
    assert seen[0] == pytest.approx(5e-4)  # 16 of 32 episodes spent: half of --lr 1e-3
    assert all(a >= b for a, b in zip(seen, seen[1:])) and seen[-1] >= 0.0
    assert json.loads((again.artifact.path / "config.json").read_text())["lr_schedule"] == "linear"


@pytest.mark.parametrize("scale, changes", [(0.0, False), (1.0, True)])
def test_workers_update_with_the_scheduled_rate(tmp_path, monkeypatch, scale, changes):
    """At a scheduled rate of zero the workers' Adam steps leave every weight as it was."""
    from kgtool.train import loop
    from kgtool.train.runs import train

    monkeypatch.setattr(loop, "lr_scale", lambda schedule, progress: scale)
    store = ArtifactStore(tmp_path / "out")
    res = train(store, _cfg(lr_schedule="linear"), inputs=tw.tiny_inputs(), progress=False)
    ckpts = list_checkpoints(res.artifact.path / "checkpoints")
    assert [ep for ep, _ in ckpts][0] == 0 and ckpts[-1][0] == 16
    first, last = (load_checkpoint(ckpts[i][1])["model_state"] for i in (0, -1))
    same = all(torch.equal(first[k], last[k]) for k in first)
    assert same is not changes


def test_cli_option(tmp_path):
    from kgtool.cli import app

    res = CliRunner().invoke(app, ["train", "--lr-schedule", "step", "--episodes", "8", "--out", str(tmp_path)])
    assert res.exit_code == 2
    assert res.output.strip().splitlines()[-1] == "error: --lr-schedule must be constant or linear, not 'step'"
    assert not (tmp_path / "runs").exists()


def test_ray_parameter_server_takes_the_scheduled_rate():
    """The Ray backend's parameter server (a plain class; Ray is not needed to call it) applies set_lr."""
    import numpy as np

    from kgtool.agents.registry import make_model
    from kgtool.train.ray_actors import ParameterServer

    inputs = tw.tiny_inputs().model_inputs(False, 16, None, "probs")
    ps = ParameterServer("mjolnir-o", inputs, make_model("mjolnir-o", **inputs).state_dict(), None, 1e-3, True, 2)
    before = {k: v.clone() for k, v in ps.model.state_dict().items()}
    grads = [np.ones(tuple(p.shape), dtype=np.float32) for p in ps.params]
    ps.set_lr(0.0)
    ps.apply_gradients(grads, ps.version)
    assert all(torch.equal(before[k], v) for k, v in ps.model.state_dict().items())
    ps.set_lr(1e-3)
    ps.apply_gradients(grads, ps.version)
    assert ps.optimizer.param_groups[0]["lr"] == 1e-3
    assert not all(torch.equal(before[k], v) for k, v in ps.model.state_dict().items())
