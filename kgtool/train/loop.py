"""The training loop of one invocation: the worker pool, the logs, checkpoints and validation, the cost.

``kgtool.train.runs.train`` opens (or resumes) the run folder and hands it to :class:`TrainingRun`, whose
:meth:`TrainingRun.train` runs the worker pool (local processes or the Ray backend) until the budget is spent or an
interrupt, writing ``episodes.csv``, ``validation.csv``, ``best.json``, checkpoints and TensorBoard scalars.
"""

from __future__ import annotations

import csv
import os
import signal
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from kgtool.agents.graph_activity import dead_stage_warning, smallest_stage
from kgtool.artifacts import ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.rewards.shaping import RewardConfig
from kgtool.train.accounting import children_cpu, collapse_warning, process_cpu_seconds, wilson_interval
from kgtool.train.checkpoints import CHECKPOINT_DIR, list_checkpoints, prune_checkpoints, save_checkpoint
from kgtool.train.config import TrainConfig, lr_scale
from kgtool.train.guards import NonFiniteGuard, NonFiniteWeights
from kgtool.train.inputs import TrainingInputs
from kgtool.train.local_pool import LocalWorkers
from kgtool.train.progress import TrainProgress
from kgtool.train.ray_backend import RayWorkers
from kgtool.train.run_folder import (
    EPISODE_FIELDS,
    VAL_FIELDS,
    graph_active_columns,
    read_run_json,
    session_seeds,
    train_sr_columns,
    truncate_csv,
    write_run_json,
)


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
        self._last_saved: tuple[int, bool] | None = None
        self.progress = progress
        self.torch = torch
        self.worker_pids: list[int] = []  # the local backend's worker processes (CPU accounting)
        self._worker_cpu: dict[int, float] = {}
        self._cpu0 = time.process_time()
        self._children0 = children_cpu()
        self._prior_wall = float(state.get("wall_s", 0.0))
        self._prior_cpu = float(state.get("cpu_s", 0.0))
        self._session_t0: float | None = None
        self._budget_wall_s: float | None = None  # the run's wall-clock budget (prior sessions + --minutes)

    # ----- cost so far -----
    def cost(self) -> tuple[float, float | None]:
        """(wall seconds, CPU seconds of this process and its local workers) of the run so far, all sessions.

        CPU: None with the Ray backend (its workers' time is not known here)."""
        now = time.monotonic()
        wall = self._prior_wall + (now - self._session_t0 if self._session_t0 is not None else 0.0)
        if self.backend != "local":
            return wall, None
        for pid in self.worker_pids:
            c = process_cpu_seconds(pid)
            if c is not None:
                self._worker_cpu[pid] = c
        reaped = children_cpu() - self._children0  # workers that were joined
        workers = max(sum(self._worker_cpu.values()), reaped)
        return wall, self._prior_cpu + time.process_time() - self._cpu0 + workers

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
            val_csv = self.run_dir / "validation.csv"
            if val_csv.is_file() and val_csv.read_text(encoding="utf-8").split("\n", 1)[0] != ",".join(VAL_FIELDS):
                truncate_csv(val_csv, VAL_FIELDS, 10**15)  # a run from before the cost columns
            wall, cpu = self.cost()
            with open(val_csv, "a", newline="", encoding="utf-8") as fh:
                w = csv.DictWriter(fh, fieldnames=VAL_FIELDS)
                if fh.tell() == 0:
                    w.writeheader()
                w.writerow({"episode": self.episodes, "sr": f"{val['sr']:.4f}", "spl": f"{val['spl']:.4f}",
                            "length": f"{val['length']:.2f}", "reward": f"{val['reward']:.4f}",
                            "episodes": val["episodes"], "checkpoint": path.name, "best": int(is_best),
                            "frames": self.frames, "wall_s": f"{wall:.1f}",
                            "cpu_s": "" if cpu is None else f"{cpu:.1f}", **train_sr_columns(val),
                            **graph_active_columns(val)})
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

    def _start_pool(self, budget: int | None, seeds: list[int]) -> Any:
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

    def _loop(self, pool: Any, budget: int | None) -> tuple[str, int, float]:
        cfg = self.cfg
        assert cfg.lr is not None  # TrainConfig fills in the model's default
        prog = TrainProgress(self.progress, budget, cfg.minutes, self.episodes)
        csv_path = self.run_dir / "episodes.csv"
        new_file = not csv_path.is_file()
        fh = open(csv_path, "a", newline="", encoding="utf-8")
        writer = csv.DictWriter(fh, fieldnames=EPISODE_FIELDS)
        if new_file:
            writer.writeheader()
        tb = self._tensorboard()
        prior_wall = float(self.state.get("wall_s", 0.0))
        t0 = time.monotonic()
        start_ep, start_frames = self.episodes, self.frames
        last_ckpt_t, last_ckpt_ep = t0, self.episodes
        recent_s: deque = deque(maxlen=200)
        recent_r: deque = deque(maxlen=200)
        rate_t, rate_ep, rate_fr = t0, self.episodes, self.frames
        eps_rate = fps_rate = 0.0
        lr_t = t0 - 1.0  # the schedule moves the learning rate once a second
        self._budget_wall_s = prior_wall + cfg.minutes * 60 if cfg.minutes is not None else None
        errors: list[str] = []
        diverged: list[str] = []  # NonFiniteWeights of the workers (their own message kind)
        interrupted = False
        self._session_t0 = t0
        try:
            if cfg.lr_schedule != "constant":  # resumed mid-budget: the first updates already take their rate
                pool.set_lr(cfg.lr * lr_scale(cfg.lr_schedule, self._budget_progress(prior_wall)))
            started = True
            try:
                pool.start()
            except KeyboardInterrupt:  # the workers were still starting: no loop, close() stops those started
                started, interrupted = False, True
                prog.log("interrupted while the workers started: stopping them and writing a checkpoint ...")
            self.worker_pids = [p.pid for p in getattr(pool, "procs", []) if p.pid is not None]
            while started and pool.running:
                try:
                    msg = pool.poll(0.25)
                    now = time.monotonic()
                    if msg is not None:
                        kind, rank, body, steps, _dt = msg
                        if kind == "error":
                            errors.append(f"worker {rank}: {body}")
                            pool.stop()
                        elif kind == "diverged":
                            diverged.append(body)
                            pool.stop()
                        elif kind == "fatal":  # the pool's own words, e.g. a worker process that died
                            errors.append(body)
                            pool.stop()
                        elif kind == "log":
                            prog.log(body)
                        elif kind == "skipped":  # a worker's update with a non-finite gradient, not applied
                            self._note_skipped(prog, rank, body)
                        elif kind == "scalars":
                            if tb is not None:
                                for tag, value in body.items():
                                    tb.add_scalar(tag, value, self.episodes)
                        elif kind == "episodes":
                            for rec in body:
                                self.episodes += 1
                                self.frames += rec["length"]
                                recent_s.append(rec["success"])
                                recent_r.append(rec["reward"])
                                writer.writerow({
                                    "episode": self.episodes, "worker": rank, "room": rec["room"],
                                    "floorplan": rec["floorplan"], "target": self.inputs.types[rec["target"]],
                                    "start": rec["start"], "success": int(rec["success"]), "length": rec["length"],
                                    "optimal_length": rec["optimal_length"], "spl": f"{rec['spl']:.4f}",
                                    "reward": f"{rec['reward']:.4f}", "frames": self.frames,
                                    "wall_s": f"{prior_wall + now - t0:.2f}",
                                })
                            fh.flush()
                            self.guard.check(self.model, self.optimizer, self.episodes, force=False)
                            if tb is not None and body:
                                tb.add_scalar("train/success", float(np.mean([r["success"] for r in body])),
                                              self.episodes)
                                tb.add_scalar("train/reward", float(np.mean([r["reward"] for r in body])),
                                              self.episodes)
                                tb.add_scalar("train/length", float(np.mean([r["length"] for r in body])),
                                              self.episodes)
                                tb.add_scalar("train/success_moving", float(np.mean(recent_s)), self.episodes)
                    if now - rate_t >= 5.0:
                        eps_rate = (self.episodes - rate_ep) / (now - rate_t)
                        fps_rate = (self.frames - rate_fr) / (now - rate_t)
                        if tb is not None:
                            tb.add_scalar("throughput/episodes_per_s", eps_rate, self.episodes)
                            tb.add_scalar("throughput/frames_per_s", fps_rate, self.episodes)
                        rate_t, rate_ep, rate_fr = now, self.episodes, self.frames
                    elif now - t0 > 0.5 and eps_rate == 0.0:
                        eps_rate = (self.episodes - start_ep) / (now - t0)
                        fps_rate = (self.frames - start_frames) / (now - t0)
                    if cfg.minutes is not None and now - t0 >= cfg.minutes * 60:
                        pool.stop()
                    if cfg.lr_schedule != "constant" and now - lr_t >= 1.0:
                        lr_now = cfg.lr * lr_scale(cfg.lr_schedule, self._budget_progress(prior_wall + now - t0))
                        pool.set_lr(lr_now)
                        lr_t = now
                        if tb is not None:
                            tb.add_scalar("train/lr", lr_now, self.episodes)
                    if not pool.stopping and (self.episodes - last_ckpt_ep >= cfg.checkpoint_every
                                              or now - last_ckpt_t >= cfg.checkpoint_minutes * 60):
                        pool.sync()  # the ray backend: the parameter server's weights and Adam state
                        path = self.checkpoint()
                        self._log_validation(tb, prog, path)
                        last_ckpt_t, last_ckpt_ep = time.monotonic(), self.episodes
                        self.state["wall_s"] = prior_wall + time.monotonic() - t0
                        cpu_now = self.cost()[1]
                        if cpu_now is not None:
                            self.state["cpu_s"] = cpu_now
                        write_run_json(self.run_dir / "state.json", self.state)
                    sr = float(np.mean(recent_s)) if recent_s else 0.0
                    rw = float(np.mean(recent_r)) if recent_r else 0.0
                    prog.update(f"{self.episodes:,} ep  {self.frames:,} frames  {eps_rate:.1f} ep/s  "
                                f"{fps_rate:.0f} fps  SR(200) {sr:.1%}  reward {rw:+.2f}", self.episodes, now - t0)
                except KeyboardInterrupt:
                    if not interrupted:
                        interrupted = True
                        prog.log("interrupted: stopping the workers and writing a checkpoint ...")
                    pool.stop()
        finally:
            pool.close()  # stops the workers (the ray backend: syncs the model first)
            fh.close()
            prog.stop()
        wall = time.monotonic() - t0
        total_wall, total_cpu = self.cost()
        self.state["wall_s"] = prior_wall + wall
        if total_cpu is not None:
            self.state["cpu_s"] = total_cpu
        if errors or diverged:
            self.checkpoint(validate=False)  # finite: a worker never applies a non-finite gradient
            self.state["status"] = "diverged" if diverged else "crashed"
            write_run_json(self.run_dir / "state.json", self.state)
            if diverged:
                raise NonFiniteWeights(f"{diverged[0]} at episode {self.episodes:,}; the run stopped with a last "
                                       f"finite checkpoint; try a smaller --lr, then `kgtool train --resume "
                                       f"{self.cfg.run_name}` continues from it")
            raise RuntimeError("; ".join(errors[:3]) + f" (run kept in {self.run_dir}; --resume continues it)")
        if self._last_saved != (self.episodes, True):
            path = self.checkpoint()
            self._log_validation(tb, prog, path)
            cpu_now = self.cost()[1]  # the run's CPU seconds count its final validation too
            if cpu_now is not None:
                self.state["cpu_s"] = cpu_now
        if tb is not None:
            tb.close()
        cpu_split = {}
        if self.backend == "local":  # where this session's CPU went: the main process (logs, validation), workers
            main_s = time.process_time() - self._cpu0
            cpu_split = {"main_cpu_s": round(main_s, 2), "validation_cpu_s": round(self.validator.cpu_s, 2),
                         "workers_cpu_s": round(max(sum(self._worker_cpu.values()), children_cpu() - self._children0),
                                                2)}
        self.state["sessions"][-1].update(end_episode=self.episodes, wall_s=wall, **cpu_split, **pool.summary())
        write_run_json(self.run_dir / "state.json", self.state)
        return ("interrupted" if interrupted else "finished"), self.episodes - start_ep, wall

    def _note_skipped(self, prog: Any, rank: int, what: str) -> None:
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

    def _tensorboard(self):
        try:
            from torch.utils.tensorboard import SummaryWriter  # lazy: torch
        except ImportError:  # pragma: no cover - tensorboard is a dependency
            return None
        return SummaryWriter(str(self.run_dir / "tensorboard"), purge_step=self.episodes or None)

    def _log_validation(self, tb, prog, path: Path) -> None:
        v = self.last_validation
        if v is None or v.get("episodes_trained") != self.episodes:
            return
        if tb is not None:
            tb.add_scalar("val/sr", v["sr"], self.episodes)
            tb.add_scalar("val/spl", v["spl"], self.episodes)
        lo, hi = wilson_interval(v["sr"], v["episodes"])
        tr = f"  training floorplans SR {v['train_floorplans']['sr']:.1%}" if v.get("train_floorplans") else ""
        low = smallest_stage(v.get("graph_activity") or {})
        graph = f"  graph active {low[1]:.1%} ({low[0]})" if low else ""
        if low and tb is not None:
            tb.add_scalar("val/graph_active", low[1], self.episodes)
        prog.log(f"validation at {self.episodes:,} episodes: SR {v['sr']:.1%} [{lo:.1%}, {hi:.1%}]  "
                 f"SPL {v['spl']:.1%}{tr}{graph}  ({path.name})")
        dead = dead_stage_warning(v.get("graph_activity") or {}, self.episodes, self.cfg.graph_unit)
        if dead and any(w.startswith("warning: graph stage ") for w in self.warnings):
            dead = None  # said once per session; validation.csv keeps every figure
        for warning in (collapse_warning(self.best, v, self.episodes), dead):
            if warning:
                prog.log(warning)
                self.warnings.append(warning)


def _raise_interrupt(signum, frame):  # SIGTERM -> the same clean stop as Ctrl-C
    raise KeyboardInterrupt
