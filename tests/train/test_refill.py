"""Rows that never idle (kgtool.train.refill): the LSTM with resets, the loss across episode ends, per-row
starts of the environment, and the learning pass's gradient against autograd through the acting steps."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.nn import functional as F

import _train_world as tw
from kgtool.agents.lstm_sequence import lstm_sequence
from kgtool.agents.mjolnir import MjolnirO
from kgtool.agents.observation import cosine_matrix
from kgtool.rewards.shaping import RewardConfig
from kgtool.train.config import TrainConfig
from kgtool.train.envs import BatchedEnv, EpisodeSpec, TaskSampler
from kgtool.train.loss import LossConfig, a3c_loss
from kgtool.train.refill import RefillStepper, can_refill, run_episodes
from kgtool.train.rollout import scatter_state, select_state

torch.set_num_threads(1)


def test_lstm_sequence_with_resets_equals_a_loop_that_zeroes_the_state():
    torch.manual_seed(0)
    T, B, D, H = 6, 3, 5, 4
    cell = torch.nn.LSTMCell(D, H).double()
    x = torch.randn(T, B, D, dtype=torch.double, requires_grad=True)
    h0 = torch.randn(B, H, dtype=torch.double, requires_grad=True)
    c0 = torch.randn(B, H, dtype=torch.double, requires_grad=True)
    keep = torch.ones(T, B, dtype=torch.double)
    keep[0, 1] = keep[2, 0] = keep[3, 2] = keep[5, 0] = 0.0  # new episodes start there
    w_out, w_c = torch.randn(T, B, H, dtype=torch.double), torch.randn(B, H, dtype=torch.double)
    params = [x, h0, c0, *cell.parameters()]

    def loop():
        h, c, hs = h0, c0, []
        for t in range(T):
            k = keep[t][:, None]
            h, c = cell(x[t], (h * k, c * k))
            hs.append(h)
        return torch.stack(hs), c

    def ours():
        return lstm_sequence(x @ cell.weight_ih.t() + cell.bias_ih + cell.bias_hh, h0, c0, cell.weight_hh,
                             keep[..., None])

    (h_ref, c_ref), (h_new, c_new) = loop(), ours()
    assert torch.allclose(h_ref, h_new, atol=1e-12) and torch.allclose(c_ref, c_new, atol=1e-12)
    g_ref = torch.autograd.grad((h_ref * w_out).sum() + (c_ref * w_c).sum(), params)
    g_new = torch.autograd.grad((h_new * w_out).sum() + (c_new * w_c).sum(), params)
    for a, b in zip(g_ref, g_new):
        assert torch.allclose(a, b, atol=1e-12)
    assert torch.equal(g_new[1][1], torch.zeros(H, dtype=torch.double))  # row 1 restarted at step 0


def test_loss_restarts_the_return_where_an_episode_ended():
    """One row: episode A at steps 0-1 (ended), episode B at step 2 (running, bootstrapped from V = 4).

    By hand (gamma 0.5, tau 1, no entropy): B: R = 2 + 0.5 * 4 = 4, value loss 0.5 (4 - 3)^2 = 0.5, GAE 1,
    policy 1. A, step 1: R = 0, value loss 0.5 * 4 = 2, delta = -2, policy -2; step 0: R = 1 + 0.5 * 0 = 1,
    value loss 0, delta = 1 + 0.5 * 2 - 1 = 1, GAE = 1 - 1 = 0. Total -1 + 0.5 * 2.5 = 0.25.
    """
    cfg = LossConfig(gamma=0.5, tau=1.0, entropy_coef=0.0, value_loss_coef=0.5)
    col = lambda *v: torch.tensor(v, dtype=torch.float32)[:, None]  # noqa: E731
    valid = torch.ones(3, 1, dtype=torch.bool)
    ended = torch.tensor([[False], [True], [False]])
    total, parts = a3c_loss(col(1, 2, 3), col(-1, -1, -1), col(0, 0, 0), col(1, 0, 2), valid, torch.tensor([4.0]),
                            cfg, ended=ended)
    assert total.item() == pytest.approx(0.25)
    assert parts["policy_loss"] == pytest.approx(-1.0) and parts["value_loss"] == pytest.approx(2.5)
    # the same as the two episodes' losses apart
    a, _ = a3c_loss(col(1, 2), col(-1, -1), col(0, 0), col(1, 0), valid[:2], torch.tensor([0.0]), cfg)
    b, _ = a3c_loss(col(3), col(-1), col(0), col(2), valid[:1], torch.tensor([4.0]), cfg)
    assert total.item() == pytest.approx(a.item() + b.item())
    # without the end marker the two episodes' returns would mix
    mixed, _ = a3c_loss(col(1, 2, 3), col(-1, -1, -1), col(0, 0, 0), col(1, 0, 2), valid, torch.tensor([4.0]), cfg)
    assert mixed.item() != pytest.approx(0.25)


def _env(rows_worlds=None):
    inp = tw.tiny_inputs()
    return inp, BatchedEnv(inp.train_worlds, cosine_matrix(inp.word_vectors), RewardConfig(), inp.prob_tables)


def test_a_row_started_mid_batch_is_the_same_as_a_fresh_reset():
    inp, env = _env()
    sampler = TaskSampler(inp.train_worlds, ["kitchen"], 12, np.random.default_rng(0))
    first, second, third = sampler.sample_many(3)
    env.reset([first, second])
    env.step(np.array([0, 1]), np.array([0, 1]))
    env.step(np.array([0, 1]), np.array([1, 1]))
    env.start(np.array([0]), [third])
    fresh = BatchedEnv(inp.train_worlds, env.cosine, env.reward, inp.prob_tables)
    fresh.reset([third])
    for name in ("world", "target", "state", "max_steps", "prev", "steps", "active", "success", "total_reward",
                 "seen", "parent_probs", "optimal"):
        assert np.array_equal(getattr(env, name)[0], getattr(fresh, name)[0]), name
    assert env.steps[1] == 2  # the other row goes on
    assert torch.equal(env.observe(np.array([0])).context, fresh.observe(np.array([0])).context)


def _model(seed: int = 0) -> MjolnirO:
    torch.manual_seed(seed)
    return MjolnirO(tw.adjacency(), tw.word_vectors(), hidden_size=16, dropout=0.0, prev_action="probs")


def _episodes(n: int, max_steps: int, seed: int = 3) -> list[EpisodeSpec]:
    inp = tw.tiny_inputs()
    sampler = TaskSampler(inp.train_worlds, ["kitchen"], max_steps, np.random.default_rng(seed))
    return sampler.sample_many(n)


def test_every_episode_given_is_run_once_and_its_steps_counted():
    _, env = _env()
    episodes = _episodes(7, max_steps=4)
    updates = []
    model = _model()
    model.train()
    stepper = RefillStepper(model, env, 3, generator=torch.Generator().manual_seed(1), loss_cfg=LossConfig(),
                            rollout_steps=3, update=lambda loss: updates.append(float(loss.detach())))
    records, steps = run_episodes(stepper, episodes)
    assert len(records) == 7
    assert sorted((r["start"], r["target"]) for r in records) == sorted((e.start, e.target) for e in episodes)
    assert steps == sum(r["length"] for r in records)
    assert all(1 <= r["length"] <= 4 for r in records)
    assert len(updates) >= -(-steps // (3 * 3)) and not stepper.busy
    assert run_episodes(stepper, []) == ([], 0)


def _reference_gradients(model, env, episodes, rows, rollout_steps, seed):
    """Autograd through the acting steps, the same refill order and the same draws as RefillStepper."""
    gen = torch.Generator().manual_seed(seed)
    queue = list(episodes)
    env.open(rows)
    state = model.initial_state(rows)
    grads = []
    cfg = LossConfig()

    def refill(state):
        free = np.flatnonzero(~env.active)
        take, queue[:] = queue[: len(free)], queue[len(free):]
        if take:
            started = free[: len(take)]
            env.start(started, take)
            state = scatter_state(state, torch.from_numpy(started), model.initial_state(len(started)))
        return state

    def full(idx, x):
        return torch.zeros(rows).index_copy(0, idx, x)

    while True:
        state = refill(state)
        if not env.active.any():
            return grads
        cols = {k: [] for k in ("v", "logp", "ent", "r", "valid", "ended")}
        for t in range(rollout_steps):
            if t > 0:
                state = refill(state)
            rows_now = env.active_rows()
            if len(rows_now) == 0:
                break
            idx = torch.from_numpy(rows_now)
            logits, value, new = model(env.observe(rows_now), select_state(state, idx))
            state = scatter_state(state, idx, new)
            with torch.no_grad():
                action = torch.multinomial(F.softmax(logits, dim=1), 1, generator=gen).squeeze(1)
            reward, ended = env.step(rows_now, action.numpy())
            logp_all = F.log_softmax(logits, dim=1)
            cols["v"].append(full(idx, value.squeeze(1)))
            cols["logp"].append(full(idx, logp_all.gather(1, action[:, None]).squeeze(1)))
            cols["ent"].append(full(idx, -(logp_all * logp_all.exp()).sum(1)))
            cols["r"].append(full(idx, torch.from_numpy(reward.astype(np.float32))))
            mask = torch.zeros(rows, dtype=torch.bool)
            mask[idx] = True
            cols["valid"].append(mask)
            e = torch.zeros(rows, dtype=torch.bool)
            e[torch.from_numpy(rows_now[ended])] = True
            cols["ended"].append(e)
        boot = torch.zeros(rows)
        live = env.active_rows()
        if len(live):
            with torch.no_grad():
                _, v, _ = model(env.observe(live), select_state(state, torch.from_numpy(live)))
            boot[torch.from_numpy(live)] = v.squeeze(1)
        stack = {k: torch.stack(v) for k, v in cols.items()}
        loss, _ = a3c_loss(stack["v"], stack["logp"], stack["ent"], stack["r"], stack["valid"], boot, cfg,
                           ended=stack["ended"])
        grads.append(torch.autograd.grad(loss, list(model.parameters()), allow_unused=True))
        state = tuple(s.detach() for s in state)


def test_the_learning_pass_gives_autograds_gradient_across_episode_ends():
    episodes = _episodes(12, max_steps=5)
    rows, rollout_steps = 2, 3  # episodes end and start inside rollouts, and span two of them
    model = _model()
    model.train()
    _, env = _env()
    ref = _reference_gradients(model, env, episodes, rows, rollout_steps, seed=5)
    got = []

    def update(loss):
        model.zero_grad(set_to_none=True)
        loss.backward()
        got.append([p.grad.clone() if p.grad is not None else None for p in model.parameters()])

    _, env2 = _env()
    stepper = RefillStepper(model, env2, rows, generator=torch.Generator().manual_seed(5), loss_cfg=LossConfig(),
                            rollout_steps=rollout_steps, update=update)
    records, _ = run_episodes(stepper, episodes)
    assert len(records) == 12 and len(got) == len(ref) >= 3
    assert any(r["length"] > rollout_steps for r in records)  # an episode spanned two rollouts
    for upd_ref, upd_got in zip(ref, got):
        for a, b in zip(upd_ref, upd_got):
            if a is None:
                assert b is None or torch.count_nonzero(b) == 0
                continue
            assert torch.allclose(a, b, atol=2e-5, rtol=1e-4), (a - b).abs().max()
    assert any(g is not None and bool(g.abs().sum() > 0) for g in got[0])


def test_refill_is_on_by_default_and_off_for_earlier_runs_and_the_paper_preset():
    from kgtool.train.config import preset_config

    assert TrainConfig().refill is True and TrainConfig().envs_per_worker == 16 and TrainConfig().rollout_steps == 10
    assert TrainConfig(model="savn").envs_per_worker == 8  # its own whole-batch loop keeps 8 episodes per batch
    old = TrainConfig(refill=False).to_dict()
    assert "refill" not in old  # an earlier run's parameters (and fingerprint) are unchanged
    assert TrainConfig.from_dict(old).refill is False
    assert TrainConfig.from_dict(TrainConfig().to_dict()).refill is True
    paper = preset_config("paper")
    assert paper.refill is False and paper.rollout_steps == 50 and paper.envs_per_worker == 1
    assert can_refill(_model(), True) and not can_refill(_model(), False)


def test_validation_runs_every_episode_once_in_order_and_reproducibly():
    from kgtool.agents.base import RandomAgent
    from kgtool.train.refill import act_episodes
    from kgtool.train.validation import evaluate_policy

    _, env = _env()
    episodes = _episodes(9, max_steps=6, seed=4)
    model = _model()
    records = act_episodes(model, env, episodes, 4, torch.Generator().manual_seed(2))
    assert [(r["start"], r["target"]) for r in records] == [(e.start, e.target) for e in episodes]
    assert all(1 <= r["length"] <= 6 for r in records)
    again = act_episodes(model, env, episodes, 4, torch.Generator().manual_seed(2))
    assert again == records
    assert act_episodes(model, env, [], 4, torch.Generator()) == []
    rnd = evaluate_policy(RandomAgent(), env, episodes, seed=1)
    assert rnd["episodes"] == 9 and len(rnd["records"]) == 9
    assert model.training  # evaluate_policy restores the mode; act_episodes leaves it alone


class _TogetherProbe(MjolnirO):
    """MJOLNIR-o that asks for rows started together and records, per forward, each row's step in its episode."""

    rows_start_together = True

    def __init__(self):
        torch.manual_seed(0)
        super().__init__(tw.adjacency(), tw.word_vectors(), hidden_size=16, dropout=0.0, prev_action="probs")
        self.seen: list[list[int]] = []

    def initial_state(self, batch):
        return (*super().initial_state(batch), torch.zeros(batch))

    def forward(self, obs, state=None):
        steps = state[-1]
        self.seen.append(steps.int().tolist())
        logits, value, new = super().forward(obs, state[:-1])
        return logits, value, (*new, steps + 1)


