"""Training with rows that never idle: B rows step together and a row whose episode ends starts the next one.

:func:`kgtool.train.rollout.run_batch` runs B episodes to their end: as they finish, fewer and fewer rows are
left, so most steps run a batch of one to three rows, and each costs about what a full one does (reading the
LSTM's weights is the cost, not the arithmetic). :class:`RefillStepper` keeps B rows busy: at every step the
rows whose episode ended get the next episode (``next_episodes``), and a rollout is ``rollout_steps`` steps
of all B rows, bootstrapped from V(s_T) for the episodes still running (as A2C and Sample Factory do).

The learning pass is the batched one of MJOLNIR-o's ``forward_sequence``, with two additions that keep the
episodes of a row apart: the recurrent state entering a step where a new episode starts is zero (``keep``),
and the return, the next value and the GAE restart at the step where an episode ended (``ended`` of
:func:`kgtool.train.loss.a3c_loss`). Each episode's loss is the released one; an episode that spans two
rollouts is learned from in both, with the first bootstrapped from the value of its state between them.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from kgtool.agents.base import ObsBatch
from kgtool.train.loss import LossConfig, a3c_loss
from kgtool.train.rollout import cat_obs, detach_state, dropout_mask, rollout_cache, scatter_state, select_state


def can_refill(model: nn.Module, sequence: bool) -> bool:
    """Whether ``model`` trains through :class:`RefillStepper` (a batched learning pass is needed)."""
    return sequence and hasattr(model, "forward_sequence") and hasattr(model, "sequence_extra")


class RefillStepper:
    """``rows`` episodes stepping together for as long as ``next_episodes`` gives new ones.

    Each :meth:`rollout` runs up to ``rollout_steps`` steps, computes the A3C loss of every row over them and
    hands it to ``update`` (after ``before_rollout``, where a worker copies the shared weights), and returns
    the records of the episodes that ended in it and the number of environment steps taken.
    """

    def __init__(self, model: Any, env, rows: int, *, generator: torch.Generator, loss_cfg: LossConfig,
                 rollout_steps: int, update: Callable[[torch.Tensor], None],
                 before_rollout: Callable[[], None] | None = None):
        self.model, self.env, self.rows = model, env, int(rows)
        self.generator, self.loss_cfg, self.rollout_steps = generator, loss_cfg, int(rollout_steps)
        self.update, self.before_rollout = update, before_rollout
        env.open(self.rows)
        self.state = model.initial_state(self.rows)

    @property
    def busy(self) -> bool:
        """Whether an episode is running in some row."""
        return bool(self.env.active.any())

    def _refill(self, next_episodes: Callable[[int], Sequence]) -> np.ndarray:
        """Start new episodes in the rows that have none; returns the rows started."""
        free = np.flatnonzero(~self.env.active)
        if len(free) == 0:
            return free
        episodes = list(next_episodes(len(free)))[: len(free)]
        if not episodes:
            return free[:0]
        started = free[: len(episodes)]
        self.env.start(started, episodes)
        self.state = scatter_state(self.state, torch.from_numpy(started), self.model.initial_state(len(started)))
        return started

    def rollout(self, next_episodes: Callable[[int], Sequence]) -> tuple[list[dict[str, Any]], int]:
        """One rollout of every row (refilled as episodes end); (records of the episodes that ended, steps)."""
        model, env, n = self.model, self.env, self.rows
        started = self._refill(next_episodes)
        if not self.busy:
            return [], 0
        if self.before_rollout is not None:
            self.before_rollout()
        state0 = detach_state(self.state)
        obs_steps: list[ObsBatch] = []
        extras: list[torch.Tensor] = []
        actions: list[torch.Tensor] = []
        rewards: list[torch.Tensor] = []
        valid_rows: list[torch.Tensor] = []
        ended_rows: list[np.ndarray] = []
        restarted: list[np.ndarray] = [started]  # rows whose episode starts at step t (state0 has them zeroed)
        records: list[dict[str, Any]] = []
        steps_taken = 0
        with torch.no_grad(), rollout_cache(model):
            for t in range(self.rollout_steps):
                if t > 0:
                    restarted.append(self._refill(next_episodes))
                rows = env.active_rows()
                if len(rows) == 0:
                    restarted.pop()
                    break
                idx = torch.from_numpy(rows)
                obs = env.observe(rows)
                obs.dropout_mask = dropout_mask(model, len(rows), self.generator)
                sub = select_state(self.state, idx)
                extra = model.sequence_extra(sub)
                logits, _, new = model(obs, sub)
                self.state = scatter_state(self.state, idx, new)
                action = torch.multinomial(F.softmax(logits, dim=1), 1, generator=self.generator).squeeze(1)
                reward, ended = env.step(rows, action.numpy())
                steps_taken += len(rows)
                obs_steps.append(obs)
                if extra is not None:
                    extras.append(extra)
                actions.append(action)
                rewards.append(torch.from_numpy(reward.astype(np.float32)))
                valid_rows.append(idx)
                done_rows = rows[ended]
                ended_rows.append(done_rows)
                records.extend(env.result(int(r)) for r in done_rows)
            if not obs_steps:
                return records, 0
            bootstrap = torch.zeros(n)
            rows = env.active_rows()
            if len(rows):
                idx = torch.from_numpy(rows)
                _, v, _ = model(env.observe(rows), select_state(self.state, idx))
                bootstrap[idx] = v.squeeze(1)
        self.state = detach_state(self.state)
        T = len(obs_steps)
        valid = torch.zeros(T, n, dtype=torch.bool)
        ended = torch.zeros(T, n, dtype=torch.bool)
        keep = torch.ones(T, n, dtype=torch.bool)
        for t in range(T):
            valid[t, valid_rows[t]] = True
            ended[t, torch.from_numpy(ended_rows[t])] = True
            keep[t, torch.from_numpy(restarted[t])] = False
        with rollout_cache(model):
            logits, values = model.forward_sequence(cat_obs(obs_steps), valid, state0,
                                                    torch.cat(extras) if extras else None, keep=keep)
        logp_all = F.log_softmax(logits, dim=1)
        logp = logp_all.gather(1, torch.cat(actions)[:, None]).squeeze(1)
        ent = -(logp_all * logp_all.exp()).sum(1)

        def grid(x: torch.Tensor) -> torch.Tensor:
            out = x.new_zeros(T, n)
            out[valid] = x
            return out

        loss, _ = a3c_loss(grid(values), grid(logp), grid(ent), grid(torch.cat(rewards)), valid, bootstrap,
                           self.loss_cfg, ended=ended)
        self.update(loss)
        return records, steps_taken


def run_episodes(stepper: RefillStepper, episodes: Sequence) -> tuple[list[dict[str, Any]], int]:
    """Run exactly ``episodes`` through ``stepper`` to their end (the Ray backend's tasks); (records, steps)."""
    queue = list(episodes)

    def next_episodes(k: int) -> list:
        taken, queue[:] = queue[:k], queue[k:]
        return taken

    records: list[dict[str, Any]] = []
    steps = 0
    while True:
        recs, s = stepper.rollout(next_episodes)
        records.extend(recs)
        steps += s
        if s == 0:
            return records, steps


def act_episodes(model: Any, env, episodes: Sequence, rows: int, generator: torch.Generator
                 ) -> list[dict[str, Any]]:
    """Run ``episodes`` without learning through ``rows`` refilled rows; one record each, in their order.

    The validation's stepper: the same per-step policy as :func:`kgtool.train.rollout.run_batch` (sampled
    actions from ``generator``), with no row left idle while episodes remain. A model whose rows must all be
    at the same step of their episodes (``rows_start_together``: SAVN, which adapts every k steps) gets whole
    batches instead: the next ``rows`` episodes start together once every row's episode has ended.
    """
    together = bool(getattr(model, "rows_start_together", False))
    env.open(min(rows, len(episodes)) if episodes else 0)
    state = model.initial_state(env.n)
    owner = np.full(env.n, -1, dtype=np.int64)  # which episode each row is running
    out: list[dict[str, Any] | None] = [None] * len(episodes)
    nxt = 0
    with torch.no_grad(), rollout_cache(model):
        while True:
            free = np.flatnonzero(~env.active)
            may_start = len(free) == env.n if together else len(free) > 0
            if may_start and nxt < len(episodes):
                started = free[: len(episodes) - nxt]
                env.start(started, episodes[nxt: nxt + len(started)])
                owner[started] = np.arange(nxt, nxt + len(started))
                nxt += len(started)
                state = scatter_state(state, torch.from_numpy(started), model.initial_state(len(started)))
            rows_now = env.active_rows()
            if len(rows_now) == 0:
                return out  # type: ignore[return-value]
            idx = torch.from_numpy(rows_now)
            logits, _, new = model(env.observe(rows_now), select_state(state, idx))
            state = scatter_state(state, idx, new)
            action = torch.multinomial(F.softmax(logits, dim=1), 1, generator=generator).squeeze(1)
            _, ended = env.step(rows_now, action.numpy())
            for r in rows_now[ended].tolist():
                out[int(owner[r])] = env.result(r)
