"""`kgtool train --resume`: every option given either applies (the fields changeable mid-run) or is refused in
one line naming it; none is dropped."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from typer.testing import CliRunner

import _train_world as tw
from kgtool.artifacts import ArtifactStore
from kgtool.cli import app
from kgtool.errors import KgtoolError
from kgtool.train.a3c import SharedAdam
from kgtool.train.checkpoints import list_checkpoints, load_checkpoint
from kgtool.train.config import RESUME_CHANGEABLE, TrainConfig, option_flag, refuse_fixed_on_resume

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[2]
CHANGEABLE_FLAGS = ("--episodes, --minutes, --workers, --envs-per-worker, --lr, --lr-schedule, --val-episodes, "
                    "--train-sr-episodes, --checkpoint-every, "
                    "--checkpoint-minutes, --start-method")


def test_changeable_fields_and_their_flags():
    assert RESUME_CHANGEABLE == {"episodes", "minutes", "workers", "envs_per_worker", "lr", "lr_schedule",
                                 "checkpoint_every", "checkpoint_minutes", "val_episodes_per_room",
                                 "train_sr_episodes_per_room", "start_method"}
    assert option_flag("val_episodes_per_room") == "--val-episodes"
    assert option_flag("partial_reward") == "--no-partial-reward"
    assert option_flag("checkpoint_every") == "--checkpoint-every"


def test_refusal_names_every_fixed_option_in_one_line():
    refuse_fixed_on_resume("r", {"lr": 1e-3, "episodes": 5, "seed": None})  # changeable or not given: fine
    with pytest.raises(KgtoolError) as info:
        refuse_fixed_on_resume("r", {"model": "baseline", "lr": 1e-3, "rooms": ("kitchen",), "seed": 3,
                                     "partial_reward": False}, features="builtin", force=True)
    assert str(info.value) == (
        "r: --model, --seed, --no-partial-reward, --rooms, --features, --force cannot be given with --resume "
        "(a resumed run keeps its own); changeable on resume: " + CHANGEABLE_FLAGS)


def test_shared_adam_load_keeps_its_own_learning_rate():
    p = torch.nn.Parameter(torch.ones(2))
    old = SharedAdam([p], lr=1e-4)
    p.grad = torch.tensor([1.0, -1.0])
    old.step()
    new = SharedAdam([p], lr=5e-3)
    new.load_state_dict(old.state_dict())
    assert new.param_groups[0]["lr"] == 5e-3
    assert new.state_dict()["state"][0]["step"].item() == 1.0  # the moments did come from the checkpoint
    torch.testing.assert_close(new.state[p]["exp_avg"], torch.tensor([0.1, -0.1]))


def _cfg(**kw):
    # whole batches: their episodes are reported a batch at a time, so the checkpoints fall where counted below
    base = dict(model="mjolnir-o", episodes=16, workers=1, hidden_size=16, envs_per_worker=8, checkpoint_every=8,
                val_episodes_per_room=2, val_max_steps=10, lr=1e-3, keep_checkpoints=9, refill=False)
    base.update(kw)
    return TrainConfig(**base)


def test_resume_applies_learning_rate_and_budgets(tmp_path):
    from kgtool.train.runs import train

    store = ArtifactStore(tmp_path / "out")
    first = train(store, _cfg(), inputs=tw.tiny_inputs(), progress=False)
    assert first.episodes == 16
    again = train(store, TrainConfig(), resume="mjolnir-o", inputs=tw.tiny_inputs(), progress=False,
                  overrides={"episodes": 24, "lr": 5e-3, "val_episodes_per_room": 1, "checkpoint_every": 4,
                            "envs_per_worker": 2})
    assert again.status == "finished" and again.episodes == 24 and again.artifact.version == 2
    config = json.loads((again.artifact.path / "config.json").read_text())
    assert (config["lr"], config["episodes"], config["val_episodes_per_room"], config["checkpoint_every"]) == \
        (5e-3, 24, 1, 4)
    assert config["hidden_size"] == 16 and config["seed"] == 0  # the rest is the run's own
    assert again.artifact.manifest["params"]["lr"] == 5e-3
    # the cost goes on from the first version's: wall and CPU seconds of both sessions
    m1, m2 = first.artifact.manifest, again.artifact.manifest
    assert m2["wall_s"] > m1["wall_s"] > 0 and m2["cpu_s"] > m1["cpu_s"] > 0
    v2 = list(csv.DictReader((again.artifact.path / "validation.csv").read_text().splitlines()))
    assert float(v2[-1]["cpu_s"]) > m1["cpu_s"]  # the validation curve's CPU axis too
    found = [e for e, _ in list_checkpoints(again.artifact.path / "checkpoints")]
    assert found == [8, 16, 20, 24]  # every 4 episodes after the resume (episodes now finish 2 at a time)
    last = load_checkpoint(dict(list_checkpoints(again.artifact.path / "checkpoints"))[24])
    assert last["optimizer_state"]["param_groups"][0]["lr"] == 5e-3
    # the first version is untouched
    assert json.loads((first.artifact.path / "config.json").read_text())["lr"] == 1e-3
    # a fixed field given through the API is refused before anything is written
    with pytest.raises(KgtoolError, match=r"^mjolnir-o: --hidden-size cannot be given with --resume"):
        train(store, TrainConfig(), resume="mjolnir-o", inputs=tw.tiny_inputs(), progress=False,
              overrides={"episodes": 32, "hidden_size": 8})
    assert not (store.root / "runs" / "mjolnir-o" / ".inprogress").exists()


def test_cli_forwards_every_changeable_option(tmp_path, monkeypatch):
    import kgtool.train.runs as runs

    seen = {}

    def fake_train(store, cfg, **kw):
        seen.update(kw)
        return SimpleNamespace(reused=True)

    monkeypatch.setattr(runs, "train", fake_train)
    res = CliRunner().invoke(app, [
        "train", "--resume", "r", "--lr", "5e-4", "--episodes", "10", "--minutes", "2.5", "--workers", "3",
        "--envs-per-worker", "4", "--checkpoint-every", "7", "--checkpoint-minutes", "1.5", "--val-episodes", "3",
        "--train-sr-episodes", "5", "--start-method", "spawn", "--quiet", "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    assert seen["resume"] == "r" and seen["progress"] is False and seen["force"] is False
    assert seen["overrides"] == {"lr": 5e-4, "episodes": 10, "minutes": 2.5, "workers": 3, "envs_per_worker": 4,
                                 "checkpoint_every": 7, "checkpoint_minutes": 1.5, "val_episodes_per_room": 3,
                                 "train_sr_episodes_per_room": 5, "start_method": "spawn"}


def test_cli_refuses_fixed_options_in_one_line(tmp_path):
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["train", "--resume", "mjolnir-o", "--lr", "1e-3", "--model", "baseline",
                                   "--rooms", "kitchen", "--features", "builtin", "--no-partial-reward",
                                   "--out", str(out)])
    assert res.exit_code == 2
    assert res.output == ("error: mjolnir-o: --model, --no-partial-reward, --rooms, --features cannot be given with "
                          "--resume (a resumed run keeps its own); changeable on resume: " + CHANGEABLE_FLAGS + "\n")
    assert not out.exists()


def test_cli_subprocess_refuses_seed_on_resume(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "kgtool", "train", "--resume", "x", "--seed", "4",
                           "--out", str(tmp_path / "out")], cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.startswith("error: x: --seed cannot be given with --resume") and proc.stderr.count("\n") == 1
