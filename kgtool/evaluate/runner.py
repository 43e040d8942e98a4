"""The evaluation loop and the ``eval`` stage: every model on the same episodes, in parallel over the cores.

Protocol (the paper's, as the released SAVN/MJOLNIR code runs it):

- each episode starts at its list's start state with an empty recurrent state and previous action "none";
- the policy **samples** its action from softmax(logits) at every step (seeded; never argmax);
- ``Done`` ends the episode; it is a success when the target is visible (some instance in the frame and
  within the visibility distance: ``World.goal_mask``), a failure otherwise;
- ``--stop sampled+env`` (the paper's ablation) also ends the episode, as a success, as soon as an action
  brings the agent to a state where the target is visible; that action is the episode's last;
- an episode that reaches its step limit (100; 200 in living rooms) without ending is a failure;
- the episode length counts every action the agent took, the final Done included (SPL in nodes).

Work is split into chunks of (model, evaluation seed, floorplan); every chunk runs its episodes as one batch
through the model (the recurrent state of finished episodes is dropped, so the batch shrinks), with its own
random generator seeded from (evaluation seed, floorplan). Results therefore do not depend on the number of
worker processes or their scheduling, and every model meets the same random streams (common random numbers).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import time
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from kgtool.actions import DONE, NO_ACTION
from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.cores import available_cores
from kgtool.errors import KgtoolError
from kgtool.evaluate.episodes import Episode, EpisodesConfig, StateLookup, generate_episodes, load_episodes
from kgtool.evaluate.metrics import END_DONE, END_DONE_EARLY, END_ENV, END_LIMIT, EpisodeResult
from kgtool.vocab import DEFAULT_ROOMS, DEFAULT_VOCABULARY, RoomType, room_by_name

STOP_RULES: tuple[str, ...] = ("sampled", "sampled+env")
REPORT_FORMATS: tuple[str, ...] = ("md", "html")
RANDOM_LABEL = "Random"


@dataclass(frozen=True)
class EvalConfig:
    """Parameters of the ``eval`` stage (written whole into the manifest, except ``workers``)."""

    runs: tuple[str, ...] = ()  # run artifact references (``mjolnir-o``, ``runs/mjolnir-o/v2``, a folder)
    random: bool = False  # also evaluate the Random baseline (uniform over the six actions)
    checkpoint: str = "best"  # which checkpoint of each run: "best" (on validation), "last", or a file path
    episodes: str | None = None  # episodes artifact reference; None = episodes/default (drawn if missing)
    scenes: str | None = None  # scenes artifact; None = the one the episode list was drawn from
    stop: tuple[str, ...] = ("sampled",)  # stopping rules; the first one fills Tables 1 and 2
    seeds: int = 1  # evaluation seeds 0..seeds-1 (the policy samples, so results vary with the seed)
    seed: int = 0  # offset added to every evaluation seed
    max_steps: int = 100  # step limit of an episode
    max_steps_living_room: int = 200  # step limit in living rooms (SAVN / MJOLNIR)
    report: str = "md"  # report format: md or html (report.md is always written)
    bootstrap: int = 2000  # bootstrap resamples of the 95 % intervals
    trajectory_maps: int = 3  # top-down maps of this many successful and this many failed episodes
    name: str = "default"  # eval artifact name
    workers: int = 0  # processes; 0 = every core available (not part of the fingerprint)


@dataclass
class EvalModel:
    """One model to evaluate, loaded."""

    label: str  # the name in the tables
    model_name: str  # registry name (``mjolnir-o``, ``random``...)
    model: Any  # torch module implementing the Agent protocol, eval mode
    builder: Any  # ObservationBuilder
    types: tuple[str, ...]  # vocabulary the model was trained on
    run: Artifact | None = None
    checkpoint: Path | None = None
    episodes_trained: int | None = None
    upstream: dict[str, Any] = field(default_factory=dict)
    config: Any = None


@dataclass
class EpisodeTrace:
    """What a chunk returns per episode: the result, the visited states (start first), the actions taken and
    where the target was first in view (for the failure breakdown, ``kgtool.evaluate.failures``)."""

    result: EpisodeResult
    states: list[int]
    seconds: float = 0.0  # wall-clock share of its chunk (chunk time / episodes in the chunk)
    actions: list[int] = field(default_factory=list)  # every action taken, in ACTIONS order, the final Done included
    target_seen_step: int = -1  # index into ``states`` of the first state seeing the target (0 = start); -1 never


@dataclass
class EvalResult:
    """What the eval stage returns."""

    artifact: Artifact
    reused: bool
    report: Path  # report.md (or report.html with --report html)
    table: dict[str, dict[str, float]]  # {model: {"SR L>=1": %, "SPL L>=1": %, "SR L>=5": %, "SPL L>=5": %}}
    episodes: Artifact | None = None
    n_episodes: int = 0


# ----------------------------------------------------------------------------------------------------------
# loading what is evaluated
# ----------------------------------------------------------------------------------------------------------
def load_models(store: ArtifactStore, cfg: EvalConfig) -> list[EvalModel]:
    """Load each run's chosen checkpoint, and Random when asked; labels are unique."""
    models: list[EvalModel] = []
    for ref in cfg.runs:
        from kgtool.train.checkpoints import load_trained_agent

        agent = load_trained_agent(store, ref, checkpoint=cfg.checkpoint)
        agent.model.eval()
        run = agent.run
        builder = agent.observation_builder
        if builder is None:  # a run without word vectors: cosines are 0 (the model never saw any either)
            from kgtool.agents.observation import ObservationBuilder

            builder = ObservationBuilder(agent.types, np.zeros((len(agent.types), 1), dtype=np.float32))
        models.append(EvalModel(
            label=run.name, model_name=agent.model_name, model=agent.model, builder=builder,
            types=tuple(agent.types), run=run, checkpoint=Path(agent.checkpoint_path) if agent.checkpoint_path else None,
            episodes_trained=getattr(agent, "episodes_trained", None), upstream=dict(getattr(agent, "upstream", {}) or {}),
            config=getattr(agent, "config", None),
        ))
    names = [m.label for m in models]
    for m in models:
        if names.count(m.label) > 1 and m.run is not None:
            m.label = m.run.ref.removeprefix("runs/")
    if len({m.label for m in models}) < len(models):
        raise KgtoolError(f"the same run is given twice: {', '.join(cfg.runs)}")
    if cfg.random:
        from kgtool.agents.base import RandomAgent
        from kgtool.agents.observation import ObservationBuilder

        types = models[0].types if models else DEFAULT_VOCABULARY.types
        builder = ObservationBuilder(types, np.zeros((len(types), 1), dtype=np.float32))
        models.append(EvalModel(RANDOM_LABEL, "random", RandomAgent().eval(), builder, tuple(types)))
    if not models:
        raise KgtoolError("nothing to evaluate: give --run RUN (repeatable) and/or --random")
    return models


