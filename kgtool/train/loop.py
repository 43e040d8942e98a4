"""The training loop of one invocation: the worker pool, the logs, checkpoints and validation, the cost.

``kgtool.train.runs.train`` opens (or resumes) the run folder and hands it to :class:`TrainingRun`, whose
:meth:`TrainingRun.train` runs the worker pool (local processes or the Ray backend) until the budget is spent or an
interrupt, writing ``episodes.csv``, ``validation.csv``, ``best.json``, checkpoints and TensorBoard scalars.
"""

from __future__ import annotations

import os
import signal
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from kgtool.agents.graph_activity import dead_stage_warning, smallest_stage
from kgtool.artifacts import ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.rewards.shaping import RewardConfig
from kgtool.train.accounting import RunCost, collapse_warning, wilson_interval
from kgtool.train.checkpoints import CHECKPOINT_DIR, list_checkpoints, prune_checkpoints, save_checkpoint
from kgtool.train.config import TrainConfig, lr_scale
from kgtool.train.guards import NonFiniteGuard, NonFiniteWeights
from kgtool.train.inputs import TrainingInputs
from kgtool.train.local_pool import LocalWorkers
from kgtool.train.pool import Diverged, Episodes, Exit, Fatal, Log, Message, Scalars, Skipped, WorkerError, WorkerPool
from kgtool.train.progress import TrainProgress
from kgtool.train.ray_backend import RayWorkers
from kgtool.train.recorder import Recorder
from kgtool.train.run_folder import read_run_json, session_seeds, write_run_json