def test_a_model_whose_rows_start_together_gets_whole_batches():
    """SAVN adapts every k steps of a batch at once: validation must never start a row mid-batch for it."""
    from kgtool.agents.savn import SavnModel
    from kgtool.train.refill import act_episodes

    assert SavnModel.rows_start_together
    _, env = _env()
    episodes = _episodes(7, max_steps=6, seed=4)
    model = _TogetherProbe()
    records = act_episodes(model, env, episodes, 3, torch.Generator().manual_seed(2))
    assert [(r["start"], r["target"]) for r in records] == [(e.start, e.target) for e in episodes]
    assert all(len(set(steps)) == 1 for steps in model.seen)  # every forward: its rows at one step
    starts = [i for i, steps in enumerate(model.seen) if steps[0] == 0]
    assert [len(model.seen[i]) for i in starts] == [3, 3, 1]  # batches of 3, 3 and the last 1
    plain = _TogetherProbe()
    plain.rows_start_together = False  # the refilled stepper starts a row as soon as its episode ends
    act_episodes(plain, env, episodes, 3, torch.Generator().manual_seed(2))
    assert any(len(set(steps)) > 1 for steps in plain.seen)


def test_the_paper_preset_trains_whole_episodes_one_per_worker(tmp_path):
    from kgtool.artifacts import ArtifactStore
    from kgtool.train.config import preset_config
    from kgtool.train.runs import train

    cfg = preset_config("paper", model="mjolnir-o", episodes=6, workers=1, hidden_size=16, checkpoint_every=3,
                        val_episodes_per_room=1, val_max_steps=5)
    r = train(ArtifactStore(tmp_path / "out"), cfg, inputs=tw.tiny_inputs(), progress=False)
    params = r.artifact.manifest["params"]
    assert r.status == "finished" and r.episodes == 6
    assert params["envs_per_worker"] == 1 and params["rollout_steps"] == 50 and params["lr"] == 1e-4
    assert "refill" not in params and "lr_schedule" not in params  # whole batches, a constant rate
    rows = (r.artifact.path / "episodes.csv").read_text().splitlines()[1:]
    assert [int(x.split(",")[0]) for x in rows] == list(range(1, 7))