def _scenes_ref_of(episodes_artifact: Artifact) -> str | None:
    """The scenes artifact an episode list was drawn from (its manifest's upstream), when recorded."""
    for u in episodes_artifact.manifest.get("upstream", []):
        if u.get("stage") == "scenes" and u.get("path") and Path(u["path"]).is_dir():
            return u["path"]
    return None


def check_inputs(models: Sequence[EvalModel], episodes: Sequence[Episode], scene_set, source: str) -> None:
    """The bad inputs the issue names: floorplans absent from the scenes, unknown start states, targets the
    models' vocabularies do not have."""
    present = set(scene_set.scenes)
    missing = sorted({e.floorplan for e in episodes} - present)
    if missing:
        listed = ", ".join(f"FloorPlan{f}" for f in missing[:6]) + (" ..." if len(missing) > 6 else "")
        raise KgtoolError(
            f"{source}: the episode list uses floorplans not in scenes {scene_set.artifact.ref}: {listed}"
        )
    targets = sorted({e.target for e in episodes})
    for m in models:
        if m.run is None:  # the built-in Random baseline has no vocabulary of its own
            continue
        vocab = set(m.types)
        absent = [t for t in targets if t not in vocab]
        if absent:
            raise KgtoolError(
                f"run {m.run.ref if m.run else m.label} was trained on a vocabulary of {len(m.types)} types without "
                f"the episode targets {', '.join(absent)} ({source})"
            )
    by_fp: dict[int, list[Episode]] = {}
    for e in episodes:
        by_fp.setdefault(e.floorplan, []).append(e)
    for fp, eps in by_fp.items():
        lookup = StateLookup(scene_set.world(fp).states)
        for e in eps:
            if lookup.get(e.start) is None:
                raise KgtoolError(f"{source}: episode {e.id}: start {e.start} is not a state of FloorPlan{fp} "
                                  f"in scenes {scene_set.artifact.ref}")