class TrainingRun:
    """State of one training invocation (the main process): the run folder, the model and its optimiser, the
    budget and the worker pool; :meth:`train` runs it. Built by ``kgtool.train.runs.train``."""

    backend: str = "local"  # "local" (worker processes) or "ray" (kgtool.train.ray_backend)
    ray_options: Any = None  # kgtool.train.ray_connect.RayOptions for the ray backend

    def __init__(self, store: ArtifactStore, cfg: TrainConfig, inputs: TrainingInputs, run_dir: Path,
                 state: dict[str, Any], checkpoint: dict[str, Any] | None, progress: bool, params: dict[str, Any]):
        import torch  # lazy: torch

        from kgtool.agents.observation import cosine_matrix  # lazy: torch
        from kgtool.agents.registry import make_model, model_spec  # lazy: torch
        from kgtool.train.a3c import LossConfig, SharedAdam, has_parameters  # lazy: torch
        from kgtool.train.validation import Validator  # lazy: torch

        self.store, self.cfg, self.inputs, self.run_dir, self.state = store, cfg, inputs, run_dir, state
        self.params = params
        self.spec = model_spec(cfg.model)
        self.model_inputs = inputs.model_inputs_for(cfg)
        torch.manual_seed(cfg.seed)  # the initial weights follow --seed (a resume loads them from its checkpoint)
        self.model = make_model(cfg.model, **self.model_inputs)
        self.trainable = has_parameters(self.model)
        assert cfg.lr is not None  # TrainConfig fills in the model's default
        self.optimizer = SharedAdam(self.model.parameters(), lr=cfg.lr, amsgrad=cfg.amsgrad) if self.trainable else None
        self.episodes = 0
        self.frames = 0
        if checkpoint is not None:
            try:
                self.model.load_state_dict(checkpoint["model_state"])
                if self.optimizer is not None and checkpoint.get("optimizer_state"):
                    self.optimizer.load_state_dict(checkpoint["optimizer_state"])
            except (RuntimeError, KeyError, ValueError) as exc:
                raise KgtoolError(f"{checkpoint.get('_path')}: checkpoint does not fit the run's model "
                                  f"({exc})") from None
            self.episodes = int(checkpoint["episodes"])
            self.frames = int(checkpoint.get("frames", 0))
        self.model.share_memory()
        if self.optimizer is not None:
            self.optimizer.share_memory()
        self.cosine = cosine_matrix(inputs.word_vectors)
        self.reward = RewardConfig(cfg.target_reward, cfg.step_penalty, cfg.partial_scale, partial=cfg.partial_reward)
        self.loss = LossConfig(cfg.gamma, cfg.tau, cfg.entropy_coef, cfg.value_loss_coef)
        self.validator = Validator(inputs, self.cosine, self.reward, cfg)  # validation (and training) floorplans
        self.eval_model = make_model(cfg.model, **self.model_inputs)
        best_path = run_dir / "best.json"
        self.best: dict[str, Any] | None = read_run_json(best_path) if best_path.is_file() else None
        self.last_validation: dict[str, Any] | None = None
        self.warnings: list[str] = []  # validation SR falls (collapse_warning), repeated in the result
        self.guard = NonFiniteGuard(cfg.run_name, run_dir / CHECKPOINT_DIR)  # no checkpoint of NaN weights
        self.recorder = Recorder(run_dir, inputs.types)  # episodes.csv, validation.csv, TensorBoard
        self._last_saved: tuple[int, bool] | None = None
        self.progress = progress
        self.torch = torch
        self.spent = RunCost(float(state.get("wall_s", 0.0)), float(state.get("cpu_s", 0.0)))
        self._budget_wall_s: float | None = None  # the run's wall-clock budget (prior sessions + --minutes)

    # ----- cost so far -----
    def cost(self) -> tuple[float, float | None]:
        """(wall seconds, CPU seconds of this process and its local workers) of the run so far, all sessions.

        CPU: None with the Ray backend (its workers' time is not known here)."""
        return self.spent.so_far(self.backend == "local")

    # ----- checkpoints and validation -----
    def payload(self, validation: dict[str, Any] | None) -> dict[str, Any]:
        return {
            "model_name": self.cfg.model,
            "model_state": {k: v.detach().clone() for k, v in self.model.state_dict().items()},
            "optimizer_state": self.optimizer.state_dict() if self.optimizer is not None else None,
            "episodes": self.episodes, "frames": self.frames, "config": self.cfg.to_dict(),
            "model_inputs": self.model_inputs,
            "observation": {"types": list(self.inputs.types), "word_vectors": self.inputs.word_vectors},
            "validation": validation,
        }

    def validate(self) -> dict[str, Any] | None:
        if not self.validator.episodes:
            return None
        self.eval_model.load_state_dict(self.model.state_dict())
        return self.validator.run(self.eval_model)  # its CPU seconds: self.validator.cpu_s

    def checkpoint(self, validate: bool = True) -> Path:
        self.guard.check(self.model, self.optimizer, self.episodes)
        val = self.validate() if validate else None
        path = save_checkpoint(self.run_dir / CHECKPOINT_DIR, self.payload(val))
        is_best = False
        if val is not None:
            key = (val["sr"], val["spl"])
            if self.best is None or key > (self.best["sr"], self.best["spl"]):
                self.best = {"checkpoint": path.name, "episodes": self.episodes, "sr": val["sr"], "spl": val["spl"],
                             "split": "val", "val_episodes": val["episodes"],
                             "sr_ci95": list(wilson_interval(val["sr"], val["episodes"]))}
                write_run_json(self.run_dir / "best.json", self.best)
                is_best = True
            self.last_validation = {"episodes_trained": self.episodes, **val}
            wall, cpu = self.cost()
            self.recorder.validation(val, episode=self.episodes, checkpoint=path.name, best=is_best, frames=self.frames,
                                     wall_s=wall, cpu_s=cpu)
        self._last_saved = (self.episodes, validate)
        protect = {self.run_dir / CHECKPOINT_DIR / self.best["checkpoint"]} if self.best else set()
        prune_checkpoints(self.run_dir / CHECKPOINT_DIR, self.cfg.keep_checkpoints, protect | {path})
        return path

    # ----- the training loop -----
    def train(self) -> tuple[str, int, float]:
        """One session of training: (status ``finished`` or ``interrupted``, episodes trained, wall seconds)."""
        cfg = self.cfg
        budget = cfg.episode_budget
        session = len(self.state.setdefault("sessions", []))
        seeds = session_seeds(cfg.seed, session, cfg.workers)
        self.state["sessions"].append({"session": session, "start_episode": self.episodes, "seeds": seeds,
                                       "workers": cfg.workers,
                                       "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                                       "pid": os.getpid(), "backend": self.backend})
        self.state["status"], self.state["pid"] = "running", os.getpid()
        write_run_json(self.run_dir / "state.json", self.state)
        old_term = None
        try:
            old_term = signal.signal(signal.SIGTERM, _raise_interrupt)
        except ValueError:  # not the main thread
            pass
        try:
            try:  # Ctrl-C or a refusal before the loop (a Ray start-up, say) never leaves the run marked running
                pool = self._start_pool(budget, seeds)
            except KeyboardInterrupt:
                self.state["sessions"][-1].update(end_episode=self.episodes, wall_s=0.0)
                return "interrupted", 0, 0.0
            except BaseException:
                self.state["status"] = "crashed"
                write_run_json(self.run_dir / "state.json", self.state)
                raise
            if pool is None:
                return "finished", 0, 0.0
            return self._loop(pool, budget)
        finally:
            if old_term is not None:
                signal.signal(signal.SIGTERM, old_term)

    def _start_pool(self, budget: int | None, seeds: list[int]) -> WorkerPool | None:
        """The first checkpoint, then the worker pool (None when the budget is already trained)."""
        from kgtool.train.a3c import WorkerSpec  # lazy: torch

        cfg = self.cfg
        assert cfg.envs_per_worker is not None  # TrainConfig fills in the model's default
        if not list_checkpoints(self.run_dir / CHECKPOINT_DIR):
            self.checkpoint(validate=False)  # a usable checkpoint from the first second
        if budget is not None and self.episodes >= budget:
            return None
        spec = WorkerSpec(cfg.model, self.model_inputs, self.inputs.train_worlds, self.cosine, self.inputs.prob_tables,
                          self.reward, tuple(r.name for r in self.inputs.rooms), cfg.max_episode_steps,
                          cfg.envs_per_worker, cfg.rollout_steps, self.loss, cfg.grad_clip, seeds,
                          cfg.sequence_learning, cfg.refill)
        if self.backend == "ray":
            return RayWorkers(self, spec, budget, self.ray_options)
        return LocalWorkers(self, spec, budget)

    def _loop(self, pool: WorkerPool, budget: int | None) -> tuple[str, int, float]:
        """Start the pool and handle its messages until it stops; then the session's end (:meth:`_end_session`)."""
        cfg = self.cfg
        assert cfg.lr is not None  # TrainConfig fills in the model's default
        s = self._open_session(budget)
        try:
            if cfg.lr_schedule != "constant":  # resumed mid-budget: the first updates already take their rate
                pool.set_lr(cfg.lr * lr_scale(cfg.lr_schedule, self._budget_progress(s.prior_wall)))
            started = True
            try:
                pool.start()
            except KeyboardInterrupt:  # the workers were still starting: no loop, close() stops those started
                started, s.interrupted = False, True
                s.prog.log("interrupted while the workers started: stopping them and writing a checkpoint ...")
            self.spent.worker_pids = pool.pids()
            while started and pool.running:
                try:
                    msg = pool.poll(0.25)
                    now = time.monotonic()
                    if msg is not None:
                        self._handle(msg, pool, s, now)
                    self._between_messages(pool, s, now)
                except KeyboardInterrupt:
                    if not s.interrupted:
                        s.interrupted = True
                        s.prog.log("interrupted: stopping the workers and writing a checkpoint ...")
                    pool.stop()
        finally:
            pool.close()  # stops the workers (the ray backend: syncs the model first)
            self.recorder.close_episodes()
            s.prog.stop()
        return self._end_session(pool, s)

    def _open_session(self, budget: int | None) -> _Session:
        """The session's progress display, logs and clocks, from now."""
        cfg = self.cfg
        prog = TrainProgress(self.progress, budget, cfg.minutes, self.episodes)
        self.recorder.open(self.episodes)
        prior_wall = float(self.state.get("wall_s", 0.0))
        t0 = time.monotonic()
        self._budget_wall_s = prior_wall + cfg.minutes * 60 if cfg.minutes is not None else None
        self.spent.session_t0 = t0
        return _Session(prog, t0, prior_wall, self.episodes, self.frames)

    def _handle(self, msg: Message, pool: WorkerPool, s: _Session, now: float) -> None:
        """One message of the pool: episodes counted and recorded, a line logged, or a failure that stops it."""
        match msg:
            case Episodes():
                self._count(msg, s, now)
            case WorkerError(rank=rank, text=text):
                s.errors.append(f"worker {rank}: {text}")
                pool.stop()
            case Diverged(text=text):
                s.diverged.append(text)
                pool.stop()
            case Fatal(text=text):  # the pool's own words, e.g. a worker process that died
                s.errors.append(text)
                pool.stop()
            case Log(text=text):
                s.prog.log(text)
            case Skipped(rank=rank, what=what):  # a worker's update with a non-finite gradient, not applied
                self._note_skipped(s.prog, rank, what)
            case Scalars(values=values):
                self.recorder.scalars(values, self.episodes)
            case Exit():  # the pool keeps count of its workers' exits
                pass

    def _count(self, msg: Episodes, s: _Session, now: float) -> None:
        """A batch of finished episodes: the run's counts, their rows of episodes.csv, the weights' check."""
        for rec in msg.records:
            self.episodes += 1
            self.frames += rec["length"]
            s.recent_s.append(rec["success"])
            s.recent_r.append(rec["reward"])
            self.recorder.episode(msg.rank, rec, self.episodes, self.frames, s.prior_wall + now - s.t0)
        self.recorder.flush()
        self.guard.check(self.model, self.optimizer, self.episodes, force=False)
        self.recorder.batch(msg.records, s.recent_s, self.episodes)

    def _between_messages(self, pool: WorkerPool, s: _Session, now: float) -> None:
        """After each poll: the throughput, the ``--minutes`` limit, the lr schedule, a checkpoint when one is
        due, the progress line."""
        cfg = self.cfg
        assert cfg.lr is not None  # TrainConfig fills in the model's default
        self._throughput(s, now)
        if cfg.minutes is not None and now - s.t0 >= cfg.minutes * 60:
            pool.stop()
        if cfg.lr_schedule != "constant" and now - s.lr_t >= 1.0:
            lr_now = cfg.lr * lr_scale(cfg.lr_schedule, self._budget_progress(s.prior_wall + now - s.t0))
            pool.set_lr(lr_now)
            s.lr_t = now
            self.recorder.scalars({"train/lr": lr_now}, self.episodes)
        if not pool.stopping and (self.episodes - s.last_ckpt_ep >= cfg.checkpoint_every
                                  or now - s.last_ckpt_t >= cfg.checkpoint_minutes * 60):
            pool.sync()  # the ray backend: the parameter server's weights and Adam state
            path = self.checkpoint()
            self._log_validation(s.prog, path)
            s.last_ckpt_t, s.last_ckpt_ep = time.monotonic(), self.episodes
            self.state["wall_s"] = s.prior_wall + time.monotonic() - s.t0
            cpu_now = self.cost()[1]
            if cpu_now is not None:
                self.state["cpu_s"] = cpu_now
            write_run_json(self.run_dir / "state.json", self.state)
        sr = float(np.mean(s.recent_s)) if s.recent_s else 0.0
        rw = float(np.mean(s.recent_r)) if s.recent_r else 0.0
        s.prog.update(f"{self.episodes:,} ep  {self.frames:,} frames  {s.eps_rate:.1f} ep/s  "
                      f"{s.fps_rate:.0f} fps  SR(200) {sr:.1%}  reward {rw:+.2f}", self.episodes, now - s.t0)

    def _throughput(self, s: _Session, now: float) -> None:
        """Episodes and frames per second: over the last 5 s, a first figure over the session after 0.5 s."""
        if now - s.rate_t >= 5.0:
            s.eps_rate = (self.episodes - s.rate_ep) / (now - s.rate_t)
            s.fps_rate = (self.frames - s.rate_fr) / (now - s.rate_t)
            self.recorder.scalars({"throughput/episodes_per_s": s.eps_rate, "throughput/frames_per_s": s.fps_rate},
                                  self.episodes)
            s.rate_t, s.rate_ep, s.rate_fr = now, self.episodes, self.frames
        elif now - s.t0 > 0.5 and s.eps_rate == 0.0:
            s.eps_rate = (self.episodes - s.start_ep) / (now - s.t0)
            s.fps_rate = (self.frames - s.start_frames) / (now - s.t0)

    def _end_session(self, pool: WorkerPool, s: _Session) -> tuple[str, int, float]:
        """After the loop: the session's cost; a worker's failure stops the run (:meth:`_stop_failed`), else a last
        validated checkpoint and the session's record; (status, episodes of the session, its wall seconds)."""
        wall = time.monotonic() - s.t0
        _, total_cpu = self.cost()
        self.state["wall_s"] = s.prior_wall + wall
        if total_cpu is not None:
            self.state["cpu_s"] = total_cpu
        if s.errors or s.diverged:
            self._stop_failed(s)
        if self._last_saved != (self.episodes, True):
            path = self.checkpoint()
            self._log_validation(s.prog, path)
            cpu_now = self.cost()[1]  # the run's CPU seconds count its final validation too
            if cpu_now is not None:
                self.state["cpu_s"] = cpu_now
        self.recorder.close()
        cpu_split = self.spent.split(self.validator.cpu_s) if self.backend == "local" else {}
        self.state["sessions"][-1].update(end_episode=self.episodes, wall_s=wall, **cpu_split, **pool.summary())
        write_run_json(self.run_dir / "state.json", self.state)
        return ("interrupted" if s.interrupted else "finished"), self.episodes - s.start_ep, wall

    def _stop_failed(self, s: _Session) -> NoReturn:
        """A worker failed: a last checkpoint, the run marked diverged or crashed, and the error that says so."""
        self.checkpoint(validate=False)  # finite: a worker never applies a non-finite gradient
        self.state["status"] = "diverged" if s.diverged else "crashed"
        write_run_json(self.run_dir / "state.json", self.state)
        if s.diverged:
            raise NonFiniteWeights(f"{s.diverged[0]} at episode {self.episodes:,}; the run stopped with a last "
                                   f"finite checkpoint; try a smaller --lr, then `kgtool train --resume "
                                   f"{self.cfg.run_name}` continues from it")
        raise RuntimeError("; ".join(s.errors[:3]) + f" (run kept in {self.run_dir}; --resume continues it)")

    def _note_skipped(self, prog: TrainProgress, rank: int, what: str) -> None:
        """Count a skipped update in the run's state; say the first and every hundredth."""
        n = self.state["skipped_updates"] = int(self.state.get("skipped_updates", 0)) + 1
        if n == 1 or n % 100 == 0:
            prog.log(f"warning: worker {rank} skipped an update at episode {self.episodes:,} ({n} so far): {what}")

    def _budget_progress(self, wall_s: float) -> float:
        """How much of the run's budget is spent (0-1): its wall clock with --minutes, else its episodes."""
        if self._budget_wall_s is not None:
            return wall_s / self._budget_wall_s if self._budget_wall_s > 0 else 1.0
        budget = self.cfg.episode_budget
        return self.episodes / budget if budget else 0.0

    def _log_validation(self, prog: TrainProgress, path: Path) -> None:
        v = self.last_validation
        if v is None or v.get("episodes_trained") != self.episodes:
            return
        self.recorder.scalars({"val/sr": v["sr"], "val/spl": v["spl"]}, self.episodes)
        lo, hi = wilson_interval(v["sr"], v["episodes"])
        tr = f"  training floorplans SR {v['train_floorplans']['sr']:.1%}" if v.get("train_floorplans") else ""
        low = smallest_stage(v.get("graph_activity") or {})
        graph = f"  graph active {low[1]:.1%} ({low[0]})" if low else ""
        if low:
            self.recorder.scalars({"val/graph_active": low[1]}, self.episodes)
        prog.log(f"validation at {self.episodes:,} episodes: SR {v['sr']:.1%} [{lo:.1%}, {hi:.1%}]  "
                 f"SPL {v['spl']:.1%}{tr}{graph}  ({path.name})")
        dead = dead_stage_warning(v.get("graph_activity") or {}, self.episodes, self.cfg.graph_unit)
        if dead and any(w.startswith("warning: graph stage ") for w in self.warnings):
            dead = None  # said once per session; validation.csv keeps every figure
        for warning in (collapse_warning(self.best, v, self.episodes), dead):
            if warning:
                prog.log(warning)
                self.warnings.append(warning)


@dataclass
class _Session:
    """The clocks and tallies of one session's loop (:meth:`TrainingRun._loop`)."""

    prog: TrainProgress
    t0: float  # time.monotonic() at the session's start
    prior_wall: float  # the run's wall seconds before this session
    start_ep: int
    start_frames: int
    recent_s: deque[bool] = field(default_factory=lambda: deque(maxlen=200))  # success of the last 200 episodes
    recent_r: deque[float] = field(default_factory=lambda: deque(maxlen=200))  # and their reward
    errors: list[str] = field(default_factory=list)  # the workers' and the pool's failures
    diverged: list[str] = field(default_factory=list)  # NonFiniteWeights of the workers
    interrupted: bool = False
    eps_rate: float = 0.0
    fps_rate: float = 0.0

    def __post_init__(self) -> None:
        self.last_ckpt_t, self.last_ckpt_ep = self.t0, self.start_ep
        self.rate_t, self.rate_ep, self.rate_fr = self.t0, self.start_ep, self.start_frames
        self.lr_t = self.t0 - 1.0  # the schedule moves the learning rate once a second


def _raise_interrupt(signum, frame):  # SIGTERM -> the same clean stop as Ctrl-C
    raise KeyboardInterrupt
