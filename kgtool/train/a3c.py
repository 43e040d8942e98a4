"""A3C: the loss, the shared Adam, and the worker loop over a batched environment.

Each worker owns a local copy of the model. Per rollout (up to ``rollout_steps`` steps of its B episodes) it
copies the shared weights, steps the episodes with one batched forward per step, computes the A3C loss
(GAE advantages, entropy bonus, value loss), clips the local gradient and applies it to the shared model with
the shared Adam, whose moments live in shared memory (Hogwild, as the released code).
"""

from __future__ import annotations

import math
import os
import signal
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from kgtool.agents.base import ObsBatch


# ----------------------------------------------------------------------------------------------- optimiser
class SharedAdam(torch.optim.Optimizer):
    """Adam (AMSGrad by default) whose state tensors are allocated up front and can live in shared memory."""

    def __init__(self, params, lr: float = 1e-4, betas=(0.9, 0.999), eps: float = 1e-8, weight_decay: float = 0.0,
                 amsgrad: bool = True):
        super().__init__(params, dict(lr=lr, betas=betas, eps=eps, weight_decay=weight_decay, amsgrad=amsgrad))
        for group in self.param_groups:
            for p in group["params"]:
                state = self.state[p]
                state["step"] = torch.zeros(1)
                state["exp_avg"] = torch.zeros_like(p.data)
                state["exp_avg_sq"] = torch.zeros_like(p.data)
                state["max_exp_avg_sq"] = torch.zeros_like(p.data)

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:  # type: ignore[override]
        """Restore the moments of a checkpoint but keep this optimiser's learning rate (a resume may change it)."""
        lrs = [group["lr"] for group in self.param_groups]
        super().load_state_dict(state_dict)
        for group, lr in zip(self.param_groups, lrs):
            group["lr"] = lr

    def share_memory(self) -> "SharedAdam":
        for group in self.param_groups:
            for p in group["params"]:
                for v in self.state[p].values():
                    v.share_memory_()
        return self

    @torch.no_grad()
    def step(self, closure: Callable | None = None):  # type: ignore[override]
        loss = closure() if closure is not None else None
        if _FUSED_ADAM is not None:
            for group in self.param_groups:
                self._fused_step(group)
            return loss
        for group in self.param_groups:
            beta1, beta2 = group["betas"]
            for p in group["params"]:
                if p.grad is None:
                    continue
                grad = p.grad
                state = self.state[p]
                if group["weight_decay"]:
                    grad = grad.add(p, alpha=group["weight_decay"])
                state["step"] += 1
                step = float(state["step"].item())
                exp_avg, exp_avg_sq = state["exp_avg"], state["exp_avg_sq"]
                exp_avg.mul_(beta1).add_(grad, alpha=1 - beta1)
                exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
                if group["amsgrad"]:
                    torch.maximum(state["max_exp_avg_sq"], exp_avg_sq, out=state["max_exp_avg_sq"])
                    second = state["max_exp_avg_sq"]
                else:
                    second = exp_avg_sq
                bc1 = 1 - beta1**step
                bc2 = 1 - beta2**step
                denom = (second.sqrt() / math.sqrt(bc2)).add_(group["eps"])
                p.addcdiv_(exp_avg, denom, value=-group["lr"] / bc1)
        return loss


    def _fused_step(self, group: dict[str, Any]) -> None:
        """The same update as the loop below in one fused kernel over every parameter (a few times faster)."""
        params = [p for p in group["params"] if p.grad is not None]
        if not params:
            return
        states = [self.state[p] for p in params]
        steps = [st["step"] for st in states]
        torch._foreach_add_(steps, 1.0)
        beta1, beta2 = group["betas"]
        _FUSED_ADAM(params, [p.grad for p in params], [st["exp_avg"] for st in states],
                    [st["exp_avg_sq"] for st in states], [st["max_exp_avg_sq"] for st in states], steps,
                    lr=group["lr"], beta1=beta1, beta2=beta2, weight_decay=group["weight_decay"], eps=group["eps"],
                    amsgrad=group["amsgrad"], maximize=False)