# ----------------------------------------------------------------------------------------------------------
# the loop
# ----------------------------------------------------------------------------------------------------------
def _select_state(state: Any, keep):
    """Rows ``keep`` of a recurrent state (None, a tensor, or nested tuples/lists/dicts of tensors)."""
    import torch

    if state is None:
        return None
    if isinstance(state, torch.Tensor):
        return state[keep]
    if isinstance(state, tuple):
        return tuple(_select_state(s, keep) for s in state)
    if isinstance(state, list):
        return [_select_state(s, keep) for s in state]
    if isinstance(state, dict):
        return {k: _select_state(v, keep) for k, v in state.items()}
    raise TypeError(f"cannot select rows of a recurrent state of type {type(state).__name__}")


def chunk_seed(eval_seed: int, floorplan: int) -> int:
    """The random-generator seed of one chunk: the same for every model (common random numbers)."""
    return zlib.crc32(f"kgtool-eval|{eval_seed}|{floorplan}".encode()) & 0x7FFFFFFF


def run_episodes(
    model: EvalModel,
    world,
    episodes: Sequence[Episode],
    stop: str,
    max_steps: int,
    seed: int,
    parent_types: Sequence[str] = (),
    reward_probs: np.ndarray | None = None,
    reward_cfg=None,
    eval_seed: int = 0,
) -> list[EpisodeTrace]:
    """Run a batch of episodes of ONE world with one model; returns one trace per episode, in order.

    ``reward_probs``: (V, V) Pr(target | type) table of the room (``PartialRewardMatrix.prob_table``), or
    None to score rewards without parent rewards.
    """
    import torch

    from kgtool.rewards.shaping import RewardConfig, batch_step_reward

    if stop not in STOP_RULES:
        raise KgtoolError(f"unknown stopping rule {stop!r}; use {' or '.join(STOP_RULES)}")
    reward_cfg = reward_cfg or RewardConfig()
    n = len(episodes)
    lookup = StateLookup(world.states)
    starts = np.array([lookup.get(e.start) for e in episodes], dtype=np.int64)
    builder = model.builder
    types = list(builder.types)
    tgt_idx = np.array([types.index(e.target) if e.target in types else 0 for e in episodes], dtype=np.int64)
    goal_by_type = {t: world.goal_mask(t) for t in {e.target for e in episodes}}
    goal = np.stack([goal_by_type[e.target] for e in episodes])  # (n, S) bool
    feats = builder.features(world)  # (S, V, 4) tensor
    visible_all = (feats[..., 0] > 0).numpy()  # (S, V)
    probs_table = reward_probs if reward_probs is not None else np.zeros((len(types), len(types)))
    parent_probs = probs_table[tgt_idx]  # (n, V)

    gen = torch.Generator().manual_seed(seed)
    state = starts.copy()
    prev = np.full(n, NO_ACTION, dtype=np.int64)
    length = np.zeros(n, dtype=np.int64)
    success = np.zeros(n, dtype=bool)
    ended = np.array([END_LIMIT] * n, dtype=object)
    reward = np.zeros(n, dtype=np.float64)
    seen = np.zeros((n, len(types)), dtype=bool)
    traces: list[list[int]] = [[int(s)] for s in starts]
    actions: list[list[int]] = [[] for _ in range(n)]
    alive = np.arange(n)
    h = model.model.initial_state(n)
    trans = world.transitions
    cache = getattr(model.model, "rollout_cache", None)
    import contextlib

    with torch.no_grad(), (cache() if cache is not None else contextlib.nullcontext()):
        for _ in range(max_steps):
            if alive.size == 0:
                break
            obs = builder.build(world, state[alive], torch.from_numpy(tgt_idx[alive]), prev[alive])
            logits, _, h = model.model(obs, h)
            p = torch.softmax(logits.float(), dim=-1)
            a = torch.multinomial(p, 1, generator=gen).squeeze(1).numpy().astype(np.int64)
            length[alive] += 1
            nxt = trans[state[alive], a].astype(np.int64)
            is_done = a == DONE
            vis = goal[alive, nxt]
            env_hit = (~is_done & vis) if stop == "sampled+env" else np.zeros(len(alive), dtype=bool)
            ends = is_done | env_hit
            r, new_seen = batch_step_reward(reward_cfg, ends, vis, visible_all[nxt], seen[alive], parent_probs[alive])
            reward[alive] += r
            seen[alive] = new_seen
            state[alive] = nxt
            for row, s, d, act in zip(alive.tolist(), nxt.tolist(), is_done.tolist(), a.tolist()):
                actions[row].append(act)
                if not d:
                    traces[row].append(s)
            prev[alive] = a
            good = ends & vis
            success[alive[good]] = True
            ended[alive[is_done & vis]] = END_DONE
            ended[alive[is_done & ~vis]] = END_DONE_EARLY
            ended[alive[env_hit]] = END_ENV
            keep = ~ends
            if not keep.all():
                alive = alive[keep]
                h = _select_state(h, torch.from_numpy(keep))
    out = []
    parent_set = set(parent_types)
    for i, e in enumerate(episodes):
        seen_parents: list[str] = []
        if parent_set:
            for s in traces[i]:
                for t in world.visible_types(s):
                    if t in parent_set and t not in seen_parents:
                        seen_parents.append(t)
        res = EpisodeResult(
            model=model.label, seed=eval_seed, episode_id=e.id, room=e.room, floorplan=e.floorplan, target=e.target,
            optimal_length=e.optimal_length, success=bool(success[i]), length=int(length[i]),
            reward=float(reward[i]), ended_by=str(ended[i]), parents_seen=tuple(seen_parents),
        )
        in_view = np.flatnonzero(goal[i, traces[i]])
        out.append(EpisodeTrace(res, traces[i], actions=actions[i],
                                target_seen_step=int(in_view[0]) if in_view.size else -1))
    return out


