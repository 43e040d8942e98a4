"""The Ray backend of ``kgtool train``: one parameter-server actor and N rollout-worker actors.

The data flow is A3C's, carried by plain Ray actors (RLlib dropped A3C in Ray 2.9):

The actors are :mod:`kgtool.train.ray_actors`, joining Ray is :mod:`kgtool.train.ray_connect`.

* :class:`ParameterServer` holds the model and the shared Adam (``kgtool.train.optim.SharedAdam``, the same
  optimiser as the local backend). ``get_weights(known)`` hands out the weights with their version (the number
  of updates applied so far); ``apply_gradients(grads, version)`` applies one clipped gradient and returns the
  new version, or drops it when it was computed on weights more than ``max_staleness`` versions old.
* :class:`RolloutWorker` ``k`` builds its model, batched environment and task sampler with
  ``kgtool.train.a3c.worker_parts`` (the local workers' code, seeded the same way) and runs a batch of episodes
  with ``kgtool.train.rollout.run_batch``: before each rollout it pulls the weights, after it pushes the gradient.
* :class:`RayWorkers` (the driver side) is the worker pool (``kgtool.train.pool.WorkerPool``) of
  ``kgtool.train.loop.TrainingRun.train``: the same loop as the local backend writes the same ``episodes.csv``,
  TensorBoard logs, checkpoints (in the same format, on the same schedule, pulled from the parameter server
  first), validation and run artifact, so a run started on one backend resumes on the other.

Fault tolerance: a worker actor whose process dies is restarted by Ray (``max_restarts``) or, when that is
spent, replaced by the driver; the episodes of its unfinished batch go back to the budget and training goes
on. A lost parameter server is recreated from the run's latest checkpoint, so at most one checkpoint
interval of updates is lost.

Versions are plain integers, ``incarnation * VERSION_STRIDE + updates``: a recreated parameter server starts
a new range, so gradients computed on a lost server's weights count as stale and are dropped.
"""

from __future__ import annotations

import os
import sys
import time
from collections import deque
from typing import Any

from kgtool.errors import KgtoolError
from kgtool.train.checkpoints import CHECKPOINT_DIR, list_checkpoints, load_checkpoint
from kgtool.train.guards import NonFiniteWeights
from kgtool.train.pool import Diverged, Episodes, Fatal, Log, Message, Scalars, WorkerError
from kgtool.train.ray_actors import ParameterServer, RolloutWorker
from kgtool.train.ray_connect import NAMESPACE, RayOptions, connect, first_line, release, require_ray

STATS_EVERY_S = 5.0