_FUSED_ADAM = getattr(torch, "_fused_adam_", None)  # torch >= 2.4 has a CPU kernel; else the loop


# ----------------------------------------------------------------------------------------------- loss
@dataclass(frozen=True)
class LossConfig:
    gamma: float = 0.99
    tau: float = 1.0
    entropy_coef: float = 0.01
    value_loss_coef: float = 0.5


def a3c_loss(values: torch.Tensor, log_probs: torch.Tensor, entropies: torch.Tensor, rewards: torch.Tensor,
             valid: torch.Tensor, bootstrap: torch.Tensor, cfg: LossConfig) -> tuple[torch.Tensor, dict[str, float]]:
    """A3C loss of a rollout of B episodes, all tensors (T, B) except bootstrap (B,).

    Row t of an episode is used where ``valid[t]`` (an episode's valid steps are a prefix of the rollout).
    ``bootstrap`` is V(s_T) of episodes still running at the rollout's end and 0 for ended ones. Per episode,
    exactly the released code's loss: ``R = gamma R + r``, value loss ``0.5 (R - V)^2``, GAE with
    ``delta = r + gamma V' - V``, policy loss ``-log pi * gae - entropy_coef * H``, total
    ``policy + value_loss_coef * value``; summed over steps and averaged over the B episodes.
    """
    T, B = values.shape
    R = bootstrap.detach().clone()
    next_v = bootstrap.detach().clone()
    gae = torch.zeros(B)
    policy_loss = torch.zeros(B)
    value_loss = torch.zeros(B)
    for t in range(T - 1, -1, -1):
        m = valid[t]
        if not bool(m.any()):
            continue
        mf = m.to(values.dtype)
        R = torch.where(m, cfg.gamma * R + rewards[t], R)
        adv = R - values[t]
        value_loss = value_loss + mf * 0.5 * adv.pow(2)
        v_t = values[t].detach()
        delta = rewards[t] + cfg.gamma * next_v - v_t
        gae = torch.where(m, gae * cfg.gamma * cfg.tau + delta, gae)
        policy_loss = policy_loss - mf * (log_probs[t] * gae + cfg.entropy_coef * entropies[t])
        next_v = torch.where(m, v_t, next_v)
    total = (policy_loss + cfg.value_loss_coef * value_loss).mean()
    return total, {"policy_loss": float(policy_loss.detach().mean()), "value_loss": float(value_loss.detach().mean())}


# ----------------------------------------------------------------------------------------------- state helpers
def _select(state: Any, idx: torch.Tensor) -> Any:
    if state is None:
        return None
    if isinstance(state, torch.Tensor):
        return state[idx]
    return type(state)(_select(s, idx) for s in state)


def _scatter(state: Any, idx: torch.Tensor, new: Any) -> Any:
    if state is None:
        return None
    if isinstance(state, torch.Tensor):
        return state.index_copy(0, idx, new)
    return type(state)(_scatter(s, idx, n) for s, n in zip(state, new))


def _detach(state: Any) -> Any:
    if state is None:
        return None
    if isinstance(state, torch.Tensor):
        return state.detach()
    return type(state)(_detach(s) for s in state)


def has_parameters(model: nn.Module) -> bool:
    return any(p.requires_grad for p in model.parameters())


def _rollout_cache(model: nn.Module):
    import contextlib

    cache = getattr(model, "rollout_cache", None)
    return cache() if cache is not None else contextlib.nullcontext()