# ----------------------------------------------------------------------------------------------------------
# parallel execution
# ----------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Task:
    model: int  # index into the models
    stop: str
    seed: int  # evaluation seed (offset included)
    floorplan: int
    episodes: tuple[int, ...]  # indices into the episode list


_WORK: dict[str, Any] = {}  # the worker's context: models, scene set, episodes, M tables (inherited on fork)


def _set_context(ctx: dict[str, Any]) -> None:
    _WORK.clear()
    _WORK.update(ctx)


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)
    os.environ["OMP_NUM_THREADS"] = "1"


def _run_task(task: _Task) -> tuple[_Task, list[EpisodeTrace]]:
    models: list[EvalModel] = _WORK["models"]
    episodes: list[Episode] = _WORK["episodes"]
    scene_set = _WORK["scene_set"]
    cfg: EvalConfig = _WORK["cfg"]
    m = models[task.model]
    eps = [episodes[i] for i in task.episodes]
    room = eps[0].room
    limit = cfg.max_steps_living_room if room == "living_room" else cfg.max_steps
    world = scene_set.world(task.floorplan)
    probs = _WORK["reward_tables"].get((task.model, room))
    parents = _WORK["parents"].get(room, ())
    t0 = time.perf_counter()
    traces = run_episodes(m, world, eps, task.stop, limit, chunk_seed(task.seed, task.floorplan), parents, probs,
                          eval_seed=task.seed)
    share = (time.perf_counter() - t0) / max(1, len(traces))
    for t in traces:
        t.seconds = share
    return task, traces


