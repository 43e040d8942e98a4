"""A training run's entry point: open or resume its folder, train it (kgtool.train.loop), make it a version.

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

One process writes a run: :func:`train` takes the run's writer lock (:mod:`kgtool.train.writer`) before it looks
at the run's folder and holds it to the end, so a second ``kgtool train`` of the name (a ``--resume``, a
``--force``) while the writer lives is refused, naming it, and touches nothing.
"""

from __future__ import annotations

import shutil
import socket
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.builds import discard
from kgtool.console import reusing_message
from kgtool.errors import KgtoolError
from kgtool.jsonio import load_json
from kgtool.train.accounting import collapse_warning, process_cpu_seconds, wilson_interval
from kgtool.train.checkpoints import CHECKPOINT_DIR, list_checkpoints, load_checkpoint
from kgtool.train.config import TrainConfig, refuse_fixed_on_resume
from kgtool.train.curve import learning_curve
from kgtool.train.guards import NonFiniteWeights, not_above_random, random_success_rate
from kgtool.train.inputs import (
    TrainingInputs,
    hold_out_targets,
    inputs_line,
    missing_targets_note,
    resolve_inputs,
    with_graph_control,
    with_vectors,
)
from kgtool.train.loop import TrainingRun
from kgtool.train.ray_connect import RayOptions, connect, require_ray
from kgtool.train.run_folder import (
    EPISODE_FIELDS,
    INPROGRESS,
    STAGE,
    VAL_FIELDS,
    check_not_running,
    inprogress_dir,
    link_or_copy_run,
    read_run_json,
    truncate_csv,
    upstream_refs,
    write_run_json,
)
from kgtool.train.writer import RunWriter

