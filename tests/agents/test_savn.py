"""SAVN: the learned loss, the inner SGD step against an explicit functional SGD step, the meta-gradient, the
test-time adaptation, and `kgtool train --model savn` + `kgtool eval` with both stopping rules."""

from __future__ import annotations

import math

import pytest
import torch
from torch.func import functional_call

import _train_world as tw
from _vision_fakes import build_tiny_features
from kgtool.agents.base import ObsBatch
from kgtool.agents.savn import D0, DELTAS, LearnedLoss, SavnModel

torch.set_num_threads(1)


def test_learned_loss_hand_computed():
    """Channel 0 passed through both causal convolutions and both leaky ReLUs: [3, -4, 0] -> [3, -0.04, 0] ->
    [3, -0.0004, 0], whose L2 norm is sqrt(9 + 0.0004^2)."""
    net = LearnedLoss(k=2)
    with torch.no_grad():
        for p in net.parameters():
            p.zero_()
        net.ll_conv1.weight[0, 0, 1] = 1.0  # out[t] = x[channel 0, t] (kernel tap on the current position)
        net.ll_conv2.weight[0, 0, 1] = 1.0
    rows = torch.tensor([[[3.0, -4.0, 0.0], [5.0, 5.0, 5.0]]])  # (B=1, k=2, width 3)
    out = net(rows)
    assert out.shape == (1,)
    assert math.isclose(float(out[0].detach()), math.sqrt(9.0 + 0.0004**2 + 1e-12), rel_tol=1e-7)


def _obs(feats, targets=(0, 1)):
    b = feats.shape[0]
    return ObsBatch(torch.zeros(b, 5, 5), torch.tensor(targets[:b]), torch.zeros(b, dtype=torch.long), feats)


def _model(**kw):
    torch.manual_seed(0)
    base = dict(dropout=0.0, hidden_size=8, k=3, gradient_limit=2, inner_lr=0.5)
    base.update(kw)
    return SavnModel(torch.randn(5, 4), **base)


ADAPTED = ("conv1.weight", "conv1.bias", "embed_glove.weight", "embed_glove.bias", "embed_action.weight",
           "embed_action.bias", "pointwise.weight", "pointwise.bias", "lstm.weight_ih", "lstm.weight_hh",
           "lstm.bias_ih", "lstm.bias_hh", "actor.weight", "actor.bias")


def _reference_next_logits(model, feats_seq, row):
    """SAVN's own procedure for one episode (row): k steps with theta, the learned loss of their (h, pi)
    rows, theta' = theta - lr * grad (every parameter but the loss network's), then the next step with
    theta' through torch.func.functional_call."""
    theta = {k: v.detach().clone().requires_grad_(True) for k, v in model.named_parameters()}
    h = c = torch.zeros(1, model.hidden_size)
    p = torch.zeros(1, 6)
    rows = []
    for t in range(model.k):
        logits, _, h, c, _ = _functional_step(model, theta, feats_seq[t][row:row + 1], row, p, h, c)
        p = torch.softmax(logits, 1)
        rows.append(torch.cat([h, p], 1))
    loss = functional_call(model.loss_net, {k[len("loss_net."):]: v for k, v in theta.items()
                                            if k.startswith("loss_net.")}, (torch.stack(rows, 1),)).sum()
    names = [k for k in theta if k in ADAPTED]
    grads = torch.autograd.grad(loss, [theta[k] for k in names])
    adapted = dict(theta)
    for k, g in zip(names, grads):
        adapted[k] = theta[k] - model.inner_lr * g
    logits, _, _, _, _ = _functional_step(model, adapted, feats_seq[model.k][row:row + 1], row, p, h, c)
    return logits.detach()