def run_all(
    models: Sequence[EvalModel],
    episodes: Sequence[Episode],
    scene_set,
    cfg: EvalConfig,
    reward_tables: dict[tuple[int, str], np.ndarray] | None = None,
    parents: dict[str, Sequence[str]] | None = None,
    on_chunk: Callable[[int], None] | None = None,
) -> dict[str, list[EpisodeTrace]]:
    """Every (stop rule, model, seed, episode), in parallel; ``{stop: traces}``, traces in a fixed order."""
    import torch

    by_fp: dict[int, list[int]] = {}
    for i, e in enumerate(episodes):
        by_fp.setdefault(e.floorplan, []).append(i)
    tasks = [
        _Task(mi, stop, cfg.seed + s, fp, tuple(idx))
        for stop in cfg.stop for mi in range(len(models)) for s in range(cfg.seeds) for fp, idx in by_fp.items()
    ]
    # longest first (living rooms have twice the step limit; bigger chunks), for a balanced pool
    tasks.sort(key=lambda t: -(len(t.episodes) * (2 if episodes[t.episodes[0]].room == "living_room" else 1)))
    # build every world once here, so that forked workers inherit the precomputed arrays
    for fp in by_fp:
        w = scene_set.world(fp)
        for m in models:
            m.builder.features(w)
    _set_context({"models": list(models), "episodes": list(episodes), "scene_set": scene_set, "cfg": cfg,
                  "reward_tables": reward_tables or {}, "parents": dict(parents or {})})
    workers = cfg.workers or available_cores()
    workers = max(1, min(workers, len(tasks)))
    done: dict[_Task, list[EpisodeTrace]] = {}
    old_threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        if workers == 1:
            for t in tasks:
                _, traces = _run_task(t)
                done[t] = traces
                if on_chunk:
                    on_chunk(len(t.episodes))
        else:
            try:
                ctx = mp.get_context("fork")
            except ValueError:  # pragma: no cover - platforms without fork
                raise KgtoolError("parallel evaluation needs the 'fork' start method; use --workers 1") from None
            with ctx.Pool(workers, initializer=_init_worker) as pool:
                for t, traces in pool.imap_unordered(_run_task, tasks, chunksize=1):
                    done[t] = traces
                    if on_chunk:
                        on_chunk(len(t.episodes))
    finally:
        torch.set_num_threads(old_threads)
        _WORK.clear()
    out: dict[str, list[EpisodeTrace]] = {s: [] for s in cfg.stop}
    order = sorted(done, key=lambda t: (cfg.stop.index(t.stop), t.model, t.seed, t.floorplan))
    for t in order:
        out[t.stop].extend(done[t])
    return out


# ----------------------------------------------------------------------------------------------------------
# the stage
# ----------------------------------------------------------------------------------------------------------
def validate_config(cfg: EvalConfig) -> None:
    if cfg.report not in REPORT_FORMATS:
        raise KgtoolError(f"unknown report format {cfg.report!r}; use {' or '.join(REPORT_FORMATS)}")
    bad = [s for s in cfg.stop if s not in STOP_RULES]
    if bad or not cfg.stop:
        raise KgtoolError(f"unknown stopping rule {', '.join(bad) or '(none)'}; use {' or '.join(STOP_RULES)}")
    if len(set(cfg.stop)) != len(cfg.stop):
        raise KgtoolError("a stopping rule is given twice")
    if cfg.seeds < 1:
        raise KgtoolError(f"--seeds must be at least 1, got {cfg.seeds}")
    if cfg.max_steps < 1 or cfg.max_steps_living_room < 1:
        raise KgtoolError("step limits must be at least 1")
    if cfg.workers < 0:
        raise KgtoolError(f"--workers must be 0 (all cores) or more, got {cfg.workers}")
    if not cfg.runs and not cfg.random:
        raise KgtoolError("nothing to evaluate: give --run RUN (repeatable) and/or --random")


def attach_visual_features(store: ArtifactStore, models: Sequence[EvalModel], scene_set,
                           floorplans: Sequence[int]) -> list[Artifact]:
    """Models that read ResNet feature maps (``ModelSpec.needs_features``) get a visual observation builder
    over the scene set's features artifact (or, without one, the scenes' own SAVN feature files); every
    floorplan's maps are opened here, so a missing one is one clear error before any work starts."""
    from kgtool.agents.registry import model_spec

    used: dict[str, Artifact] = {}
    for m in models:
        if m.run is None:
            continue
        try:
            needs = model_spec(m.model_name).needs_features
        except KgtoolError:
            needs = False
        if not needs:
            continue
        from kgtool.vision.feature_set import load_features
        from kgtool.vision.observe import VisualObservationBuilder

        if not isinstance(m.builder, VisualObservationBuilder):
            try:
                fs = load_features(store, scenes=scene_set.artifact)
            except KgtoolError:
                fs = None  # the scenes' own SAVN resnet18_featuremap.hdf5 files, if they have them
            m.builder = VisualObservationBuilder.wrap(m.builder, fs)
            if fs is not None:
                used[fs.artifact.ref] = fs.artifact
        for fp in floorplans:
            m.builder.maps(scene_set.world(fp), [0])
    return list(used.values())


