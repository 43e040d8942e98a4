"""The batched learning pass: the LSTM over a rollout and MJOLNIR-o's forward_sequence equal the step loop."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import _train_world as tw
from kgtool.agents.base import ObsBatch
from kgtool.agents.lstm_sequence import lstm_sequence
from kgtool.agents.mjolnir import MjolnirO
from kgtool.agents.observation import cosine_matrix
from kgtool.errors import KgtoolError
from kgtool.rewards.shaping import RewardConfig
from kgtool.train.a3c import LossConfig, run_batch
from kgtool.train.envs import BatchedEnv, TaskSampler

torch.set_num_threads(1)


def test_lstm_sequence_equals_a_loop_over_lstmcell_values_and_gradients():
    torch.manual_seed(0)
    T, B, D, H = 5, 3, 7, 4
    cell = torch.nn.LSTMCell(D, H).double()
    x = torch.randn(T, B, D, dtype=torch.double, requires_grad=True)
    h0 = torch.randn(B, H, dtype=torch.double, requires_grad=True)
    c0 = torch.randn(B, H, dtype=torch.double, requires_grad=True)
    w_out = torch.randn(T, B, H, dtype=torch.double)
    w_c = torch.randn(B, H, dtype=torch.double)
    params = [x, h0, c0, *cell.parameters()]

    def loop():
        h, c, hs = h0, c0, []
        for t in range(T):
            h, c = cell(x[t], (h, c))
            hs.append(h)
        return torch.stack(hs), c

    def ours():
        return lstm_sequence(x @ cell.weight_ih.t() + cell.bias_ih + cell.bias_hh, h0, c0, cell.weight_hh)

    results = []
    for f in (loop, ours):
        hs, c = f()
        grads = torch.autograd.grad((hs * w_out).sum() + (c * w_c).sum(), params)
        results.append((hs.detach(), c.detach(), grads))
    (h_ref, c_ref, g_ref), (h_new, c_new, g_new) = results
    assert torch.allclose(h_ref, h_new, atol=1e-12) and torch.allclose(c_ref, c_new, atol=1e-12)
    for a, b in zip(g_ref, g_new):
        assert torch.allclose(a, b, atol=1e-12)


def _model(prev_action: str = "index", dropout: float = 0.0, seed: int = 0) -> MjolnirO:
    torch.manual_seed(seed)
    return MjolnirO(tw.adjacency(), tw.word_vectors(), hidden_size=16, dropout=dropout, prev_action=prev_action)


def _env_and_episodes(n: int, seed: int = 3):
    inp = tw.tiny_inputs()
    env = BatchedEnv(inp.train_worlds, cosine_matrix(inp.word_vectors), RewardConfig(), inp.prob_tables)
    sampler = TaskSampler(inp.train_worlds, ["kitchen"], 12, np.random.default_rng(seed))
    return env, sampler.sample_many(n)


def _gradient(model, sequence: bool, rollout_steps: int = 50, n: int = 5):
    env, episodes = _env_and_episodes(n)
    grads: list[list[torch.Tensor]] = []

    def update(loss):
        model.zero_grad(set_to_none=True)
        loss.backward()
        grads.append([p.grad.clone() if p.grad is not None else torch.zeros_like(p) for p in model.parameters()])

    model.train()
    records, steps = run_batch(model, env, episodes, generator=torch.Generator().manual_seed(7), update=update,
                               rollout_steps=rollout_steps, loss_cfg=LossConfig(), sequence=sequence)
    return records, steps, grads


@pytest.mark.parametrize("rollout_steps", [50, 4])
@pytest.mark.parametrize("prev_action", ["index", "probs"])
def test_sequence_learning_gives_the_step_loops_gradient(rollout_steps, prev_action):
    """Without dropout both paths take the same actions; every update's gradient is the same."""
    rec_a, steps_a, g_a = _gradient(_model(prev_action), sequence=False, rollout_steps=rollout_steps)
    rec_b, steps_b, g_b = _gradient(_model(prev_action), sequence=True, rollout_steps=rollout_steps)
    assert steps_a == steps_b and rec_a == rec_b
    assert len(g_a) == len(g_b) >= (2 if rollout_steps == 4 else 1)
    for upd_a, upd_b in zip(g_a, g_b):
        for a, b in zip(upd_a, upd_b):
            assert torch.allclose(a, b, atol=2e-5, rtol=1e-4), (a - b).abs().max()
    assert any(bool(g.abs().sum() > 0) for g in g_b[0])


def test_forward_sequence_reuses_the_acting_passes_dropout_masks():
    model = _model(dropout=0.5)
    model.train()
    v, k, steps = len(tw.TYPES), 3, 4
    gen = torch.Generator().manual_seed(1)
    obs = []
    state = model.initial_state(k)
    logits_step, values_step = [], []
    for t in range(steps):
        ctx = torch.rand(k, v, 5, generator=gen)
        mask = (torch.rand(k, model.lstm_input_size, generator=gen) >= 0.5).float() * 2.0
        o = ObsBatch(ctx, torch.tensor([1, 3, 5]), torch.tensor([6, t % 6, 2]), dropout_mask=mask)
        logits, value, state = model(o, state)
        logits_step.append(logits)
        values_step.append(value.squeeze(1))
        obs.append(o)
    cat = ObsBatch(torch.cat([o.context for o in obs]), torch.cat([o.target for o in obs]),
                   torch.cat([o.prev_action for o in obs]), dropout_mask=torch.cat([o.dropout_mask for o in obs]))
    valid = torch.ones(steps, k, dtype=torch.bool)
    logits_seq, values_seq = model.forward_sequence(cat, valid, model.initial_state(k))
    assert torch.allclose(torch.cat(logits_step), logits_seq, atol=1e-5)
    assert torch.allclose(torch.cat(values_step), values_seq, atol=1e-5)
    # a different mask gives a different result: the masks are really applied
    cat.dropout_mask = torch.ones_like(cat.dropout_mask)
    other, _ = model.forward_sequence(cat, valid, model.initial_state(k))
    assert not torch.allclose(other, logits_seq, atol=1e-3)


def test_release_variant_embeds_the_previous_probabilities():
    model = _model("probs")
    model.eval()
    assert isinstance(model.embed_action, torch.nn.Linear) and model.embed_action.weight.shape == (10, 6)
    state = model.initial_state(2)
    assert len(state) == 3 and torch.equal(state[2], torch.zeros(2, 6))
    ctx = torch.zeros(2, len(tw.TYPES), 5)
    logits, _, new = model(ObsBatch(ctx, torch.tensor([1, 1]), torch.tensor([6, 6])), state)
    assert torch.allclose(new[2], torch.softmax(logits, 1))
    with pytest.raises(KgtoolError, match="prev_action"):
        MjolnirO(tw.adjacency(), tw.word_vectors(), prev_action="onehot")
