"""The Ray actors of ``--backend ray``: :class:`ParameterServer` (the model and the shared Adam; versions are
``incarnation * VERSION_STRIDE + updates``) and :class:`RolloutWorker` (the local backend's worker pieces, with
weights and gradients over Ray). :mod:`kgtool.train.ray_backend` drives them."""

from __future__ import annotations

import os
import time
import warnings
from typing import Any

import numpy as np

VERSION_STRIDE = 10**12


def _quiet_numpy_warnings() -> None:
    # arrays from Ray's object store are read-only; torch copies out of them and warns once about it
    warnings.filterwarnings("ignore", message="The given NumPy array is not writable")


class ParameterServer:
    """The model and the shared Adam of a run (a Ray actor: its calls run one at a time)."""

    def __init__(self, model_name: str, model_inputs: dict[str, Any], model_state: dict[str, Any],
                 optimizer_state: dict[str, Any] | None, lr: float, amsgrad: bool, max_staleness: int,
                 incarnation: int = 0):
        import torch  # lazy: torch

        from kgtool.agents.registry import make_model  # lazy: torch
        from kgtool.train.a3c import SharedAdam, has_parameters  # lazy: torch

        torch.set_num_threads(1)
        _quiet_numpy_warnings()
        self.model = make_model(model_name, **model_inputs)
        self.model.load_state_dict(model_state)
        self.params = list(self.model.parameters())
        self.optimizer = SharedAdam(self.params, lr=lr, amsgrad=amsgrad) if has_parameters(self.model) else None
        if self.optimizer is not None and optimizer_state:
            self.optimizer.load_state_dict(optimizer_state)
        self.incarnation = int(incarnation)
        self.version = self.incarnation * VERSION_STRIDE
        self.max_staleness = int(max_staleness)
        self.applied = self.dropped = 0
        self.staleness_sum = self.staleness_max = 0
        self.apply_s = 0.0
        self.apply_cpu_s = 0.0
        self._cache: tuple[int, dict[str, np.ndarray]] | None = None

    def ping(self) -> int:
        return self.incarnation

    def set_lr(self, lr: float) -> None:
        """The learning rate of the next updates (the run's schedule, moved by the driver)."""
        if self.optimizer is not None:
            for group in self.optimizer.param_groups:
                group["lr"] = float(lr)

    def get_weights(self, known: int | None = None) -> tuple[dict[str, np.ndarray] | None, int]:
        """(weights as numpy arrays by state-dict key, version); weights None when ``known`` is the version."""
        if known == self.version:
            return None, self.version
        if self._cache is None or self._cache[0] != self.version:
            self._cache = (self.version, {k: v.detach().numpy().copy() for k, v in self.model.state_dict().items()})
        return self._cache[1], self.version

    def apply_gradients(self, grads: list[np.ndarray | None], version: int) -> int:
        """Apply one gradient (one array per parameter, None where there is none); the new version.

        A gradient computed on weights more than ``max_staleness`` versions old (or on another incarnation's
        weights) is dropped and counted.
        """
        import torch  # lazy: torch

        stale = self.version - int(version)
        if stale < 0 or stale > self.max_staleness or self.optimizer is None:
            self.dropped += 1
            return self.version
        t0, c0 = time.perf_counter(), time.process_time()
        for p, g in zip(self.params, grads):
            p.grad = None if g is None else torch.from_numpy(g)
        self.optimizer.step()
        for p in self.params:
            p.grad = None
        self.version += 1
        self.applied += 1
        self.staleness_sum += stale
        self.staleness_max = max(self.staleness_max, stale)
        self.apply_s += time.perf_counter() - t0
        self.apply_cpu_s += time.process_time() - c0
        return self.version

    def stats(self) -> dict[str, Any]:
        n = max(1, self.applied)
        return {"version": self.version, "incarnation": self.incarnation, "applied": self.applied,
                "dropped": self.dropped, "staleness_mean": self.staleness_sum / n, "staleness_max": self.staleness_max,
                "apply_ms": 1000.0 * self.apply_s / n, "apply_cpu_ms": 1000.0 * self.apply_cpu_s / n}

    def get_state(self) -> tuple[dict[str, Any], dict[str, Any] | None, int]:
        """(model state dict, optimiser state dict, version): what a checkpoint stores."""
        state = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
        opt = self.optimizer.state_dict() if self.optimizer is not None else None
        return state, opt, self.version