def _reward_tables(store: ArtifactStore, models: Sequence[EvalModel], rooms: Sequence[str]
                   ) -> tuple[dict[tuple[int, str], np.ndarray], dict[str, Artifact]]:
    """Per (model, room) the Pr(target | type) table of the room's M, from the run's upstream when it names
    one, else the latest m/<room>; rooms without an M artifact score rewards without parent rewards."""
    from kgtool.rewards.matrix import load_partial_reward_matrix

    tables: dict[tuple[int, str], np.ndarray] = {}
    used: dict[str, Artifact] = {}
    for room in rooms:
        for mi, m in enumerate(models):
            ref = None
            up = m.upstream.get("m")
            if isinstance(up, dict):
                up = up.get(room)
            if isinstance(up, (list, tuple)):
                up = next((a for a in up if getattr(a, "name", None) == room), None)
            if isinstance(up, Artifact) and up.name == room:
                ref = str(up.path)
            try:
                matrix = load_partial_reward_matrix(store, room, ref)
            except KgtoolError:
                continue
            tables[(mi, room)] = matrix.prob_table(m.builder.types)
            if matrix.artifact is not None:
                used[room] = matrix.artifact
    return tables, used


def evaluate(store: ArtifactStore, cfg: EvalConfig, force: bool = False,
             rooms: dict[str, RoomType] | None = None) -> EvalResult:
    """The ``eval`` stage: evaluate each run (and Random) on one episode list and write the report."""
    validate_config(cfg)

    rooms = DEFAULT_ROOMS if rooms is None else rooms
    models = load_models(store, cfg)
    if cfg.episodes is None and not store.versions("episodes", "default"):
        # no episode list yet: draw the default one (250 per room from the test floorplans) once
        ep_res = generate_episodes(store, EpisodesConfig(scenes=cfg.scenes), rooms=rooms)
        ep_artifact, episodes = ep_res.artifact, ep_res.episodes
    else:
        ep_artifact, episodes = load_episodes(store, cfg.episodes)
    source = f"episodes {ep_artifact.ref}"
    from kgtool.scenes.store import load_scene_set

    scene_set = load_scene_set(store, cfg.scenes if cfg.scenes is not None else _scenes_ref_of(ep_artifact))
    check_inputs(models, episodes, scene_set, source)
    feature_artifacts = attach_visual_features(store, models, scene_set, sorted({e.floorplan for e in episodes}))
    reachable = [e for e in episodes if e.optimal_length >= 1]
    if not reachable:
        raise KgtoolError(f"{source}: no episode has a reachable target")
    episodes = reachable
    room_names = list(dict.fromkeys(e.room for e in episodes))
    for r in room_names:
        room_by_name(r, rooms)
    tables, m_used = _reward_tables(store, models, room_names)
    params = asdict(cfg)
    params.pop("workers")
    params["runs"] = [m.run.ref for m in models if m.run is not None]
    # references as resolved, so that "default", a folder path or None naming the same list reuse one version
    params["episodes"] = ep_artifact.ref
    params["scenes"] = scene_set.artifact.ref
    params["stop"] = list(cfg.stop)
    inputs = {f"checkpoint_{i}": m.checkpoint for i, m in enumerate(models) if m.checkpoint is not None}
    upstream = ([ep_artifact, scene_set.artifact] + [m.run for m in models if m.run is not None]
                + list(m_used.values()) + feature_artifacts)
    build = store.begin("eval", cfg.name, params=params, inputs=inputs, upstream=upstream)
    report_name = "report.html" if cfg.report == "html" else "report.md"
    if build.existing is not None and not force:
        table = json.loads(build.existing.file("results.json").read_text())["table1"]
        return EvalResult(build.existing, True, build.existing.file(report_name), table, ep_artifact, len(episodes))

    parents = {r: room_by_name(r, rooms).parents for r in room_names}
    total = len(episodes) * len(models) * cfg.seeds * len(cfg.stop)
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(TextColumn("evaluating"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                  console=Console(stderr=True), transient=True) as progress:
        task = progress.add_task("eval", total=total)
        traces = run_all(models, episodes, scene_set, cfg, tables, parents,
                         on_chunk=lambda k: progress.advance(task, k))

    from kgtool.evaluate.report import write_report

    with build as workdir:
        summary = write_report(
            workdir, cfg=cfg, models=models, episodes=episodes, traces=traces, scene_set=scene_set,
            episodes_artifact=ep_artifact, m_artifacts=m_used, rooms=rooms,
        )
        build.extra["summary"] = summary["table1"]
    assert build.artifact is not None
    return EvalResult(build.artifact, False, build.artifact.file(report_name), summary["table1"], ep_artifact,
                      len(episodes))