__all__ = ["EPISODE_FIELDS", "INPROGRESS", "STAGE", "TrainResult", "VAL_FIELDS", "collapse_warning",
           "learning_curve", "process_cpu_seconds", "train", "wilson_interval"]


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
    resume (``kgtool.train.config.RESUME_CHANGEABLE``; any other is refused). ``inputs``: already resolved inputs
    (tests); default: resolve the artifacts.
    ``backend``: ``local`` (worker processes on this machine) or ``ray`` (a parameter server and rollout
    workers as Ray actors, ``ray_options`` a ``kgtool.train.ray_connect.RayOptions``); same run either way.
    ``features``: visual models only, the features artifact to read (default: the latest of the scene set;
    a resumed run keeps its own).
    """
    import torch  # lazy: torch

    torch.set_num_threads(1)
    if backend not in ("local", "ray"):
        raise KgtoolError(f"--backend must be local or ray, not {backend!r}")
    if backend == "ray":
        require_ray()
    say = log or (lambda m: None)
    if finish and (resume is None or not inprogress_dir(store, str(resume).strip("/").split("/")[-1]).is_dir()):
        raise KgtoolError(f"--finish needs --resume NAME of an unfinished run ({resume or 'none given'} is not one)")
    if resume is not None:
        refuse_fixed_on_resume(resume, overrides or {}, features=features, force=force)
    writer = RunWriter(store.root / STAGE, _resume_name(store, resume) if resume is not None else cfg.run_name)
    try:
        if writer.name_dir.is_dir():  # else nothing of the run exists yet: the lock is taken before its first write
            writer.acquire()  # refuses while another process writes the run
        return _train_as_writer(store, cfg, writer, resume=resume, force=force, progress=progress, inputs=inputs,
                                overrides=overrides, say=say, backend=backend, ray_options=ray_options,
                                features=features, finish=finish)
    finally:
        writer.release()


def _train_as_writer(store: ArtifactStore, cfg: TrainConfig, writer: RunWriter, *, resume: str | None, force: bool,
                     progress: bool, inputs: TrainingInputs | None, overrides: dict[str, Any] | None,
                     say: Callable[[str], None], backend: str, ray_options: Any, features: str | None,
                     finish: bool) -> TrainResult:
    """:func:`train` once ``writer`` is taken (or, for a run of a new name, is taken before its first write)."""
    from kgtool.agents.registry import model_spec  # lazy: torch

    cfg, run_dir, state, checkpoint, resumed_from = _open_run(store, cfg, writer, resume, force, overrides or {},
                                                              finish)
    spec = model_spec(cfg.model)
    inputs = _run_inputs(store, cfg, state, inputs, spec.needs_features, features, progress, say)
    params = cfg.to_dict()
    if resumed_from:
        params["resumed_from"] = resumed_from
    if resume is None and not force:
        reused = _reused(store, cfg, params, inputs, say)
        if reused is not None:
            return reused
    if backend == "ray":  # join the cluster before anything is written (a bad --address leaves nothing behind)
        connect(ray_options or RayOptions(), cfg.workers)
    if not writer.held:  # a fresh run of a new name: the lock first, then the folder is looked at again
        writer.acquire()
        _clear_for_fresh(run_dir, cfg.run_name, force)
    _start_folder(run_dir, cfg, state, inputs, writer, resumed_from)
    run = TrainingRun(store, cfg, inputs, run_dir, state, checkpoint, progress, params)
    run.backend, run.ray_options = backend, ray_options
    status, session_eps, wall = ("interrupted", 0, 0.0) if finish else _train_session(run)
    if status == "interrupted" and not finish:  # stays resumable, never the latest version of the name
        run.state["status"] = "interrupted"
        write_run_json(run_dir / "state.json", run.state)
        return TrainResult(None, run_dir, status, run.episodes, run.frames, session_eps, wall, run.best,
                           run.last_validation, [f"interrupted: {run.episodes:,} episodes, {run.frames:,} frames; "
                                                 f"the run stays unfinished in {run_dir}"])
    random_sr = random_success_rate(inputs.val_worlds, run.validator.episodes)
    weak = not_above_random(run.best, random_sr)
    art = _finalize(store, cfg, run, status, params, inputs, random_sr)
    messages = [*run.warnings, *([weak] if weak else []),
                f"{status}: {run.episodes:,} episodes, {run.frames:,} frames -> {art.ref}"]
    return TrainResult(art, art.path, status, run.episodes, run.frames, session_eps, wall, run.best,
                       run.last_validation, messages)


def _open_run(store: ArtifactStore, cfg: TrainConfig, writer: RunWriter, resume: str | None, force: bool,
              overrides: dict[str, Any], finish: bool
              ) -> tuple[TrainConfig, Path, dict[str, Any], dict[str, Any] | None, str | None]:
    """:func:`_open_resume`'s (config, folder, state, checkpoint, resumed_from) of ``resume``, or a fresh run's
    (an unfinished run of the name refused, or discarded with ``force``)."""
    from kgtool.agents.registry import model_spec  # lazy: torch

    if resume is not None:
        if not writer.held:  # train() found no folder of the run: nothing to resume, unless it appeared since
            if not writer.name_dir.is_dir():
                store.resolve(writer.name, STAGE)  # no such run: its one-line error
            writer.acquire()
        cfg, run_dir, state, checkpoint, resumed_from = _open_resume(store, resume, writer.name, overrides)
        if finish and checkpoint is None:
            raise KgtoolError(f"{run_dir}: the unfinished run has no checkpoint to keep; --resume trains it")
        return cfg, run_dir, state, checkpoint, resumed_from
    model_spec(cfg.model)  # an unknown model is refused before an unfinished run of the name is discarded
    run_dir = inprogress_dir(store, cfg.run_name)
    if run_dir.exists() and not writer.held:  # appeared since train() looked: never judged without the lock
        writer.acquire()
    _clear_for_fresh(run_dir, cfg.run_name, force)
    return cfg, run_dir, {}, None, None


def _run_inputs(store: ArtifactStore, cfg: TrainConfig, state: dict[str, Any], inputs: TrainingInputs | None,
                needs_features: bool, features: str | None, progress: bool,
                say: Callable[[str], None]) -> TrainingInputs:
    """The run's inputs: the upstream versions its state records (a resumed run), else the config's, or the
    given ``inputs``; with the config's word vectors, graph control and held-out targets, and the feature maps
    of a visual model."""
    refs = upstream_refs(state.get("upstream", [])) if state.get("upstream") else {}
    if inputs is None:
        inputs = resolve_inputs(store, graph=refs.get("graph", cfg.graph),
                                embeddings=refs.get("embeddings", cfg.embeddings),
                                scenes=refs.get("scenes", cfg.scenes), rooms=cfg.rooms,
                                partial_reward=cfg.partial_reward,
                                max_episode_steps=cfg.max_episode_steps, m_refs=refs.get("m") or None)
    inputs = with_vectors(inputs, cfg.vectors)
    inputs = with_graph_control(inputs, cfg.graph_control, cfg.graph_control_seed)
    if progress:
        say(inputs_line(inputs))
        missing = missing_targets_note(inputs)
        if missing:
            say(missing)
    inputs = hold_out_targets(inputs, cfg.holdout_targets)  # no episode of theirs, in training or validation
    if needs_features and not inputs.extra_model_inputs:  # visual models: ResNet features per state
        from kgtool.vision.visual_inputs import attach_visual_inputs  # lazy: torch

        attach_visual_inputs(store, inputs, refs.get("features", features))
    return inputs


def _reused(store: ArtifactStore, cfg: TrainConfig, params: dict[str, Any], inputs: TrainingInputs,
            say: Callable[[str], None]) -> TrainResult | None:
    """The finished version of the same parameters and inputs, reused rather than retrained (None: there is none)."""
    ex = store.begin(STAGE, cfg.run_name, params=params, upstream=inputs.upstream).existing
    if ex is None or ex.manifest.get("status") != "finished":
        return None
    msg = reusing_message(ex.ref, "retrains")
    say(msg)
    m = ex.manifest
    return TrainResult(ex, ex.path, "reused", int(m.get("episodes_trained", 0)), int(m.get("frames", 0)), 0, 0.0,
                       m.get("best"), m.get("validation"), [msg])


def _start_folder(run_dir: Path, cfg: TrainConfig, state: dict[str, Any], inputs: TrainingInputs,
                  writer: RunWriter, resumed_from: str | None) -> None:
    """The in-progress folder with the session's config; the state's name, inputs, host and writer."""
    run_dir.mkdir(parents=True, exist_ok=True)
    write_run_json(run_dir / "config.json", cfg.to_dict())
    state.setdefault("name", cfg.run_name)
    state["upstream"] = [u.identity() for u in inputs.upstream]
    state["host"] = socket.gethostname()
    state["writer"] = writer.record
    if resumed_from:
        state["resumed_from"] = resumed_from


def _train_session(run: TrainingRun) -> tuple[str, int, float]:
    """:meth:`TrainingRun.train`; on non-finite weights the run stays unfinished, marked diverged."""
    try:
        return run.train()
    except NonFiniteWeights:
        run.state["status"] = "diverged"
        write_run_json(run.run_dir / "state.json", run.state)
        raise


def _resume_name(store: ArtifactStore, ref: str) -> str:
    """The run that ``--resume ref`` writes: ``name``, or the name of the version ``ref`` names."""
    text = str(ref).strip("/")
    parts = [p for p in text.split("/") if p]
    if parts and parts[0] == STAGE:
        parts = parts[1:]
    if len(parts) == 1 and not Path(str(ref), "manifest.json").is_file():
        return parts[0]
    return store.resolve(str(ref) if Path(str(ref), "manifest.json").is_file() else text, STAGE).name


def _clear_for_fresh(run_dir: Path, name: str, force: bool) -> None:
    """A fresh run of ``name``: refuse an unfinished run of the name, or discard it with ``--force`` (this
    process holds the run's writer lock, so its writer is gone)."""
    if not run_dir.exists():
        return
    check_not_running(run_dir)
    if not force:
        raise KgtoolError(f"{run_dir}: an unfinished run named {name!r} exists; "
                          f"continue it with --resume {name} or discard it with --force")
    discard(run_dir)


def _finalize(store: ArtifactStore, cfg: TrainConfig, run: TrainingRun, status: str, params: dict[str, Any],
              inputs: TrainingInputs, random_sr: float | None) -> Artifact:
    run_dir = run.run_dir
    run.state["status"] = status
    write_run_json(run_dir / "state.json", run.state)
    try:
        learning_curve(run_dir, run_dir / "learning_curve.png",
                       f"{cfg.model} ({run.episodes:,} episodes, best on validation floorplans)")
    except Exception as exc:  # a plotting problem must not lose a trained run
        (run_dir / "learning_curve.error.txt").write_text(f"{type(exc).__name__}: {exc}\n")
    build = store.begin(STAGE, cfg.run_name, params=params, upstream=inputs.upstream)
    with build as workdir:
        link_or_copy_run(run_dir, workdir, CHECKPOINT_DIR)  # run_dir stays whole until the version exists
        build.extra.update({
            "status": status, "model": cfg.model, "episodes_trained": run.episodes, "frames": run.frames,
            "wall_s": round(float(run.state.get("wall_s", 0.0)), 2),
            "cpu_s": round(float(run.state["cpu_s"]), 1) if run.state.get("cpu_s") is not None else None,
            "sessions": run.state.get("sessions", []),
            "skipped_updates": int(run.state.get("skipped_updates", 0)),  # non-finite gradients, never applied
            "best": run.best, "validation": run.last_validation, "selection_split": "val",
            "resumed_from": run.state.get("resumed_from"), "holdout_targets": list(cfg.holdout_targets),
            # Random's exact expected SR on the validation episodes; False: the best checkpoint is not above it
            "random_val_sr": None if random_sr is None else round(random_sr, 6),
            "better_than_random": None if run.best is None or random_sr is None else float(run.best["sr"]) > random_sr,
        })
    discard(run_dir)
    assert build.artifact is not None
    return build.artifact


def _latest_checkpoint(folder: Path) -> dict[str, Any] | None:
    found = list_checkpoints(folder / CHECKPOINT_DIR)
    if not found:
        return None
    data = load_checkpoint(found[-1][1])
    data["_path"] = str(found[-1][1])
    return data


def _is_finalized_leftover(store: ArtifactStore, name: str, inprog: Path) -> bool:
    """True when the unfinished folder is a run that its name's latest version already holds (same sessions)."""
    state_path = inprog / "state.json"
    versions = store.versions(STAGE, name)
    if not versions or not state_path.is_file():
        return False
    try:
        state = read_run_json(state_path)
    except KgtoolError:
        return False
    return (isinstance(state, dict) and state.get("status") not in (None, "running")
            and bool(state.get("sessions")) and state.get("sessions") == versions[-1].manifest.get("sessions"))


def _open_resume(store: ArtifactStore, ref: str, name: str, overrides: dict[str, Any]):
    """(config, in-progress folder, state, checkpoint to continue from, resumed_from ref) of run ``name``."""
    text = str(ref).strip("/")
    parts = [p for p in text.split("/") if p]
    if parts and parts[0] == STAGE:
        parts = parts[1:]
    inprog = inprogress_dir(store, name)
    allowed = {k: v for k, v in overrides.items() if v is not None}
    if len(parts) == 1 and inprog.is_dir() and _is_finalized_leftover(store, name, inprog):
        discard(inprog)  # a kill came after its version was made, before the folder's removal
    if len(parts) == 1 and inprog.is_dir():
        state = check_not_running(inprog)
        cfg_path = inprog / "config.json"
        if not cfg_path.is_file():
            raise KgtoolError(f"{inprog}: unfinished run without config.json; discard it with --force")
        cfg = TrainConfig.from_dict({**read_run_json(cfg_path), **allowed})
        ckpt = _latest_checkpoint(inprog)
        n = int(ckpt["episodes"]) if ckpt else 0
        for f, fields in (("episodes.csv", EPISODE_FIELDS), ("validation.csv", VAL_FIELDS)):
            truncate_csv(inprog / f, fields, n)
        best = inprog / "best.json"
        if best.is_file():
            b = read_run_json(best)
            if not (inprog / CHECKPOINT_DIR / b.get("checkpoint", "")).is_file() or b.get("episodes", 0) > n:
                best.unlink()
        return cfg, inprog, state, ckpt, None
    # continue a finished version into a new one
    art = store.resolve(str(ref) if Path(str(ref), "manifest.json").is_file() else text if len(parts) != 1 else name,
                        STAGE)
    if inprog.exists():
        raise KgtoolError(f"{inprog}: an unfinished run named {name!r} exists; resume it with --resume {name}")
    cfg = TrainConfig.from_dict({**load_json(art.path / "config.json"), **allowed})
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
        b = read_run_json(best)
        src = art.path / CHECKPOINT_DIR / b.get("checkpoint", "")
        if src.is_file() and not (inprog / CHECKPOINT_DIR / src.name).exists():
            shutil.copy2(src, inprog / CHECKPOINT_DIR / src.name)
    prior = art.manifest
    state = {"name": name, "sessions": list(prior.get("sessions", [])), "wall_s": prior.get("wall_s", 0.0)}
    if prior.get("cpu_s") is not None:  # the new version's CPU seconds go on from the old one's, as its wall does
        state["cpu_s"] = prior["cpu_s"]
    if prior.get("skipped_updates"):
        state["skipped_updates"] = prior["skipped_updates"]
    for u in prior.get("upstream", []):
        state.setdefault("upstream", []).append(u)
    return cfg, inprog, state, ckpt, art.ref
