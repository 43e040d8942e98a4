"""The contract between the training loop and a worker pool: the messages workers send, and :class:`WorkerPool`.

The loop (:meth:`kgtool.train.loop.TrainingRun.train`) drives a pool through :class:`WorkerPool` and reads one
message at a time from :meth:`WorkerPool.poll`. Two pools implement it: ``kgtool.train.local_pool.LocalWorkers``
(worker processes on this machine, whose messages cross a ``multiprocessing`` queue, so every message pickles)
and ``kgtool.train.ray_backend.RayWorkers`` (Ray actors).

``rank`` is the worker that a message is about, or -1 for the pool itself (the Ray parameter server, say).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, TypeAlias


@dataclass(frozen=True)
class Episodes:
    """A batch of finished episodes: one record per episode (``kgtool.train.rollout.run_batch``'s records), the
    environment steps the batch took and its wall seconds."""

    rank: int
    records: list[dict[str, Any]]
    steps: int
    wall_s: float


@dataclass(frozen=True)
class Skipped:
    """An update the worker did not apply, its gradient not finite (``what``: which parameters, the loss)."""

    rank: int
    what: str


@dataclass(frozen=True)
class Diverged:
    """The worker stopped on ``kgtool.train.guards.NonFiniteWeights``: the run stops as diverged."""

    rank: int
    text: str


@dataclass(frozen=True)
class WorkerError:
    """The worker stopped on any other exception (``text``: its one line): the run stops as crashed."""

    rank: int
    text: str


@dataclass(frozen=True)
class Fatal:
    """The pool's own words for a failure that stops the run (a worker process that died, say)."""

    rank: int
    text: str


@dataclass(frozen=True)
class Log:
    """A line for the progress display (a Ray worker restarted, stale gradients dropped)."""

    rank: int
    text: str


@dataclass(frozen=True)
class Scalars:
    """TensorBoard scalars by tag, recorded at the run's current episode count."""

    rank: int
    values: dict[str, float]


@dataclass(frozen=True)
class Exit:
    """The worker's last message: its process is ending."""

    rank: int


Message: TypeAlias = Episodes | Skipped | Diverged | WorkerError | Fatal | Log | Scalars | Exit
"""Every message a worker pool hands the loop."""


class WorkerPool(Protocol):
    """A pool of workers training the run's model until its budget is claimed or it is told to stop."""

    def start(self) -> None:
        """Start the workers (a Ctrl-C meanwhile propagates; :meth:`close` then stops those started)."""

    @property
    def running(self) -> bool:
        """True while a worker may still send a message."""

    @property
    def stopping(self) -> bool:
        """True once :meth:`stop` was called (or the pool stopped itself on a failure)."""

    def stop(self) -> None:
        """Ask the workers to stop after their current batch; :meth:`poll` goes on until :attr:`running` ends."""

    def poll(self, timeout: float) -> Message | None:
        """The next message, waiting up to about ``timeout`` seconds; None when there is none yet."""

    def set_lr(self, lr: float) -> None:
        """The learning rate of the workers' next updates (the run's schedule)."""

    def sync(self) -> None:
        """Bring the run's model and optimiser up to date with the workers' before a checkpoint."""

    def close(self) -> None:
        """Stop and release every worker (after the loop, however it ended); may :meth:`sync` first."""

    def pids(self) -> list[int]:
        """The pids of the workers' processes on this machine (their CPU seconds count in the run's cost)."""

    def summary(self) -> dict[str, Any]:
        """Extra fields of the session's record in ``state.json`` (the Ray backend's counts)."""
