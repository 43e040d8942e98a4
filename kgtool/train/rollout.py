"""Running a batch of episodes with a model: acting, and with an update callback, the A3C loss per rollout.

:func:`run_batch` is the one episode stepper of training (its workers, both backends) and of validation;
models with ``forward_sequence`` learn through the batched learning pass (:func:`_run_batch_sequence`).
"""

from __future__ import annotations

import contextlib
from typing import Any, Callable, Sequence, cast

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from kgtool.agents.base import ObsBatch
from kgtool.agents.registry import rollout_function
from kgtool.train.loss import LossConfig, RolloutRecord, a3c_loss


# ----------------------------------------------------------------------------------------------- state helpers
def select_state(state: Any, idx: torch.Tensor) -> Any:
    """Rows ``idx`` of a recurrent state (a tensor, a tuple of them, or None)."""
    if state is None:
        return None
    if isinstance(state, torch.Tensor):
        return state[idx]
    return type(state)(select_state(s, idx) for s in state)


def scatter_state(state: Any, idx: torch.Tensor, new: Any) -> Any:
    """A copy of ``state`` with rows ``idx`` replaced by ``new``."""
    if state is None:
        return None
    if isinstance(state, torch.Tensor):
        return state.index_copy(0, idx, new)
    return type(state)(scatter_state(s, idx, n) for s, n in zip(state, new))


def detach_state(state: Any) -> Any:
    """The recurrent state cut from the autograd graph."""
    if state is None:
        return None
    if isinstance(state, torch.Tensor):
        return state.detach()
    return type(state)(detach_state(s) for s in state)


def has_parameters(model: nn.Module) -> bool:
    """Whether ``model`` has trainable parameters."""
    return any(p.requires_grad for p in model.parameters())


def rollout_cache(model: nn.Module):
    """The model's per-rollout cache (weights fixed inside it), or a no-op block."""
    cache = getattr(model, "rollout_cache", None)
    return cache() if cache is not None else contextlib.nullcontext()


# ----------------------------------------------------------------------------------------------- one batch
def run_batch(
    model: Any,  # an nn.Module with the Agent methods, forward_sequence where it has one (checked with hasattr)
    env,
    episodes: Sequence,
    *,
    generator: torch.Generator,
    loss_cfg: LossConfig | None = None,
    rollout_steps: int = 50,
    update: Callable[[torch.Tensor], None] | None = None,
    before_rollout: Callable[[], None] | None = None,
    sequence: bool = True,
) -> tuple[list[dict[str, Any]], int]:
    """Run B episodes to their end; with ``update``, compute the A3C loss per rollout and pass it on.

    Returns (one record per episode, environment steps taken). Without ``update`` (evaluation) no graph is
    kept. ``before_rollout`` runs before each rollout (the worker copies the shared weights there).
    With ``sequence`` and a model that has ``forward_sequence``, the rollout is acted without a graph and
    its loss computed in one batched learning pass (:func:`_run_batch_sequence`). A model whose registry spec
    names its own ``rollout`` (SAVN, kgtool.train.meta) runs that loop instead.
    """
    own = rollout_function(model)
    if own is not None:
        return own(model, env, episodes, generator=generator, loss_cfg=loss_cfg, rollout_steps=rollout_steps,
                   update=update, before_rollout=before_rollout)
    if update is not None and sequence and hasattr(model, "forward_sequence"):
        return _run_batch_sequence(model, env, episodes, generator=generator, loss_cfg=loss_cfg or LossConfig(),
                                   rollout_steps=rollout_steps, update=update, before_rollout=before_rollout)
    env.reset(episodes)
    n = len(episodes)
    state = model.initial_state(n)
    training = update is not None
    steps_taken = 0
    grad = torch.enable_grad() if training else torch.no_grad()
    with grad:
        while env.active.any():
            if before_rollout is not None:
                before_rollout()
            with rollout_cache(model):
                record = RolloutRecord(n)
                for _ in range(rollout_steps):
                    rows = env.active_rows()
                    if len(rows) == 0:
                        break
                    idx = torch.from_numpy(rows)
                    obs = env.observe(rows)
                    logits, value, new = model(obs, select_state(state, idx))
                    state = scatter_state(state, idx, new)
                    logp_all = F.log_softmax(logits, dim=1)
                    prob = logp_all.exp()
                    action = torch.multinomial(prob, 1, generator=generator).squeeze(1)
                    reward, _ = env.step(rows, action.numpy())
                    steps_taken += len(rows)
                    if training:
                        record.add(idx, value, logp_all, prob, action, reward)
                if update is not None and record:
                    bootstrap = torch.zeros(n)
                    rows = env.active_rows()
                    if len(rows):
                        idx = torch.from_numpy(rows)
                        with torch.no_grad():
                            _, v, _ = model(env.observe(rows), select_state(state, idx))
                        bootstrap[idx] = v.squeeze(1)
                    loss, _ = record.loss(bootstrap, loss_cfg or LossConfig())
                    update(loss)
            state = detach_state(state)
    return env.results(), steps_taken