class RolloutWorker:
    """Rollout worker ``rank``: the local backend's worker pieces, with weights and gradients over Ray."""

    def __init__(self, rank: int, spec: Any, push_delay_s: float = 0.0):
        import torch  # lazy: torch

        from kgtool.train.a3c import has_parameters, worker_parts  # lazy: torch

        torch.set_num_threads(1)
        _quiet_numpy_warnings()
        seed = int(spec.seeds[rank])
        self.restarted = _reconstructed()
        if self.restarted:  # a fresh stream of episodes after a crash, not a replay of the first ones
            seed = int(np.random.SeedSequence([seed, time.time_ns() & 0xFFFFFFFF]).generate_state(1)[0])
        self.rank, self.spec, self.seed = rank, spec, seed
        self.local, self.env, self.sampler, self.gen = worker_parts(rank, spec, seed)
        self.trainable = has_parameters(self.local)
        self.params = list(self.local.parameters())
        self.version: int | None = None
        self.push_delay_s = float(push_delay_s)

    def ping(self) -> int:
        return os.getpid()

    def run(self, ps: Any, n: int) -> tuple[list[dict[str, Any]], int, float, dict[str, float]]:
        """Run ``n`` episodes with A3C updates through ``ps``; (records, steps, wall s, transfer stats)."""
        import ray  # lazy: ray
        import torch  # lazy: torch

        from kgtool.train.a3c import run_batch  # lazy: torch
        from kgtool.train.guards import clip_finite_gradient  # lazy: torch
        from kgtool.train.refill import RefillStepper, can_refill, run_episodes  # lazy: torch

        st = {"updates": 0, "pulls": 0, "pull_s": 0.0, "push_s": 0.0, "pull_bytes": 0, "push_bytes": 0,
              "skipped_updates": 0}
        named = list(self.local.named_parameters())

        def sync() -> None:
            t = time.perf_counter()
            weights, version = ray.get(ps.get_weights.remote(self.version))
            if weights is not None:
                self.local.load_state_dict({k: torch.from_numpy(v) for k, v in weights.items()})
                st["pulls"] += 1
                st["pull_bytes"] += sum(v.nbytes for v in weights.values())
            self.version = version
            st["pull_s"] += time.perf_counter() - t

        def update(loss: torch.Tensor) -> None:
            self.local.zero_grad(set_to_none=True)
            loss.backward()
            if clip_finite_gradient(named, self.spec.grad_clip, loss) is not None:
                st["skipped_updates"] += 1  # never pushed: the parameter server's weights stay finite
                return
            grads = [None if p.grad is None else p.grad.numpy() for p in self.params]
            if self.push_delay_s:
                time.sleep(self.push_delay_s)
            t = time.perf_counter()
            ray.get(ps.apply_gradients.remote(grads, self.version))
            st["push_s"] += time.perf_counter() - t
            st["push_bytes"] += sum(g.nbytes for g in grads if g is not None)
            st["updates"] += 1

        t0 = time.perf_counter()
        if self.trainable and getattr(self.spec, "refill", False) and can_refill(self.local, self.spec.sequence_learning):
            # the task's n episodes through rows that never idle (the same loss as the local workers')
            stepper = RefillStepper(self.local, self.env, min(n, self.spec.envs_per_worker), generator=self.gen,
                                    loss_cfg=self.spec.loss, rollout_steps=self.spec.rollout_steps, update=update,
                                    before_rollout=sync)
            records, steps = run_episodes(stepper, self.sampler.sample_many(n))
            return records, steps, time.perf_counter() - t0, st
        records, steps = run_batch(
            self.local, self.env, self.sampler.sample_many(n), generator=self.gen, loss_cfg=self.spec.loss,
            rollout_steps=self.spec.rollout_steps, update=update if self.trainable else None,
            before_rollout=sync if self.trainable else None, sequence=self.spec.sequence_learning,
        )
        return records, steps, time.perf_counter() - t0, st


def _reconstructed() -> bool:
    try:
        import ray  # lazy: ray

        with warnings.catch_warnings():  # deprecated in recent Ray, still the way to ask
            warnings.simplefilter("ignore")
            return bool(ray.get_runtime_context().was_current_actor_reconstructed)
    except Exception:  # not in an actor, or an older API
        return False