class RayWorkers:
    """The ``kgtool.train.pool.WorkerPool`` of ``--backend ray`` (the local one: ``kgtool.train.local_pool``)."""

    backend = "ray"

    def __init__(self, run: Any, spec: Any, budget: int | None, options: RayOptions | None):
        ray = require_ray()
        self.ray = ray
        self.options = options or RayOptions()
        self.run, self.spec, self.budget = run, spec, budget
        self.n = int(run.cfg.workers)
        self.max_staleness = self.options.staleness_limit(self.n)
        connect(self.options, self.n)
        cpus = float(ray.cluster_resources().get("CPU", 0.0))
        need = self.n * self.options.worker_cpus
        if cpus < need:
            release()
            raise KgtoolError(f"the Ray cluster has {cpus:g} CPUs, {self.n} rollout workers need {need:g} "
                              "(fewer --workers, or add nodes with `ray start --address ...`)")
        self.tag = f"{run.cfg.run_name}-{os.getpid()}-{int(time.time())}"
        self.claimed = int(run.episodes)
        self.incarnation = 0
        self.lr = float(run.cfg.lr)  # the schedule's learning rate of the moment (set_lr)
        self.generation = [0] * self.n
        self.ps: Any = None  # the parameter server's Ray actor handle, once started
        self.workers: list[Any] = []
        try:  # Ctrl-C while the actors start: none of them outlives this call
            self.spec_ref = ray.put(spec)  # the worlds travel once through the object store, to every node
            self.ps = self._new_ps(*self._run_state())
            for k in range(self.n):
                self.workers.append(self._new_worker(k))
        except BaseException:
            self._kill_actors()
            raise
        self.pending: dict[Any, tuple[int, int, int]] = {}
        self.idle: set[int] = set(range(self.n))
        self.out: deque[Message] = deque()
        self._stop = False
        self.worker_failures = 0
        self.ps_restarts = 0
        self.restored_from: list[str | None] = []  # checkpoint each recreated parameter server started from
        self.totals = {"updates": 0, "pulls": 0, "pull_s": 0.0, "push_s": 0.0, "pull_bytes": 0, "push_bytes": 0,
                       "skipped_updates": 0}
        self.ps_stats: dict[str, Any] = {}  # the current parameter server's stats() at the last report
        self._prior = {"applied": 0, "dropped": 0}  # counts of parameter servers lost earlier
        self._stats_t = time.monotonic()
        self._dropped_logged = 0
        self._closed = False
        self._final = False  # the last stats report (after the last batch) is queued

    # ----- actors -----
    def _run_state(self) -> tuple[dict[str, Any], dict[str, Any] | None]:
        model_state = {k: v.detach().clone() for k, v in self.run.model.state_dict().items()}
        opt = self.run.optimizer.state_dict() if self.run.optimizer is not None else None
        return model_state, opt

    def _new_ps(self, model_state: dict[str, Any], optimizer_state: dict[str, Any] | None):
        cfg = self.run.cfg
        actor = self.ray.remote(ParameterServer).options(
            name=f"kgtool-ps-{self.tag}-{self.incarnation}", namespace=NAMESPACE, num_cpus=0, max_restarts=0)
        return actor.remote(cfg.model, self.run.model_inputs, model_state, optimizer_state,
                            self.lr, cfg.amsgrad,
                            self.max_staleness, self.incarnation)

    def _new_worker(self, k: int):
        delays = self.options.push_delay_s
        actor = self.ray.remote(RolloutWorker).options(
            name=f"kgtool-worker-{self.tag}-{k}.{self.generation[k]}", namespace=NAMESPACE,
            num_cpus=self.options.worker_cpus, max_restarts=self.options.max_restarts, max_task_retries=0)
        return actor.remote(k, self.spec_ref, float(delays[k]) if k < len(delays) else 0.0)

    # ----- the pool protocol -----
    def start(self) -> None:
        try:
            self.ray.get([w.ping.remote() for w in self.workers] + [self.ps.ping.remote()], timeout=300)
        except self.ray.exceptions.GetTimeoutError:
            raise KgtoolError("the Ray cluster did not start the rollout workers within 5 minutes") from None
        except self.ray.exceptions.RayError as exc:
            raise KgtoolError(f"the Ray actors failed to start ({first_line(exc)})") from None

    @property
    def running(self) -> bool:
        return bool(self.pending or self.out or not self._final)

    @property
    def stopping(self) -> bool:
        return self._stop

    def stop(self) -> None:
        self._stop = True

    def set_lr(self, lr: float) -> None:
        """The parameter server's learning rate from now on (a lost server's successor starts from ``lr``)."""
        self.lr = float(lr)
        try:
            self.ps.set_lr.remote(self.lr)
        except self.ray.exceptions.RayError:  # a lost server is recreated by poll(), with self.lr
            pass

    def _left(self) -> int:
        return 1 << 62 if self.budget is None else max(0, self.budget - self.claimed)

    def _fill(self) -> None:
        if self._stop:
            return
        for k in sorted(self.idle):
            n = min(self.run.cfg.envs_per_worker, self._left())
            if n <= 0:
                return
            self.claimed += n
            ref = self.workers[k].run.remote(self.ps, n)
            self.pending[ref] = (k, n, self.incarnation)
            self.idle.discard(k)

    def poll(self, timeout: float) -> Message | None:
        if self.out:
            return self.out.popleft()
        self._fill()
        if self.pending:
            ready, _ = self.ray.wait(list(self.pending), num_returns=1, timeout=timeout)
            if ready:
                self._collect(ready[0])
        if not self.pending and (self._stop or self._left() == 0) and not self._final:
            self._final = True
            self._report()  # the session's final counts reach the logs too
        elif time.monotonic() - self._stats_t >= STATS_EVERY_S:
            self._report()
        return self.out.popleft() if self.out else None

    def _collect(self, ref: Any) -> None:
        ex = self.ray.exceptions
        k, n, incarnation = self.pending.pop(ref)
        try:
            records, steps, dt, st = self.ray.get(ref)
        except ex.RayTaskError as exc:  # first: Ray makes it an instance of its cause's class too
            cause = getattr(exc, "cause", None)
            if isinstance(cause, ex.RayActorError):  # the parameter server died under the worker
                self.claimed -= n
                self.idle.add(k)
                if incarnation == self.incarnation:
                    self._recover_ps(cause)
                return
            self.idle.add(k)
            self._stop = True
            if isinstance(cause, NonFiniteWeights):  # the main process stops the run as diverged
                self.out.append(Diverged(k, str(cause)))
            else:
                text = first_line(cause) if isinstance(cause, BaseException) else first_line(exc)
                self.out.append(WorkerError(k, text))
            return
        except ex.RayActorError as exc:  # the worker's process died (killed, node lost, out of memory)
            self.claimed -= n
            self._recover_worker(k, exc)
            return
        self.idle.add(k)
        for key in self.totals:
            self.totals[key] += st.get(key, 0)
        self.out.append(Episodes(k, records, steps, dt))

    def _recover_worker(self, k: int, exc: BaseException) -> None:
        ex = self.ray.exceptions
        self.worker_failures += 1
        reason = type(exc).__name__
        if self.worker_failures > self.options.max_restarts * self.n + self.n:
            self._stop = True
            self.out.append(Fatal(k, f"rollout worker {k} died ({reason}); {self.worker_failures} worker "
                                  "failures in this session, giving up"))
            return
        try:
            self.ray.get(self.workers[k].ping.remote(), timeout=120)
            how = "restarted by Ray"
        except (ex.RayActorError, ex.GetTimeoutError):
            try:
                self.ray.kill(self.workers[k], no_restart=True)
            except Exception:  # already gone
                pass
            self.generation[k] += 1
            self.workers[k] = self._new_worker(k)
            how = "replaced by a new actor"
        self.idle.add(k)
        self.out.append(Log(k, f"ray: rollout worker {k} died ({reason}); {how}, training goes on"))

    def _recover_ps(self, exc: BaseException) -> None:
        ex = self.ray.exceptions
        try:
            self.ray.get(self.ps.ping.remote(), timeout=30)
            return  # alive after all
        except (ex.RayActorError, ex.GetTimeoutError):
            pass
        self.ps_restarts += 1
        if self.ps_restarts > self.options.max_restarts:
            self._stop = True
            self.out.append(Fatal(-1, f"the parameter server died {self.ps_restarts} times "
                                      f"({type(exc).__name__}); giving up"))
            return
        found = list_checkpoints(self.run.run_dir / CHECKPOINT_DIR)
        source = "the start of this session"
        if found:
            data = load_checkpoint(found[-1][1])
            self.run.model.load_state_dict(data["model_state"])
            if self.run.optimizer is not None and data.get("optimizer_state"):
                self.run.optimizer.load_state_dict(data["optimizer_state"])
            source = f"{found[-1][1].name} ({int(data['episodes']):,} episodes)"
        self.restored_from.append(found[-1][1].name if found else None)
        self.incarnation += 1
        for key in self._prior:
            self._prior[key] += int(self.ps_stats.get(key, 0))
        self.ps_stats = {}
        self.ps = self._new_ps(*self._run_state())
        self.out.append(Log(-1, f"ray: parameter server lost ({type(exc).__name__}); recreated from {source}, "
                                "the updates since are lost, training goes on"))

    def _report(self) -> None:
        self._stats_t = time.monotonic()
        try:
            s = self.ray.get(self.ps.stats.remote(), timeout=30)
        except (self.ray.exceptions.RayActorError, self.ray.exceptions.GetTimeoutError):
            return  # a lost server is noticed (and recreated) through the workers' failing batches
        self.ps_stats = s
        dropped = self._dropped()
        u = max(1, self.totals["updates"])
        self.out.append(Scalars(-1, {
            "ray/stale_dropped": dropped, "ray/updates_applied": int(s["applied"]) + self._prior["applied"],
            "ray/staleness_mean": float(s["staleness_mean"]),
            "ray/pull_ms": 1000.0 * self.totals["pull_s"] / max(1, self.totals["pulls"]),
            "ray/push_ms": 1000.0 * self.totals["push_s"] / u,
        }))
        if dropped > self._dropped_logged:
            self.out.append(Log(-1, f"ray: dropped {dropped - self._dropped_logged} stale gradient(s) computed on "
                                    f"weights more than {self.max_staleness} versions old ({dropped} so far)"))
            self._dropped_logged = dropped

    def _dropped(self) -> int:
        return int(self.ps_stats.get("dropped", 0)) + self._prior["dropped"]

    def sync(self) -> None:
        """Pull the parameter server's weights and Adam state into the run's model (before a checkpoint)."""
        ex = self.ray.exceptions
        try:
            state, opt, _version = self.ray.get(self.ps.get_state.remote(), timeout=300)
        except (ex.RayActorError, ex.GetTimeoutError) as exc:
            self._recover_ps(exc)  # the run's model now holds the latest checkpoint
            return
        self.run.model.load_state_dict(state)
        if self.run.optimizer is not None and opt is not None:
            self.run.optimizer.load_state_dict(opt)

    def pids(self) -> list[int]:
        """None here: the actors' processes are Ray's, their CPU seconds not counted (``TrainingRun.cost``)."""
        return []

    def summary(self) -> dict[str, Any]:
        s = self.ps_stats
        u = max(1, self.totals["updates"])
        dropped = self._dropped()
        return {"ray": {
            "address": self.options.address or "local", "max_staleness": self.max_staleness,
            "updates_applied": int(s.get("applied", 0)) + self._prior["applied"], "stale_dropped": dropped,
            "staleness_mean": round(float(s.get("staleness_mean", 0.0)), 3),
            "staleness_max": int(s.get("staleness_max", 0)),
            "worker_failures": self.worker_failures, "ps_restarts": self.ps_restarts,
            "ps_restored_from": list(self.restored_from),
            "pull_ms": round(1000.0 * self.totals["pull_s"] / max(1, self.totals["pulls"]), 3),
            "push_ms": round(1000.0 * self.totals["push_s"] / u, 3),
            "bytes_per_update": int((self.totals["pull_bytes"] + self.totals["push_bytes"]) / u),
            "skipped_updates": int(self.totals["skipped_updates"]),  # non-finite gradients, never pushed
        }}

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop = True
        try:
            for ref in list(self.pending):  # left only when the loop ended on an exception: dropped
                try:
                    self.ray.cancel(ref, force=False)
                except Exception:  # finished or gone meanwhile
                    pass
            self.pending.clear()
            if not self._final:
                self._report()
            self.sync()
            r = self.summary()["ray"]
            if self.run.progress:
                print(f"ray: {r['updates_applied']:,} updates applied, {r['stale_dropped']:,} stale gradient(s) "
                      f"dropped (> {self.max_staleness} versions), {r['worker_failures']} worker failure(s), "
                      f"{r['ps_restarts']} parameter-server restart(s)", file=sys.stderr)
        finally:
            self._kill_actors()

    def _kill_actors(self) -> None:
        """Kill the parameter server and the workers started so far, then leave Ray (see ``release``)."""
        for actor in [*self.workers, self.ps]:
            if actor is None:
                continue
            try:
                self.ray.kill(actor, no_restart=True)
            except Exception:  # already gone
                pass
        release()