def dropout_mask(model: Any, rows: int, generator: torch.Generator) -> torch.Tensor | None:
    """The scaled keep-mask of the LSTM input for ``rows`` rows, drawn from ``generator`` (None: no dropout)."""
    p = float(getattr(model, "dropout_p", 0.0))
    if not model.training or p <= 0.0:
        return None
    keep = torch.rand(rows, model.lstm_input_size, generator=generator) >= p
    return keep.to(torch.float32).mul_(1.0 / (1.0 - p))


def cat_obs(steps: list[ObsBatch]) -> ObsBatch:
    """The observations of a rollout's steps as one batch (time-major), with their dropout masks."""
    masks = [o.dropout_mask for o in steps]
    features = [o.features for o in steps]
    # one model's observations: every step has features (a dropout mask), or none has
    return ObsBatch(torch.cat([o.context for o in steps]), torch.cat([o.target for o in steps]),
                    torch.cat([o.prev_action for o in steps]),
                    features=None if features[0] is None else torch.cat(cast("list[torch.Tensor]", features)),
                    dropout_mask=None if masks[0] is None else torch.cat(cast("list[torch.Tensor]", masks)))


def _grid(x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """The (T, n) grid of the per-step values ``x`` (the valid cells in step order), zero elsewhere."""
    out = x.new_zeros(valid.shape)
    out[valid] = x
    return out


def _run_batch_sequence(model: Any, env, episodes: Sequence, *, generator: torch.Generator,
                        loss_cfg: LossConfig, rollout_steps: int, update: Callable[[torch.Tensor], None],
                        before_rollout: Callable[[], None] | None) -> tuple[list[dict[str, Any]], int]:
    """:func:`run_batch` with updates, in two passes per rollout.

    Acting: each step is one forward without a graph (the dropout mask of every row is drawn here and kept).
    Learning: ``model.forward_sequence`` recomputes the rollout's logits and values in one batched pass with
    the same weights and masks, so the loss and its gradient are those of autograd through the acting steps
    (up to float rounding), at a fraction of the cost: every weight's gradient is one matrix product.
    """
    env.reset(episodes)
    n = len(episodes)
    state = model.initial_state(n)
    steps_taken = 0
    while env.active.any():
        if before_rollout is not None:
            before_rollout()
        state0 = detach_state(state)
        obs_steps: list[ObsBatch] = []
        extras: list[torch.Tensor] = []
        actions: list[torch.Tensor] = []
        rewards: list[torch.Tensor] = []
        valid_rows: list[torch.Tensor] = []
        with torch.no_grad(), rollout_cache(model):
            for _ in range(rollout_steps):
                rows = env.active_rows()
                if len(rows) == 0:
                    break
                idx = torch.from_numpy(rows)
                obs = env.observe(rows)
                obs.dropout_mask = dropout_mask(model, len(rows), generator)
                sub = select_state(state, idx)
                extra = model.sequence_extra(sub)
                logits, _, new = model(obs, sub)
                state = scatter_state(state, idx, new)
                action = torch.multinomial(F.softmax(logits, dim=1), 1, generator=generator).squeeze(1)
                reward, _ = env.step(rows, action.numpy())
                steps_taken += len(rows)
                obs_steps.append(obs)
                if extra is not None:
                    extras.append(extra)
                actions.append(action)
                rewards.append(torch.from_numpy(reward.astype(np.float32)))
                valid_rows.append(idx)
            if not obs_steps:
                break
            bootstrap = torch.zeros(n)
            rows = env.active_rows()
            if len(rows):
                idx = torch.from_numpy(rows)
                _, v, _ = model(env.observe(rows), select_state(state, idx))
                bootstrap[idx] = v.squeeze(1)
        T = len(obs_steps)
        valid = torch.zeros(T, n, dtype=torch.bool)
        for t, idx in enumerate(valid_rows):
            valid[t, idx] = True
        with rollout_cache(model):
            logits, values = model.forward_sequence(cat_obs(obs_steps), valid, state0,
                                                    torch.cat(extras) if extras else None)
        logp_all = F.log_softmax(logits, dim=1)
        act = torch.cat(actions)
        logp = logp_all.gather(1, act[:, None]).squeeze(1)
        ent = -(logp_all * logp_all.exp()).sum(1)
        loss, _ = a3c_loss(_grid(values, valid), _grid(logp, valid), _grid(ent, valid),
                           _grid(torch.cat(rewards), valid), valid, bootstrap, loss_cfg)
        update(loss)
    return env.results(), steps_taken