def _functional_step(model, params, feat, row, p, h, c):
    """The model's plain step (no deltas) with the given parameters substituted."""
    def step(feat, wv, p, h, c):
        return model._step(feat, wv, p, h, c, torch.ones(feat.shape[0], 2, 64, 49), None)

    class _Wrap(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.m = model

        def forward(self, *a):
            return step(*a)

    return functional_call(_Wrap(), {f"m.{k}": v for k, v in params.items()},
                           (feat, model.word_vectors[[row]], p, h, c))


def test_inner_update_is_savns_sgd_step_per_episode():
    """After k steps every row's weights are adapted with its own gradient: the next step's logits equal an
    explicit SGD step on the parameters (torch.func.functional_call) for each row separately; without the
    adaptation (gradient_limit 0) they differ."""
    model = _model().eval()
    g = torch.Generator().manual_seed(1)
    feats = [torch.randn(2, 512, 7, 7, generator=g) for _ in range(model.k + 1)]
    state = None
    with torch.no_grad():
        for t in range(model.k + 1):
            logits, _, state = model(_obs(feats[t]), state)
    deltas = dict(zip(DELTAS, state[D0:]))
    assert deltas["conv_w"].abs().sum() > 0 and deltas["lstm_u"][:, :model.k].abs().sum() > 0
    assert deltas["lstm_u"][:, model.k:].abs().sum() == 0  # the second window's slots are still empty
    assert not torch.allclose(deltas["conv_w"][0], deltas["conv_w"][1])  # each episode its own step
    for row in range(2):
        ref = _reference_next_logits(model, feats, row)
        assert torch.allclose(logits[row:row + 1], ref, atol=1e-5), (logits[row], ref)
    frozen = _model(gradient_limit=0).eval()
    frozen.load_state_dict(model.state_dict())
    state = None
    with torch.no_grad():
        for t in range(model.k + 1):
            plain, _, state = frozen(_obs(feats[t]), state)
    assert (plain - logits).abs().max() > 1e-4


def test_meta_gradient_reaches_the_loss_network_and_adaptation_stops_at_the_limit():
    """Training mode: the A3C-like objective over an episode differentiates through the inner steps, so the
    loss network (used only inside them) gets a non-zero gradient; after gradient_limit windows the deltas
    stop changing."""
    model = _model(dropout=0.25).train()
    g = torch.Generator().manual_seed(2)
    state = None
    total = 0.0
    snapshots = []
    for _t in range(3 * model.k):
        logits, value, state = model(_obs(torch.randn(2, 512, 7, 7, generator=g)), state)
        total = total + torch.log_softmax(logits, 1)[:, 0].sum() + value.sum()
        snapshots.append([d.detach().clone() for d in state[D0:]])
    total.backward()
    ll = [p.grad for p in model.loss_net.parameters()]
    assert all(p is not None for p in ll) and sum(float(p.abs().sum()) for p in ll) > 0
    # windows end after steps k and 2k (gradient_limit 2): nothing changes after that
    last_update = 2 * model.k - 1
    assert all(torch.equal(a, b) for a, b in zip(snapshots[last_update], snapshots[-1]))
    assert not all(torch.equal(a, b) for a, b in zip(snapshots[model.k - 1], snapshots[last_update]))


def test_rows_must_start_together():
    model = _model().eval()
    state = list(model.initial_state(2))
    state[3] = torch.tensor([0, 1])
    with pytest.raises(ValueError, match="started their episodes together"), torch.no_grad():
        model(_obs(torch.randn(2, 512, 7, 7)), tuple(state))


def test_cli_train_savn_and_eval_with_both_stopping_rules(tmp_path):
    """`kgtool train --model savn` on the tiny kitchens (features at 32 px), then `kgtool eval` with both
    stopping rules; the bad inputs: no features for the scene set, features of another scene set, a SAVN
    checkpoint given for another run's model: one line each, exit 2, nothing written."""
    import json

    from typer.testing import CliRunner

    from kgtool.cli import app
    from kgtool.scenes.store import write_scene_set

    out = tmp_path / "out"
    store = tw.tiny_store(out)
    runner = CliRunner()
    train = ["train", "--model", "savn", "--episodes", "4", "--workers", "1", "--envs-per-worker", "4",
             "--val-episodes", "0", "--rooms", "kitchen", "--lr", "1e-3", "--out", str(out), "--quiet"]
    res = runner.invoke(app, train)
    assert res.exit_code == 2 and res.output.strip().splitlines() == [
        f"error: no features for scene set 'tiny' under {out}; run `kgtool features build --scenes tiny` first"]
    # features of another scene set (same floorplans and states, other scenes artifact)
    with store.begin("scenes", "other", params={"other": 1}) as work:
        write_scene_set(work, [tw.tiny_scene(1), tw.tiny_scene(2, 0.25), tw.tiny_scene(17, 0.5)])
    other = build_tiny_features(store, tmp_path, scenes="other")
    res = runner.invoke(app, train + ["--scenes", "tiny", "--features", other.ref])
    assert res.exit_code == 2, res.output
    assert res.output.strip().splitlines() == [
        f"error: {other.path}: features of scene set scenes/other/v1, not of scenes/tiny/v1 (build features "
        "for it: kgtool features build --scenes tiny)"]
    assert not (out / "runs" / "savn").exists() or not list((out / "runs" / "savn").glob("v*"))
    build_tiny_features(store, tmp_path)
    res = runner.invoke(app, train + ["--scenes", "tiny"])
    assert res.exit_code == 0, res.output
    run = store.resolve("savn", "runs")
    assert json.loads((run.path / "config.json").read_text())["model"] == "savn"
    res = runner.invoke(app, ["episodes", "--floorplans", "17", "--rooms", "kitchen", "--per-room", "3",
                              "--scenes", "tiny", "--out", str(out)])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["eval", "--run", "savn", "--random", "--stop", "sampled", "--stop", "sampled+env",
                              "--workers", "1", "--bootstrap", "20", "--max-steps", "13", "--out", str(out)])
    assert res.exit_code == 0, res.output
    results = json.loads((store.resolve("default", "eval").path / "results.json").read_text())
    text = json.dumps(results)
    assert "savn" in text and "sampled+env" in text
    # a SAVN checkpoint given for a run of another model
    res = runner.invoke(app, ["train", "--model", "mjolnir-o", "--episodes", "4", "--workers", "1",
                              "--envs-per-worker", "4", "--val-episodes", "0", "--rooms", "kitchen", "--scenes",
                              "tiny", "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    ckpt = sorted((run.path / "checkpoints").glob("*.pt"))[-1]
    res = runner.invoke(app, ["eval", "--run", "mjolnir-o", "--checkpoint", str(ckpt), "--name", "bad",
                              "--out", str(out)])
    assert res.exit_code == 2, res.output
    mo = store.resolve("mjolnir-o", "runs")
    assert res.output.strip().splitlines() == [
        f"error: {ckpt}: a checkpoint of model savn, not of run {mo.ref}'s model mjolnir-o"]
    assert not (out / "eval" / "bad").exists()
