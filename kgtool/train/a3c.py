"""A3C workers: each claims a batch of episodes, runs it with updates, and reports the episodes' records.

Each worker owns a local copy of the model. Per rollout (up to ``rollout_steps`` steps of its B episodes) it
copies the shared weights, steps the episodes (:func:`kgtool.train.rollout.run_batch`), computes the A3C loss
(:mod:`kgtool.train.loss`), clips the local gradient and applies it to the shared model with the shared Adam
(:mod:`kgtool.train.optim`), whose moments live in shared memory (Hogwild, as the released code).
The names of those modules are importable from here too.
"""

from __future__ import annotations

import os
import signal
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from kgtool.agents.registry import make_model
from kgtool.train.envs import BatchedEnv, TaskSampler
from kgtool.train.guards import SKIPS_IN_A_ROW, NonFiniteWeights, clip_finite_gradient
from kgtool.train.loss import LossConfig, a3c_loss
from kgtool.train.optim import SharedAdam
from kgtool.train.pool import Diverged, Episodes, Exit, Skipped, WorkerError
from kgtool.train.refill import RefillStepper, can_refill
from kgtool.train.rollout import cat_obs, has_parameters, run_batch

__all__ = ["LossConfig", "SharedAdam", "WorkerSpec", "a3c_loss", "claim", "has_parameters", "run_batch",
           "worker_main", "worker_parts", "cat_obs"]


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
    refill: bool = False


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
                budget: int | None, queue, stop, lr=None) -> None:
    """One A3C worker: claim a batch of episodes, run them with updates, report their records; repeat.

    Its reports are ``kgtool.train.pool`` messages on ``queue``, an ``Exit`` last.

    ``lr``: a shared value holding the learning rate of the moment (the main process moves it along the
    run's schedule); each update reads it. None: the optimiser's own, constant.
    """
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

        named_params = list(local.named_parameters())
        skips = [0]  # updates skipped in a row

        def update(loss: torch.Tensor) -> None:
            local.zero_grad(set_to_none=True)
            loss.backward()
            bad = clip_finite_gradient(named_params, spec.grad_clip, loss)
            if bad is not None:  # never applied: the shared weights stay finite
                skips[0] += 1
                queue.put(Skipped(rank, bad))
                if skips[0] >= SKIPS_IN_A_ROW:
                    raise NonFiniteWeights(f"training diverged: {skips[0]} updates in a row had a {bad}")
                return
            skips[0] = 0
            assert optimizer is not None  # update is handed on only when trainable
            for lp, sp in zip(local_params, shared_params):
                sp.grad = None if lp.grad is None else lp.grad
            if lr is not None:
                for group in optimizer.param_groups:
                    group["lr"] = lr.value
            optimizer.step()

        parent = os.getppid()
        if trainable and spec.refill and can_refill(local, spec.sequence_learning):
            _refill_loop(rank, spec, local, env, sampler, gen, sync, update, claimed, budget, queue,
                         lambda: stop.is_set() or os.getppid() != parent)
            return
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
            queue.put(Episodes(rank, records, steps, time.perf_counter() - t0))
    except NonFiniteWeights as exc:  # the main process stops the run as diverged
        queue.put(Diverged(rank, str(exc)))
    except BaseException as exc:  # reported to the main process, which fails with one line
        queue.put(WorkerError(rank, f"{type(exc).__name__}: {exc}"))
    finally:
        queue.put(Exit(rank))


def _refill_loop(rank: int, spec: WorkerSpec, local, env, sampler, gen, sync, update, claimed, budget, queue,
                 stopping) -> None:
    """The worker's loop with rows that never idle: each rollout's ended episodes are reported as they end.

    New episodes are claimed from the budget one row at a time as rows free up; once the budget is spent or
    the run stops, the running episodes are played to their end (with updates) and the loop returns.
    """
    def next_episodes(k: int) -> list:
        if stopping():
            return []
        n = claim(claimed, budget, k)
        return sampler.sample_many(n) if n else []

    stepper = RefillStepper(local, env, spec.envs_per_worker, generator=gen, loss_cfg=spec.loss,
                            rollout_steps=spec.rollout_steps, update=update, before_rollout=sync)
    while True:
        t0 = time.perf_counter()
        records, steps = stepper.rollout(next_episodes)
        if steps == 0:
            return
        queue.put(Episodes(rank, records, steps, time.perf_counter() - t0))
