"""A training run: the A3C workers, budgets, logs, checkpoints, validation and the run artifact.

Life of a run folder (``<out>/runs/<name>/``):

* while it trains, everything lives in ``<name>/.inprogress/``: ``config.json``, ``state.json`` (status
  ``running``, the pid, the upstream artifact versions, one entry per session with its worker seeds),
  ``checkpoints/``, ``episodes.csv``, ``validation.csv``, ``best.json``, ``tensorboard/``. The folder is
  hidden, so it is never mistaken for a version;
* when the budget is reached it becomes the finished version ``<name>/vN`` by one rename through the
  artifact store (manifest with status ``finished``, ``learning_curve.png`` added). A finished version is
  never modified;
* on Ctrl-C / SIGTERM (after a last checkpoint) it stays ``.inprogress`` with status ``interrupted``, so a
  short interrupted session never becomes the latest ``runs/<name>`` that ``kgtool eval --run <name>``
  would pick; ``--resume <name>`` continues it, ``--resume <name> --finish`` makes it a version as it is
  (status ``interrupted``), when asked for;
* after a crash or SIGKILL the ``.inprogress`` folder stays too; ``--resume <name>`` continues it from its
  last checkpoint (rows of the logs after that checkpoint are dropped, so nothing is counted twice);
* ``--resume <name>/vN`` (or a finished name) continues a finished version into a new version.
"""

from __future__ import annotations

import csv
import json
import math
import os
import queue as queue_mod
import shutil
import signal
import socket
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.console import ProgressDisplay, reusing_message
from kgtool.errors import KgtoolError
from kgtool.train.checkpoints import (
    CHECKPOINT_DIR, list_checkpoints, load_checkpoint, prune_checkpoints, save_checkpoint,
)
from kgtool.train.config import TrainConfig
from kgtool.train.config import refuse_fixed_on_resume
from kgtool.train.inputs import TrainingInputs, resolve_inputs

STAGE = "runs"
INPROGRESS = ".inprogress"
EPISODE_FIELDS = ["episode", "worker", "room", "floorplan", "target", "start", "success", "length",
                  "optimal_length", "spl", "reward", "frames", "wall_s"]
VAL_FIELDS = ["episode", "sr", "spl", "length", "reward", "episodes", "checkpoint", "best", "frames", "wall_s",
              "cpu_s"]