# ----------------------------------------------------------------------------------------------- one batch
def run_batch(
    model: nn.Module,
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
    from kgtool.agents.registry import rollout_function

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
            with _rollout_cache(model):
                vals, logps, ents, rews, valids = [], [], [], [], []
                for _ in range(rollout_steps):
                    rows = env.active_rows()
                    if len(rows) == 0:
                        break
                    idx = torch.from_numpy(rows)
                    obs = env.observe(rows)
                    logits, value, new = model(obs, _select(state, idx))
                    state = _scatter(state, idx, new)
                    logp_all = F.log_softmax(logits, dim=1)
                    prob = logp_all.exp()
                    action = torch.multinomial(prob, 1, generator=generator).squeeze(1)
                    reward, _ = env.step(rows, action.numpy())
                    steps_taken += len(rows)
                    if training:
                        zeros = torch.zeros(n)
                        vals.append(zeros.index_copy(0, idx, value.squeeze(1)))
                        logps.append(zeros.index_copy(0, idx, logp_all.gather(1, action[:, None]).squeeze(1)))
                        ents.append(zeros.index_copy(0, idx, -(logp_all * prob).sum(1)))
                        rews.append(zeros.index_copy(0, idx, torch.from_numpy(reward.astype(np.float32))))
                        valid = torch.zeros(n, dtype=torch.bool)
                        valid[idx] = True
                        valids.append(valid)
                if training and vals:
                    bootstrap = torch.zeros(n)
                    rows = env.active_rows()
                    if len(rows):
                        idx = torch.from_numpy(rows)
                        with torch.no_grad():
                            _, v, _ = model(env.observe(rows), _select(state, idx))
                        bootstrap[idx] = v.squeeze(1)
                    loss, _ = a3c_loss(torch.stack(vals), torch.stack(logps), torch.stack(ents), torch.stack(rews),
                                       torch.stack(valids), bootstrap, loss_cfg or LossConfig())
                    update(loss)
            state = _detach(state)
    return env.results(), steps_taken


def _dropout_mask(model: nn.Module, rows: int, generator: torch.Generator) -> torch.Tensor | None:
    p = float(getattr(model, "dropout_p", 0.0))
    if not model.training or p <= 0.0:
        return None
    keep = torch.rand(rows, model.lstm_input_size, generator=generator) >= p
    return keep.to(torch.float32).mul_(1.0 / (1.0 - p))


def _cat_obs(steps: list[ObsBatch]) -> ObsBatch:
    """The observations of a rollout's steps as one batch (time-major), with their dropout masks."""
    masks = [o.dropout_mask for o in steps]
    return ObsBatch(torch.cat([o.context for o in steps]), torch.cat([o.target for o in steps]),
                    torch.cat([o.prev_action for o in steps]),
                    features=None if steps[0].features is None else torch.cat([o.features for o in steps]),
                    dropout_mask=None if masks[0] is None else torch.cat(masks))


def _run_batch_sequence(model: nn.Module, env, episodes: Sequence, *, generator: torch.Generator,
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
        state0 = _detach(state)
        obs_steps: list[ObsBatch] = []
        extras: list[torch.Tensor] = []
        actions: list[torch.Tensor] = []
        rewards: list[torch.Tensor] = []
        valid_rows: list[torch.Tensor] = []
        with torch.no_grad(), _rollout_cache(model):
            for _ in range(rollout_steps):
                rows = env.active_rows()
                if len(rows) == 0:
                    break
                idx = torch.from_numpy(rows)
                obs = env.observe(rows)
                obs.dropout_mask = _dropout_mask(model, len(rows), generator)
                sub = _select(state, idx)
                extra = model.sequence_extra(sub)
                logits, _, new = model(obs, sub)
                state = _scatter(state, idx, new)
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
                _, v, _ = model(env.observe(rows), _select(state, idx))
                bootstrap[idx] = v.squeeze(1)
        T = len(obs_steps)
        valid = torch.zeros(T, n, dtype=torch.bool)
        for t, idx in enumerate(valid_rows):
            valid[t, idx] = True
        with _rollout_cache(model):
            logits, values = model.forward_sequence(_cat_obs(obs_steps), valid, state0,
                                                    torch.cat(extras) if extras else None)
        logp_all = F.log_softmax(logits, dim=1)
        act = torch.cat(actions)
        logp = logp_all.gather(1, act[:, None]).squeeze(1)
        ent = -(logp_all * logp_all.exp()).sum(1)

        def grid(x: torch.Tensor) -> torch.Tensor:
            out = x.new_zeros(T, n)
            out[valid] = x
            return out

        loss, _ = a3c_loss(grid(values), grid(logp), grid(ent), grid(torch.cat(rewards)), valid, bootstrap, loss_cfg)
        update(loss)
    return env.results(), steps_taken


# ----------------------------------------------------------------------------------------------- worker
@dataclass
class WorkerSpec:
    """Everything a worker process needs (picklable for the spawn start method)."""

    model_name: str
    model_inputs: dict[str, Any]
    worlds: list  # EnvWorld
    cosine: torch.Tensor
    prob_tables: dict[str, np.ndarray]
    reward: Any  # RewardConfig
    rooms: tuple[str, ...]
    max_episode_steps: int
    envs_per_worker: int
    rollout_steps: int
    loss: LossConfig
    grad_clip: float
    seeds: list[int]
    sequence_learning: bool = True


def claim(claimed, budget: int | None, n: int) -> int:
    """Reserve up to ``n`` episodes of the budget; 0 when it is spent."""
    with claimed.get_lock():
        left = n if budget is None else max(0, min(n, budget - claimed.value))
        claimed.value += left
        return left


def worker_parts(rank: int, spec: WorkerSpec, seed: int | None = None):
    """The pieces of worker ``rank``: (local model in train mode, BatchedEnv, TaskSampler, action generator).

    Seeded from ``spec.seeds[rank]`` (or ``seed``); shared by the local worker processes and the Ray backend's
    rollout actors, so both run the same episodes with the same model, environment and reward code.
    """
    from kgtool.agents.registry import make_model
    from kgtool.train.envs import BatchedEnv, TaskSampler

    seed = spec.seeds[rank] if seed is None else int(seed)
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    local = make_model(spec.model_name, **spec.model_inputs)
    local.train()
    env = BatchedEnv(spec.worlds, spec.cosine, spec.reward, spec.prob_tables)
    sampler = TaskSampler(spec.worlds, spec.rooms, spec.max_episode_steps, rng, offset=rank)
    return local, env, sampler, gen


def worker_main(rank: int, spec: WorkerSpec, shared_model: nn.Module, optimizer: SharedAdam | None, claimed,
                budget: int | None, queue, stop) -> None:
    """One A3C worker: claim a batch of episodes, run them with updates, report their records; repeat."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the main process handles Ctrl-C and tells us to stop
    torch.set_num_threads(1)
    try:
        local, env, sampler, gen = worker_parts(rank, spec)
        local.load_state_dict(shared_model.state_dict())
        trainable = has_parameters(local) and optimizer is not None
        local_params = [p for p in local.parameters()]
        # the optimiser's own parameter objects (with spawn they are not those of shared_model, but share storage)
        shared_params = ([p for g in optimizer.param_groups for p in g["params"]] if optimizer is not None
                         else list(shared_model.parameters()))

        def sync() -> None:
            local.load_state_dict(shared_model.state_dict())

        def update(loss: torch.Tensor) -> None:
            local.zero_grad(set_to_none=True)
            loss.backward()
            nn.utils.clip_grad_norm_(local_params, spec.grad_clip)
            for lp, sp in zip(local_params, shared_params):
                sp.grad = None if lp.grad is None else lp.grad
            optimizer.step()

        parent = os.getppid()
        while not stop.is_set() and os.getppid() == parent:  # a killed main process: stop, do not run orphaned
            n = claim(claimed, budget, spec.envs_per_worker)
            if n == 0:
                break
            t0 = time.perf_counter()
            records, steps = run_batch(
                local, env, sampler.sample_many(n), generator=gen, loss_cfg=spec.loss,
                rollout_steps=spec.rollout_steps, update=update if trainable else None,
                before_rollout=sync if trainable else None, sequence=spec.sequence_learning,
            )
            queue.put(("episodes", rank, records, steps, time.perf_counter() - t0))
    except BaseException as exc:  # noqa: BLE001 - reported to the main process, which fails with one line
        queue.put(("error", rank, f"{type(exc).__name__}: {exc}", 0, 0.0))
    finally:
        queue.put(("exit", rank, None, 0, 0.0))
