"""The local backend's worker pool: ``cfg.workers`` processes (torch.multiprocessing) training one shared model."""

from __future__ import annotations

import queue as queue_mod
from typing import Any

from kgtool.train.pool import Exit, Fatal, Message


class LocalWorkers:
    """The local backend: ``cfg.workers`` processes (torch.multiprocessing) updating the shared model (Hogwild).

    A ``kgtool.train.pool.WorkerPool``; the workers (``kgtool.train.a3c.worker_main``) send their messages through
    one queue. ``kgtool.train.ray_backend.RayWorkers`` is the other implementation.
    """

    def __init__(self, run: Any, spec: Any, budget: int | None):
        """``run``: the training run (``kgtool.train.loop.TrainingRun``: its config, model, optimiser, episodes)."""
        import torch.multiprocessing as mp  # lazy: torch

        from kgtool.train.a3c import worker_main  # lazy: torch

        ctx = mp.get_context(run.cfg.start_method)
        self.q = ctx.Queue()
        self.stop_event = ctx.Event()
        self.claimed = ctx.Value("q", run.episodes)
        self.lr = ctx.Value("d", float(run.cfg.lr))
        self.procs = [ctx.Process(target=worker_main, args=(k, spec, run.model, run.optimizer, self.claimed, budget,
                                                            self.q, self.stop_event, self.lr),
                                  daemon=True, name=f"kgtool-a3c-{k}") for k in range(run.cfg.workers)]
        self.exited: set[int] = set()

    def start(self) -> None:
        for p in self.procs:
            p.start()

    @property
    def running(self) -> bool:
        return len(self.exited) < len(self.procs)

    @property
    def stopping(self) -> bool:
        return self.stop_event.is_set()

    def stop(self) -> None:
        self.stop_event.set()

    def poll(self, timeout: float) -> Message | None:
        msg: Message | None
        try:
            msg = self.q.get(timeout=timeout)
        except queue_mod.Empty:
            msg = None
            for k, p in enumerate(self.procs):
                if k not in self.exited and p.exitcode is not None and not p.is_alive():
                    # an exit message may still be in the queue; give it a moment
                    try:
                        msg = self.q.get(timeout=1.0)
                    except queue_mod.Empty:
                        self.exited.add(k)
                        if p.exitcode != 0:
                            self.stop_event.set()
                            return Fatal(k, f"worker {k} died (exit code {p.exitcode})")
                    break
        if isinstance(msg, Exit):
            self.exited.add(msg.rank)
        return msg

    def set_lr(self, lr: float) -> None:
        """The learning rate of the workers' next updates."""
        self.lr.value = float(lr)

    def sync(self) -> None:
        """Nothing to do: the workers update the run's model in shared memory."""

    def close(self) -> None:
        self.stop_event.set()
        for p in self.procs:
            if p.pid is None:  # never started (Ctrl-C while the pool started)
                continue
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()

    def pids(self) -> list[int]:
        """The worker processes started so far."""
        return [p.pid for p in self.procs if p.pid is not None]

    def summary(self) -> dict[str, Any]:
        return {}
