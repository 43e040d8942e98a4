"""Honest ends of training (kgtool.train.guards): Random's exact SR on the validation episodes and the warning of
a run not above it; NaN weights stop the run before any checkpoint holds them."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

import _train_world as tw
import kgtool.train.runs as runs_mod
from kgtool.cli import app
from kgtool.train.checkpoints import list_checkpoints, load_checkpoint
from kgtool.train.config import TrainConfig
from kgtool.train.envs import EpisodeSpec
from kgtool.train.guards import first_nonfinite, not_above_random, random_success_rate
from kgtool.train.loop import TrainingRun

torch.set_num_threads(1)


def test_random_success_rate_by_hand():
    """Two states; MoveAhead (action 0) leads from 0 to 1, where the target is seen; every other action stays.
    p_1 = (0, 1/6); p_2(0) = p_1(1)/6 = 1/36. Episodes (start 0, 2 steps) and (start 1, 1 step): (1/36 + 1/6) / 2."""
    trans = np.array([[1, 0, 0, 0, 0, 0], [1, 1, 1, 1, 1, 1]])
    world = SimpleNamespace(transitions=trans, goal={3: np.array([False, True])})
    eps = [EpisodeSpec(0, 3, 0, 2), EpisodeSpec(0, 3, 1, 1)]
    assert random_success_rate([world], eps) == pytest.approx((1 / 36 + 1 / 6) / 2, abs=1e-12)
    assert random_success_rate([world], [EpisodeSpec(0, 3, 0, 1)]) == 0.0
    assert random_success_rate([world], []) is None


def test_random_success_rate_matches_random_episodes_in_the_env():
    """The exact rate against 1,200 sampled episodes of the Random agent in the batched environment."""
    from kgtool.agents.base import RandomAgent
    from kgtool.agents.observation import cosine_matrix
    from kgtool.rewards.shaping import RewardConfig
    from kgtool.train.envs import BatchedEnv
    from kgtool.train.validation import draw_validation_episodes, evaluate_policy

    inp = tw.tiny_inputs()
    eps = draw_validation_episodes(inp.val_worlds, ["kitchen"], 1200, 5, 12)
    exact = random_success_rate(inp.val_worlds, eps)
    env = BatchedEnv(inp.val_worlds, cosine_matrix(inp.word_vectors), RewardConfig(), inp.prob_tables)
    sampled = evaluate_policy(RandomAgent(), env, eps, seed=1, batch=400)["sr"]
    assert 0.05 < exact < 0.5
    assert abs(sampled - exact) < 3 * math.sqrt(0.25 / len(eps))  # three standard errors at most


def test_not_above_random_warning():
    best = {"checkpoint": "checkpoint-ep000000100.pt", "sr": 0.1, "val_episodes": 40}
    assert not_above_random(best, 0.1) == (
        "warning: the best validation SR, 10.0% (checkpoint-ep000000100.pt), is not above Random's 10.0% on the "
        "same 40 validation episodes: the policy did not learn to find targets (a smaller --lr or more episodes may)")
    assert not_above_random(best, 0.0999) is None and not_above_random(None, 0.1) is None
    assert not_above_random(best, None) is None


@pytest.mark.slow
def test_a_run_not_above_random_ends_with_a_warning_and_its_manifest_says_so(tmp_path, monkeypatch):
    out = tmp_path / "out"
    store = tw.tiny_store(out)
    args = ["train", "--name", "weak", "--episodes", "16", "--workers", "1", "--envs-per-worker", "8",
            "--val-episodes", "5", "--checkpoint-every", "8", "--out", str(out), "--quiet"]
    seen = {}
    real = runs_mod.random_success_rate

    def exact(worlds, episodes):
        seen["sr"] = real(worlds, episodes)
        return seen["sr"]

    monkeypatch.setattr(runs_mod, "random_success_rate", exact)
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    m = store.resolve("weak", "runs").manifest
    assert m["random_val_sr"] == round(seen["sr"], 6) and m["better_than_random"] == (m["best"]["sr"] > seen["sr"])
    # Random made as good as a perfect agent: no checkpoint is above it
    monkeypatch.setattr(runs_mod, "random_success_rate", lambda worlds, episodes: 1.0)
    res = CliRunner().invoke(app, [*args, "--force"])
    assert res.exit_code == 0, res.output
    m = store.versions("runs", "weak")[-1].manifest
    assert m["random_val_sr"] == 1.0 and m["better_than_random"] is False
    warnings = [line for line in res.output.splitlines()
                if line.startswith("warning: ") and not line.startswith("warning: graph stage ")]  # tested elsewhere
    assert warnings == [not_above_random(m["best"], 1.0)]
    monkeypatch.setattr(runs_mod, "random_success_rate", real)
    no_val = CliRunner().invoke(app, [*args, "--force", "--val-episodes", "0", "--name", "noval"])
    assert no_val.exit_code == 0 and "warning" not in no_val.output
    m = store.resolve("noval", "runs").manifest
    assert m["random_val_sr"] is None and m["better_than_random"] is None


@pytest.mark.slow
def test_nan_weights_stop_the_run_and_no_checkpoint_holds_them(tmp_path, monkeypatch):
    """A NaN injected into the weights just before the checkpoint at 16 episodes: the run stops in one line naming
    the episode; checkpoint 8 stays the latest; --resume continues from it."""
    out = tmp_path / "out"
    store = tw.tiny_store(out)
    real = TrainingRun.checkpoint
    hit = {}

    def poisoned(self, validate=True):
        if self.episodes >= 16 and not hit:
            name = next(k for k, v in self.model.state_dict().items() if v.is_floating_point())
            t = self.model.state_dict()[name]
            with torch.no_grad():
                t[(0,) * t.dim()] = float("nan")  # in place: the shared weights the workers read
            hit["name"] = name
        return real(self, validate)

    monkeypatch.setattr(TrainingRun, "checkpoint", poisoned)
    # whole batches (--no-refill): episodes are counted 8 at a time, so the checkpoints fall at 8, 16, ...
    res = CliRunner().invoke(app, ["train", "--name", "nan", "--episodes", "48", "--workers", "1", "--envs-per-worker",
                                   "8", "--no-refill", "--val-episodes", "2", "--checkpoint-every", "8", "--out",
                                   str(out), "--quiet"])
    assert res.exit_code == 2, res.output
    assert res.output.splitlines() == [
        f"error: training diverged: weight {hit['name']} is not finite (NaN or infinity) at episode 16; the run "
        "stopped and its latest checkpoint stays checkpoint-ep000000008.pt, the last finite one; try a smaller --lr, "
        "then `kgtool train --resume nan` continues from it"]
    folder = out / "runs" / "nan" / ".inprogress"
    assert json.loads((folder / "state.json").read_text())["status"] == "diverged"
    found = list_checkpoints(folder / "checkpoints")
    assert [e for e, _ in found] == [0, 8]
    for _, path in found:
        data = load_checkpoint(path)
        model = SimpleNamespace(state_dict=lambda d=data: d["model_state"])
        opt = SimpleNamespace(state_dict=lambda d=data: d["optimizer_state"])
        assert first_nonfinite(model, opt) is None, path
    monkeypatch.setattr(TrainingRun, "checkpoint", real)
    r = runs_mod.train(store, TrainConfig(), resume="nan", progress=False)
    assert r.status == "finished" and r.episodes == 48
    assert [s["start_episode"] for s in r.artifact.manifest["sessions"]] == [0, 8]
    assert r.artifact.ref == "runs/nan/v1"


def test_clip_finite_gradient_by_hand():
    """Clipping as clip_grad_norm_ does (norm 5 -> 1: a factor 1 / (5 + 1e-6)); a non-finite gradient is named,
    with the loss, and left as it was (the caller skips the update)."""
    from kgtool.train.guards import clip_finite_gradient

    a, b = torch.nn.Parameter(torch.zeros(2)), torch.nn.Parameter(torch.zeros(1))
    a.grad, b.grad = torch.tensor([3.0, 4.0]), torch.tensor([0.0])
    assert clip_finite_gradient([("a", a), ("b", b)], 1.0, torch.tensor(2.0)) is None
    assert a.grad.tolist() == pytest.approx([3 / (5 + 1e-6), 4 / (5 + 1e-6)], rel=1e-6) and b.grad.tolist() == [0.0]
    a.grad = torch.tensor([0.3, 0.4])
    assert clip_finite_gradient([("a", a), ("b", b)], 1.0, torch.tensor(2.0)) is None
    assert a.grad.tolist() == pytest.approx([0.3, 0.4], rel=1e-7)  # under the limit: unchanged
    a.grad, b.grad = torch.tensor([math.inf, 1.0]), torch.tensor([math.nan])
    assert clip_finite_gradient([("a", a), ("b", b)], 1.0, torch.tensor(2.0)) == \
        "non-finite gradient in a (inf), b (NaN) (loss 2)"
    assert a.grad[1].item() == 1.0 and math.isinf(a.grad[0].item())


def _poison_gradients(monkeypatch, first: int | None):
    """Workers (forked) put a NaN into their first gradient before clipping: in the first ``first`` updates of each
    worker, or in every update (None)."""
    import kgtool.train.a3c as a3c

    real = a3c.clip_finite_gradient
    calls = {"n": 0}

    def poisoned(named, max_norm, loss):
        calls["n"] += 1
        if first is None or calls["n"] <= first:
            grad = next(p.grad for _, p in named if p.grad is not None)
            grad.view(-1)[0] = math.nan
        return real(named, max_norm, loss)

    monkeypatch.setattr(a3c, "clip_finite_gradient", poisoned)


def test_updates_with_a_non_finite_gradient_are_skipped_counted_and_never_applied(tmp_path, monkeypatch):
    store = tw.tiny_store(tmp_path / "out")
    _poison_gradients(monkeypatch, first=3)
    r = runs_mod.train(store, TrainConfig(model="mjolnir-o", episodes=48, workers=1, hidden_size=16, envs_per_worker=8,
                                          checkpoint_every=24, val_episodes_per_room=2, val_max_steps=6),
                       progress=False)
    assert r.status == "finished" and r.episodes == 48
    assert r.artifact.manifest["skipped_updates"] == 3
    data = load_checkpoint(max(list_checkpoints(r.artifact.path / "checkpoints"))[1])
    assert first_nonfinite(SimpleNamespace(state_dict=lambda: data["model_state"]),
                           SimpleNamespace(state_dict=lambda: data["optimizer_state"])) is None


def test_a_worker_whose_gradients_stay_non_finite_stops_the_run_in_one_line(tmp_path, monkeypatch):
    from kgtool.train.guards import SKIPS_IN_A_ROW

    out = tmp_path / "out"
    tw.tiny_store(out)
    _poison_gradients(monkeypatch, first=None)
    res = CliRunner().invoke(app, ["train", "--name", "nan", "--episodes", "400", "--workers", "1", "--envs-per-worker",
                                   "8", "--val-episodes", "2", "--out", str(out), "--quiet"])
    assert res.exit_code == 2, res.output
    [line] = res.output.splitlines()
    assert line.startswith(f"error: training diverged: {SKIPS_IN_A_ROW} updates in a row had a non-finite gradient "
                           "in ") and line.endswith("; the run stopped with a last finite checkpoint; try a smaller "
                                                    "--lr, then `kgtool train --resume nan` continues from it"), line
    folder = out / "runs" / "nan" / ".inprogress"
    state = json.loads((folder / "state.json").read_text())
    assert state["status"] == "diverged" and state["skipped_updates"] == SKIPS_IN_A_ROW
    for _, path in list_checkpoints(folder / "checkpoints"):
        data = load_checkpoint(path)
        assert first_nonfinite(SimpleNamespace(state_dict=lambda d=data: d["model_state"]),
                               SimpleNamespace(state_dict=lambda d=data: d["optimizer_state"])) is None, path


def test_a_racy_false_from_isfinite_is_checked_again_on_a_copy(monkeypatch):
    """isfinite of a tensor another process writes can say False of finite values (benchmarks/racy_isfinite.py);
    the guard then looks at a copy: finite values pass, a real NaN is still found."""
    from kgtool.train.guards import is_finite

    real = torch.isfinite
    first = {"live": True}

    def racy(t):  # the first look at each tensor misreads, as a read during a write may
        if first["live"]:
            first["live"] = False
            return torch.zeros_like(t, dtype=torch.bool)
        return real(t)

    monkeypatch.setattr(torch, "isfinite", racy)
    assert is_finite(torch.ones(3))
    first["live"] = True
    assert not is_finite(torch.tensor([1.0, math.nan]))
    model = SimpleNamespace(state_dict=lambda: {"w": torch.ones(2)})
    first["live"] = True
    assert first_nonfinite(model) is None