def wilson_interval(rate: float, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval (95 % by default) of a success rate measured on ``n`` episodes."""
    if n <= 0:
        return 0.0, 1.0
    centre = (rate + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(rate * (1 - rate) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def _children_cpu() -> float:
    import resource

    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def process_cpu_seconds(pid: int) -> float | None:
    """User + system CPU seconds of a live process (Linux /proc), None where it cannot be read."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


@dataclass
class TrainResult:
    """What a training invocation produced."""

    artifact: Artifact | None  # the finished version (None while the run stays in progress)
    run_dir: Path
    status: str  # finished | interrupted | reused
    episodes: int  # total episodes trained by the run
    frames: int
    session_episodes: int
    wall_s: float
    best: dict[str, Any] | None = None
    validation: dict[str, Any] | None = None
    messages: list[str] = field(default_factory=list)

    @property
    def reused(self) -> bool:
        return self.status == "reused"


def _pid_alive(pid: int) -> bool:
    if pid <= 0 or pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise KgtoolError(f"{path}: unreadable run state ({exc})") from None


def _write_json(path: Path, data: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _truncate_csv(path: Path, fields: list[str], max_episode: int) -> None:
    """Keep the header and the rows whose episode is <= max_episode."""
    if not path.is_file():
        return
    with open(path, newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.DictReader(fh) if r.get("episode", "").isdigit() and int(r["episode"]) <= max_episode]
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)


def _upstream_refs(upstream: list[dict[str, Any]]) -> dict[str, Any]:
    refs: dict[str, Any] = {"m": {}}
    for u in upstream:
        ref = f"{u['name']}/v{u['version']}"
        if u["stage"] == "m":
            refs["m"][u["name"]] = ref
        else:
            refs[u["stage"]] = ref
    return refs


def _session_seeds(seed: int, session: int, workers: int) -> list[int]:
    ss = np.random.SeedSequence([int(seed), int(session)])
    return [int(s) for s in ss.generate_state(workers, dtype=np.uint32)]


# ----------------------------------------------------------------------------------------------- progress
class _Progress:
    def __init__(self, enabled: bool, total: int | None, minutes: float | None, start: int):
        self.enabled = enabled
        self.by_time = total is None
        self.total = float(minutes * 60) if self.by_time else float(total)
        self._p = ProgressDisplay(enabled).__enter__()  # a bar on a terminal, one summary line a minute in a log
        self._p.interval_s = 60.0
        self._task = self._p.task("train", self.total, completed=0 if self.by_time else start,
                                  unit="s" if self.by_time else "episodes", detail="starting")

    def update(self, text: str, episodes: int, elapsed: float) -> None:
        self._p.update(self._task, detail=text, completed=min(self.total, elapsed if self.by_time else episodes))

    def log(self, text: str) -> None:
        self._p.log(text)

    def stop(self) -> None:
        self._p.__exit__(None, None, None)


# ----------------------------------------------------------------------------------------------- the run
class _Run:
    """State of one training invocation (the main process)."""

    backend: str = "local"  # "local" (worker processes) or "ray" (kgtool.train.ray_backend)
    ray_options: Any = None  # kgtool.train.ray_backend.RayOptions for the ray backend

    def __init__(self, store: ArtifactStore, cfg: TrainConfig, inputs: TrainingInputs, run_dir: Path,
                 state: dict[str, Any], checkpoint: dict[str, Any] | None, progress: bool, params: dict[str, Any]):
        import torch

        from kgtool.agents.observation import cosine_matrix
        from kgtool.agents.registry import make_model, model_spec
        from kgtool.rewards.shaping import RewardConfig
        from kgtool.train.a3c import LossConfig, SharedAdam, has_parameters
        from kgtool.train.envs import BatchedEnv
        from kgtool.train.validation import draw_validation_episodes

        self.store, self.cfg, self.inputs, self.run_dir, self.state = store, cfg, inputs, run_dir, state
        self.params = params
        self.spec = model_spec(cfg.model)
        self.model_inputs = inputs.model_inputs(cfg.train_adjacency, cfg.hidden_size, cfg.dropout, cfg.prev_action)
        torch.manual_seed(cfg.seed)  # the initial weights follow --seed (a resume loads them from its checkpoint)
        self.model = make_model(cfg.model, **self.model_inputs)
        self.trainable = has_parameters(self.model)
        self.optimizer = SharedAdam(self.model.parameters(), lr=cfg.lr, amsgrad=cfg.amsgrad) if self.trainable else None
        self.episodes = 0
        self.frames = 0
        if checkpoint is not None:
            try:
                self.model.load_state_dict(checkpoint["model_state"])
                if self.optimizer is not None and checkpoint.get("optimizer_state"):
                    self.optimizer.load_state_dict(checkpoint["optimizer_state"])
            except (RuntimeError, KeyError, ValueError) as exc:
                raise KgtoolError(f"{checkpoint.get('_path')}: checkpoint does not fit the run's model ({exc})") from None
            self.episodes = int(checkpoint["episodes"])
            self.frames = int(checkpoint.get("frames", 0))
        self.model.share_memory()
        if self.optimizer is not None:
            self.optimizer.share_memory()
        self.cosine = cosine_matrix(inputs.word_vectors)
        self.reward = RewardConfig(cfg.target_reward, cfg.step_penalty, cfg.partial_scale, partial=cfg.partial_reward)
        self.loss = LossConfig(cfg.gamma, cfg.tau, cfg.entropy_coef, cfg.value_loss_coef)
        self.val_env = BatchedEnv(inputs.val_worlds, self.cosine, self.reward, inputs.prob_tables)
        self.val_episodes = draw_validation_episodes(inputs.val_worlds, [r.name for r in inputs.rooms],
                                                     cfg.val_episodes_per_room, cfg.val_seed, cfg.val_max_steps)
        self.eval_model = make_model(cfg.model, **self.model_inputs)
        best_path = run_dir / "best.json"
        self.best: dict[str, Any] | None = _read_json(best_path) if best_path.is_file() else None
        self.last_validation: dict[str, Any] | None = None
        self.warnings: list[str] = []  # validation SR falls (collapse_warning), repeated in the result
        self._last_saved: tuple[int, bool] | None = None
        self.progress = progress
        self.torch = torch
        self.worker_pids: list[int] = []  # the local backend's worker processes (CPU accounting)
        self._worker_cpu: dict[int, float] = {}
        self._cpu0 = time.process_time()
        self._children0 = _children_cpu()
        self._prior_wall = float(state.get("wall_s", 0.0))
        self._prior_cpu = float(state.get("cpu_s", 0.0))
        self._session_t0: float | None = None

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
        reaped = _children_cpu() - self._children0  # workers that were joined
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
        from kgtool.train.validation import evaluate_policy

        if not self.val_episodes:
            return None
        self.eval_model.load_state_dict(self.model.state_dict())
        res = evaluate_policy(self.eval_model, self.val_env, self.val_episodes, seed=self.cfg.val_seed)
        res.pop("records", None)
        return res

    def checkpoint(self, validate: bool = True) -> Path:
        val = self.validate() if validate else None
        path = save_checkpoint(self.run_dir / CHECKPOINT_DIR, self.payload(val))
        is_best = False
        if val is not None:
            key = (val["sr"], val["spl"])
            if self.best is None or key > (self.best["sr"], self.best["spl"]):
                self.best = {"checkpoint": path.name, "episodes": self.episodes, "sr": val["sr"], "spl": val["spl"],
                             "split": "val", "val_episodes": val["episodes"],
                             "sr_ci95": list(wilson_interval(val["sr"], val["episodes"]))}
                _write_json(self.run_dir / "best.json", self.best)
                is_best = True
            self.last_validation = {"episodes_trained": self.episodes, **val}
            val_csv = self.run_dir / "validation.csv"
            if val_csv.is_file() and val_csv.read_text(encoding="utf-8").split("\n", 1)[0] != ",".join(VAL_FIELDS):
                _truncate_csv(val_csv, VAL_FIELDS, 10**15)  # a run from before the cost columns
            wall, cpu = self.cost()
            with open(val_csv, "a", newline="", encoding="utf-8") as fh:
                w = csv.DictWriter(fh, fieldnames=VAL_FIELDS)
                if fh.tell() == 0:
                    w.writeheader()
                w.writerow({"episode": self.episodes, "sr": f"{val['sr']:.4f}", "spl": f"{val['spl']:.4f}",
                            "length": f"{val['length']:.2f}", "reward": f"{val['reward']:.4f}",
                            "episodes": val["episodes"], "checkpoint": path.name, "best": int(is_best),
                            "frames": self.frames, "wall_s": f"{wall:.1f}",
                            "cpu_s": "" if cpu is None else f"{cpu:.1f}"})
        self._last_saved = (self.episodes, validate)
        protect = {self.run_dir / CHECKPOINT_DIR / self.best["checkpoint"]} if self.best else set()
        prune_checkpoints(self.run_dir / CHECKPOINT_DIR, self.cfg.keep_checkpoints, protect | {path})
        return path

    # ----- the training loop -----
    def train(self) -> tuple[str, int, float]:
        from kgtool.train.a3c import WorkerSpec

        cfg = self.cfg
        budget = cfg.episode_budget
        session = len(self.state.setdefault("sessions", []))
        seeds = _session_seeds(cfg.seed, session, cfg.workers)
        self.state["sessions"].append({"session": session, "start_episode": self.episodes, "seeds": seeds,
                                       "workers": cfg.workers, "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                                       "pid": os.getpid(), "backend": self.backend})
        self.state["status"], self.state["pid"] = "running", os.getpid()
        _write_json(self.run_dir / "state.json", self.state)
        if not list_checkpoints(self.run_dir / CHECKPOINT_DIR):
            self.checkpoint(validate=False)  # a usable checkpoint from the first second
        if budget is not None and self.episodes >= budget:
            return "finished", 0, 0.0
        spec = WorkerSpec(cfg.model, self.model_inputs, self.inputs.train_worlds, self.cosine, self.inputs.prob_tables,
                          self.reward, tuple(r.name for r in self.inputs.rooms), cfg.max_episode_steps,
                          cfg.envs_per_worker, cfg.rollout_steps, self.loss, cfg.grad_clip, seeds,
                          cfg.sequence_learning)
        if self.backend == "ray":
            from kgtool.train.ray_backend import RayWorkers

            pool: Any = RayWorkers(self, spec, budget, self.ray_options)
        else:
            pool = _LocalWorkers(self, spec, budget)
        prog = _Progress(self.progress, budget, cfg.minutes, self.episodes)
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
        errors: list[str] = []
        interrupted = False
        old_term = None
        try:
            old_term = signal.signal(signal.SIGTERM, _raise_interrupt)
        except ValueError:  # not the main thread
            pass
        self._session_t0 = t0
        try:
            pool.start()
            self.worker_pids = [p.pid for p in getattr(pool, "procs", []) if p.pid is not None]
            while pool.running:
                try:
                    msg = pool.poll(0.25)
                    now = time.monotonic()
                    if msg is not None:
                        kind, rank, body, steps, _dt = msg
                        if kind == "error":
                            errors.append(f"worker {rank}: {body}")
                            pool.stop()
                        elif kind == "fatal":  # the pool's own words, e.g. a worker process that died
                            errors.append(body)
                            pool.stop()
                        elif kind == "log":
                            prog.log(body)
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
                            if tb is not None and body:
                                tb.add_scalar("train/success", float(np.mean([r["success"] for r in body])), self.episodes)
                                tb.add_scalar("train/reward", float(np.mean([r["reward"] for r in body])), self.episodes)
                                tb.add_scalar("train/length", float(np.mean([r["length"] for r in body])), self.episodes)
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
                        _write_json(self.run_dir / "state.json", self.state)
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
            if old_term is not None:
                signal.signal(signal.SIGTERM, old_term)
        wall = time.monotonic() - t0
        total_wall, total_cpu = self.cost()
        self.state["wall_s"] = prior_wall + wall
        if total_cpu is not None:
            self.state["cpu_s"] = total_cpu
        if errors:
            self.checkpoint(validate=False)
            self.state["status"] = "crashed"
            _write_json(self.run_dir / "state.json", self.state)
            raise RuntimeError("; ".join(errors[:3]) + f" (run kept in {self.run_dir}; --resume continues it)")
        if self._last_saved != (self.episodes, True):
            path = self.checkpoint()
            self._log_validation(tb, prog, path)
        if tb is not None:
            tb.close()
        self.state["sessions"][-1].update(end_episode=self.episodes, wall_s=wall, **pool.summary())
        _write_json(self.run_dir / "state.json", self.state)
        return ("interrupted" if interrupted else "finished"), self.episodes - start_ep, wall

    def _tensorboard(self):
        try:
            from torch.utils.tensorboard import SummaryWriter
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
        prog.log(f"validation at {self.episodes:,} episodes: SR {v['sr']:.1%} [{lo:.1%}, {hi:.1%}]  "
                 f"SPL {v['spl']:.1%}  ({path.name})")
        fell = collapse_warning(self.best, v, self.episodes)
        if fell:
            prog.log(fell)
            self.warnings.append(fell)


def collapse_warning(best: dict[str, Any] | None, val: dict[str, Any], episodes: int) -> str | None:
    """A warning when a validation's SR interval lies wholly below the best one's (a fall, not noise)."""
    if best is None or best.get("episodes") == episodes or not val.get("episodes"):
        return None
    _, hi = wilson_interval(val["sr"], val["episodes"])
    best_lo, _ = wilson_interval(best["sr"], best.get("val_episodes") or val["episodes"])
    if hi >= best_lo:
        return None
    return (f"warning: validation SR fell to {val['sr']:.1%} at {episodes:,} episodes from {best['sr']:.1%} at "
            f"{best['episodes']:,} (95 % intervals apart): the policy may be collapsing; the best checkpoint "
            f"{best['checkpoint']} is kept for evaluation; a lower --lr may help")


class _LocalWorkers:
    """The local backend: ``cfg.workers`` processes (torch.multiprocessing) updating the shared model (Hogwild).

    The training loop of :meth:`_Run.train` talks to a worker pool through ``start``, ``running``, ``poll``
    (one message ``(kind, rank, body, steps, wall_s)`` or None), ``stop``, ``stopping``, ``sync`` (bring the
    run's model and optimiser up to date before a checkpoint), ``close`` and ``summary`` (extra fields of the
    session record); ``kgtool.train.ray_backend.RayWorkers`` is the other implementation.
    """

    def __init__(self, run: "_Run", spec: Any, budget: int | None):
        import torch.multiprocessing as mp

        from kgtool.train.a3c import worker_main

        ctx = mp.get_context(run.cfg.start_method)
        self.q = ctx.Queue()
        self.stop_event = ctx.Event()
        self.claimed = ctx.Value("q", run.episodes)
        self.procs = [ctx.Process(target=worker_main, args=(k, spec, run.model, run.optimizer, self.claimed, budget,
                                                            self.q, self.stop_event),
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

    def poll(self, timeout: float):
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
                            return ("fatal", k, f"worker {k} died (exit code {p.exitcode})", 0, 0.0)
                    break
        if msg is not None and msg[0] == "exit":
            self.exited.add(msg[1])
        return msg

    def sync(self) -> None:
        """Nothing to do: the workers update the run's model in shared memory."""

    def close(self) -> None:
        self.stop_event.set()
        for p in self.procs:
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()

    def summary(self) -> dict[str, Any]:
        return {}


def _raise_interrupt(signum, frame):  # SIGTERM -> the same clean stop as Ctrl-C
    raise KeyboardInterrupt


# ----------------------------------------------------------------------------------------------- learning curve
def learning_curve(run_dir: Path, out: Path, title: str = "") -> Path | None:
    """success rate and reward (moving averages) against episodes, with the validation SR; a PNG."""
    from kgtool.figures import moving_mean, pyplot

    ep_path = run_dir / "episodes.csv"
    if not ep_path.is_file():
        return None
    data = np.genfromtxt(ep_path, delimiter=",", names=True, dtype=None, encoding="utf-8")
    if data.size == 0:
        return None
    data = np.atleast_1d(data)
    x = data["episode"].astype(float)
    s = data["success"].astype(float)
    r = data["reward"].astype(float)
    xm, sm = moving_mean(x, s)
    _, rm = moving_mean(x, r)
    win = len(x) - len(xm) + 1
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True, dpi=110)
    a1.plot(xm, 100 * sm, label=f"training (moving mean of {win})", color="tab:blue")
    val_path = run_dir / "validation.csv"
    if val_path.is_file():
        v = np.atleast_1d(np.genfromtxt(val_path, delimiter=",", names=True, dtype=None, encoding="utf-8"))
        if v.size:
            a1.plot(v["episode"].astype(float), 100 * v["sr"].astype(float), "o-", color="tab:red",
                    label="validation floorplans")
    a1.set_ylabel("success rate (%)")
    a1.legend(loc="best", fontsize=8)
    a1.grid(alpha=0.3)
    a2.plot(xm, rm, color="tab:green")
    a2.set_ylabel("episode reward")
    a2.set_xlabel("training episodes")
    a2.grid(alpha=0.3)
    if title:
        a1.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


# ----------------------------------------------------------------------------------------------- entry point
def _inprogress_dir(store: ArtifactStore, name: str) -> Path:
    return store.root / STAGE / name / INPROGRESS


def _check_not_running(run_dir: Path) -> dict[str, Any]:
    state_path = run_dir / "state.json"
    state = _read_json(state_path) if state_path.is_file() else {}
    pid = int(state.get("pid") or 0)
    if state.get("status") == "running" and _pid_alive(pid):
        raise KgtoolError(f"{run_dir}: this run is being trained right now (pid {pid})")
    return state


def train(store: ArtifactStore, cfg: TrainConfig, *, resume: str | None = None, force: bool = False,
          progress: bool = True, inputs: TrainingInputs | None = None,
          overrides: dict[str, Any] | None = None, log: Callable[[str], None] | None = None,
          backend: str = "local", ray_options: Any = None, features: str | None = None,
          finish: bool = False) -> TrainResult:
    """Train (or resume) a run; returns when the budget is spent (with the finished version) or on Ctrl-C
    (``artifact`` None: the run stays in its ``.inprogress`` folder with status ``interrupted``).

    ``finish`` (with ``resume`` of an unfinished run): train nothing, make the run a version as it is (status
    ``interrupted``).

    ``resume``: a run name (continues its unfinished ``.inprogress`` folder, or else its latest finished
    version into a new version), ``name/vN`` or a version folder. ``overrides``: config fields to change on
    resume (``kgtool.train.config.RESUME_CHANGEABLE``; any other is refused). ``inputs``: already resolved inputs (tests); default: resolve the artifacts.
    ``backend``: ``local`` (worker processes on this machine) or ``ray`` (a parameter server and rollout
    workers as Ray actors, ``ray_options`` a ``kgtool.train.ray_backend.RayOptions``); same run either way.
    ``features``: visual models only, the features artifact to read (default: the latest of the scene set;
    a resumed run keeps its own).
    """
    import torch

    from kgtool.agents.registry import model_spec

    torch.set_num_threads(1)
    if backend not in ("local", "ray"):
        raise KgtoolError(f"--backend must be local or ray, not {backend!r}")
    if backend == "ray":
        from kgtool.train.ray_backend import require_ray

        require_ray()
    say = log or (lambda m: None)
    messages: list[str] = []
    checkpoint = None
    resumed_from = None
    if finish and (resume is None or not _inprogress_dir(store, str(resume).strip("/").split("/")[-1]).is_dir()):
        raise KgtoolError(f"--finish needs --resume NAME of an unfinished run ({resume or 'none given'} is not one)")
    if resume is not None:
        refuse_fixed_on_resume(resume, overrides or {}, features=features, force=force)
        cfg, run_dir, state, checkpoint, resumed_from = _open_resume(store, resume, overrides or {})
        if finish and checkpoint is None:
            raise KgtoolError(f"{run_dir}: the unfinished run has no checkpoint to keep; --resume trains it")
        spec = model_spec(cfg.model)
    else:
        spec = model_spec(cfg.model)
        run_dir = _inprogress_dir(store, cfg.run_name)
        if run_dir.exists():
            _check_not_running(run_dir)
            if not force:
                raise KgtoolError(f"{run_dir}: an unfinished run named {cfg.run_name!r} exists; "
                                  f"continue it with --resume {cfg.run_name} or discard it with --force")
            shutil.rmtree(run_dir)
        state = {}
    refs = _upstream_refs(state.get("upstream", [])) if state.get("upstream") else {}
    if inputs is None:
        inputs = resolve_inputs(store, graph=refs.get("graph", cfg.graph), embeddings=refs.get("embeddings", cfg.embeddings),
                                scenes=refs.get("scenes", cfg.scenes), rooms=cfg.rooms, partial_reward=cfg.partial_reward,
                                max_episode_steps=cfg.max_episode_steps, m_refs=refs.get("m") or None)
    if spec.needs_features and not inputs.extra_model_inputs:  # visual models: ResNet features per state
        from kgtool.vision.features import attach_visual_inputs

        attach_visual_inputs(store, inputs, refs.get("features", features))
    params = cfg.to_dict()
    if resumed_from:
        params["resumed_from"] = resumed_from
    if resume is None and not force:
        build = store.begin(STAGE, cfg.run_name, params=params, upstream=inputs.upstream)
        ex = build.existing
        if ex is not None and ex.manifest.get("status") == "finished":
            msg = reusing_message(ex.ref, "retrains")
            say(msg)
            m = ex.manifest
            return TrainResult(ex, ex.path, "reused", int(m.get("episodes_trained", 0)), int(m.get("frames", 0)), 0,
                               0.0, m.get("best"), m.get("validation"), [msg])
    if backend == "ray":  # join the cluster before anything is written (a bad --address leaves nothing behind)
        from kgtool.train.ray_backend import RayOptions, connect

        connect(ray_options or RayOptions(), cfg.workers)
    run_dir.mkdir(parents=True, exist_ok=True)
    _write_json(run_dir / "config.json", cfg.to_dict())
    state.setdefault("name", cfg.run_name)
    state["upstream"] = [u.identity() for u in inputs.upstream]
    state["host"] = socket.gethostname()
    if resumed_from:
        state["resumed_from"] = resumed_from
    run = _Run(store, cfg, inputs, run_dir, state, checkpoint, progress, params)
    run.backend, run.ray_options = backend, ray_options
    if finish:
        status, session_eps, wall = "interrupted", 0, 0.0
    else:
        status, session_eps, wall = run.train()
    if status == "interrupted" and not finish:  # stays resumable, never the latest version of the name
        run.state["status"] = "interrupted"
        _write_json(run_dir / "state.json", run.state)
        messages.append(f"interrupted: {run.episodes:,} episodes, {run.frames:,} frames; the run stays unfinished "
                        f"in {run_dir}")
        return TrainResult(None, run_dir, status, run.episodes, run.frames, session_eps, wall, run.best,
                           run.last_validation, messages)
    art = _finalize(store, cfg, run, status, params, inputs)
    messages.extend(run.warnings)
    messages.append(f"{status}: {run.episodes:,} episodes, {run.frames:,} frames -> {art.ref}")
    return TrainResult(art, art.path, status, run.episodes, run.frames, session_eps, wall, run.best,
                       run.last_validation, messages)


def _finalize(store: ArtifactStore, cfg: TrainConfig, run: _Run, status: str, params: dict[str, Any],
              inputs: TrainingInputs) -> Artifact:
    run_dir = run.run_dir
    run.state["status"] = status
    _write_json(run_dir / "state.json", run.state)
    try:
        learning_curve(run_dir, run_dir / "learning_curve.png",
                       f"{cfg.model} ({run.episodes:,} episodes, best on validation floorplans)")
    except Exception as exc:  # noqa: BLE001 - a plotting problem must not lose a trained run
        (run_dir / "learning_curve.error.txt").write_text(f"{type(exc).__name__}: {exc}\n")
    build = store.begin(STAGE, cfg.run_name, params=params, upstream=inputs.upstream)
    with build as workdir:
        for child in list(run_dir.iterdir()):
            os.rename(child, workdir / child.name)
        build.extra.update({
            "status": status, "model": cfg.model, "episodes_trained": run.episodes, "frames": run.frames,
            "wall_s": round(float(run.state.get("wall_s", 0.0)), 2),
            "cpu_s": round(float(run.state["cpu_s"]), 1) if run.state.get("cpu_s") is not None else None,
            "sessions": run.state.get("sessions", []),
            "best": run.best, "validation": run.last_validation, "selection_split": "val",
            "resumed_from": run.state.get("resumed_from"),
        })
    shutil.rmtree(run_dir, ignore_errors=True)
    assert build.artifact is not None
    return build.artifact


def _latest_checkpoint(folder: Path) -> dict[str, Any] | None:
    found = list_checkpoints(folder / CHECKPOINT_DIR)
    if not found:
        return None
    data = load_checkpoint(found[-1][1])
    data["_path"] = str(found[-1][1])
    return data


def _open_resume(store: ArtifactStore, ref: str, overrides: dict[str, Any]):
    """(config, in-progress folder, state, checkpoint to continue from, resumed_from ref)."""
    text = str(ref).strip("/")
    parts = [p for p in text.split("/") if p]
    if parts and parts[0] == STAGE:
        parts = parts[1:]
    name = parts[0] if parts else text
    inprog = _inprogress_dir(store, name)
    allowed = {k: v for k, v in overrides.items() if v is not None}
    if len(parts) == 1 and inprog.is_dir():
        state = _check_not_running(inprog)
        cfg_path = inprog / "config.json"
        if not cfg_path.is_file():
            raise KgtoolError(f"{inprog}: unfinished run without config.json; discard it with --force")
        cfg = TrainConfig.from_dict({**_read_json(cfg_path), **allowed})
        ckpt = _latest_checkpoint(inprog)
        n = int(ckpt["episodes"]) if ckpt else 0
        for f, fields in (("episodes.csv", EPISODE_FIELDS), ("validation.csv", VAL_FIELDS)):
            _truncate_csv(inprog / f, fields, n)
        best = inprog / "best.json"
        if best.is_file():
            b = _read_json(best)
            if not (inprog / CHECKPOINT_DIR / b.get("checkpoint", "")).is_file() or b.get("episodes", 0) > n:
                best.unlink()
        return cfg, inprog, state, ckpt, None
    # continue a finished version into a new one
    art = store.resolve(text if len(parts) != 1 else name, STAGE)
    if inprog.exists():
        raise KgtoolError(f"{inprog}: an unfinished run named {name!r} exists; resume it with --resume {name}")
    cfg = TrainConfig.from_dict({**json.loads((art.path / "config.json").read_text()), **allowed})
    ckpt = _latest_checkpoint(art.path)
    if ckpt is None:
        raise KgtoolError(f"{art.ref}: the run has no checkpoint to resume from")
    budget = cfg.episode_budget
    if budget is not None and int(ckpt["episodes"]) >= budget and cfg.minutes is None:
        raise KgtoolError(f"{art.ref} already trained {int(ckpt['episodes']):,} episodes of its {budget:,}; "
                          "give a larger --episodes or a --minutes budget")
    inprog.mkdir(parents=True)
    for f in ("episodes.csv", "validation.csv", "best.json"):
        if (art.path / f).is_file():
            shutil.copy2(art.path / f, inprog / f)
    (inprog / CHECKPOINT_DIR).mkdir()
    shutil.copy2(ckpt["_path"], inprog / CHECKPOINT_DIR / Path(ckpt["_path"]).name)
    best = inprog / "best.json"
    if best.is_file():
        b = _read_json(best)
        src = art.path / CHECKPOINT_DIR / b.get("checkpoint", "")
        if src.is_file() and not (inprog / CHECKPOINT_DIR / src.name).exists():
            shutil.copy2(src, inprog / CHECKPOINT_DIR / src.name)
    prior = art.manifest
    state = {"name": name, "sessions": list(prior.get("sessions", [])), "wall_s": prior.get("wall_s", 0.0)}
    for u in prior.get("upstream", []):
        state.setdefault("upstream", []).append(u)
    return cfg, inprog, state, ckpt, art.ref
