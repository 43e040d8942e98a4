"""The evaluation loop: every model on the same episodes, in parallel over the cores.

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

import contextlib
import multiprocessing as mp
import os
import time
import zlib
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from kgtool.actions import DONE, NO_ACTION
from kgtool.cores import available_cores
from kgtool.errors import KgtoolError
from kgtool.evaluate.config import EvalConfig, check_stop_rules
from kgtool.evaluate.episodes import Episode, StateLookup
from kgtool.evaluate.metrics import END_DONE, END_DONE_EARLY, END_ENV, END_LIMIT, EpisodeResult
from kgtool.evaluate.models import EvalModel
from kgtool.rewards.shaping import RewardConfig, batch_step_reward


@dataclass
class EpisodeTrace:
    """What a chunk returns per episode: the result, the visited states (start first), the actions taken and
    where the target was first in view (for the failure breakdown, ``kgtool.evaluate.failures``)."""

    result: EpisodeResult
    states: list[int]
    seconds: float = 0.0  # wall-clock share of its chunk (chunk time / episodes in the chunk)
    actions: list[int] = field(default_factory=list)  # every action taken, in ACTIONS order, the final Done included
    target_seen_step: int = -1  # index into ``states`` of the first state seeing the target (0 = start); -1 never


def _select_state(state: Any, keep):
    """Rows ``keep`` of a recurrent state (None, a tensor, or nested tuples/lists/dicts of tensors)."""
    import torch  # lazy: torch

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
    import torch  # lazy: torch

    check_stop_rules((stop,))
    reward_cfg = reward_cfg or RewardConfig()
    lookup = StateLookup(world.states)
    starts = np.array([lookup.get(e.start) for e in episodes], dtype=np.int64)
    types = list(model.builder.types)
    tgt_idx = np.array([types.index(e.target) if e.target in types else 0 for e in episodes], dtype=np.int64)
    goal_by_type = {t: world.goal_mask(t) for t in {e.target for e in episodes}}
    goal = np.stack([goal_by_type[e.target] for e in episodes])  # (n, S) bool
    feats = model.builder.features(world)  # (S, V, 4) tensor
    visible_all = (feats[..., 0] > 0).numpy()  # (S, V)
    probs_table = reward_probs if reward_probs is not None else np.zeros((len(types), len(types)))
    gen = torch.Generator().manual_seed(seed)
    batch = _Batch.at(starts, len(types))
    _step_until_done(model, world, batch, _Targets(tgt_idx, goal, visible_all, probs_table[tgt_idx]), stop,
                     max_steps, gen, reward_cfg)
    return _episode_traces(model, world, episodes, batch, goal, parent_types, eval_seed)


@dataclass
class _Targets:
    """Per episode (row): its target's index, the states that see it, and the reward's inputs."""

    index: np.ndarray  # (n,) target type index
    goal: np.ndarray  # (n, S) bool: the target is visible from the state
    visible_all: np.ndarray  # (S, V) bool: the types visible from each state
    parent_probs: np.ndarray  # (n, V) Pr(target | type) of the episode's target


@dataclass
class _Batch:
    """The running episodes' per-row state: where each is, what it did, how it ended."""

    state: np.ndarray
    prev: np.ndarray
    length: np.ndarray
    success: np.ndarray
    ended: np.ndarray
    reward: np.ndarray
    seen: np.ndarray
    traces: list[list[int]]
    actions: list[list[int]]

    @classmethod
    def at(cls, starts: np.ndarray, n_types: int) -> _Batch:
        """``len(starts)`` episodes at their start states, none ended (a step limit until one ends otherwise)."""
        n = len(starts)
        return cls(
            state=starts.copy(), prev=np.full(n, NO_ACTION, dtype=np.int64), length=np.zeros(n, dtype=np.int64),
            success=np.zeros(n, dtype=bool), ended=np.array([END_LIMIT] * n, dtype=object),
            reward=np.zeros(n, dtype=np.float64), seen=np.zeros((n, n_types), dtype=bool),
            traces=[[int(s)] for s in starts], actions=[[] for _ in range(n)],
        )


def _step_until_done(model: EvalModel, world, b: _Batch, tg: _Targets, stop: str, max_steps: int, gen,
                     reward_cfg) -> None:
    """Step every episode with sampled actions until each has ended or ``max_steps`` have been taken; the
    finished rows leave the batch (and their recurrent state) as they end."""
    import torch  # lazy: torch

    builder = model.builder
    alive = np.arange(len(b.state))
    h = model.model.initial_state(len(b.state))
    trans = world.transitions
    cache = getattr(model.model, "rollout_cache", None)
    with torch.no_grad(), (cache() if cache is not None else contextlib.nullcontext()):
        for _ in range(max_steps):
            if alive.size == 0:
                break
            obs = builder.build(world, b.state[alive], torch.from_numpy(tg.index[alive]), b.prev[alive])
            logits, _, h = model.model(obs, h)
            p = torch.softmax(logits.float(), dim=-1)
            a = torch.multinomial(p, 1, generator=gen).squeeze(1).numpy().astype(np.int64)
            b.length[alive] += 1
            nxt = trans[b.state[alive], a].astype(np.int64)
            is_done = a == DONE
            vis = tg.goal[alive, nxt]
            env_hit = (~is_done & vis) if stop == "sampled+env" else np.zeros(len(alive), dtype=bool)
            ends = is_done | env_hit
            r, new_seen = batch_step_reward(reward_cfg, ends, vis, tg.visible_all[nxt], b.seen[alive],
                                            tg.parent_probs[alive])
            b.reward[alive] += r
            b.seen[alive] = new_seen
            b.state[alive] = nxt
            for row, s, d, act in zip(alive.tolist(), nxt.tolist(), is_done.tolist(), a.tolist()):
                b.actions[row].append(act)
                if not d:
                    b.traces[row].append(s)
            b.prev[alive] = a
            good = ends & vis
            b.success[alive[good]] = True
            b.ended[alive[is_done & vis]] = END_DONE
            b.ended[alive[is_done & ~vis]] = END_DONE_EARLY
            b.ended[alive[env_hit]] = END_ENV
            keep = ~ends
            if not keep.all():
                alive = alive[keep]
                h = _select_state(h, torch.from_numpy(keep))


def _episode_traces(model: EvalModel, world, episodes: Sequence[Episode], b: _Batch, goal: np.ndarray,
                    parent_types: Sequence[str], eval_seed: int) -> list[EpisodeTrace]:
    """One trace per episode from the finished batch, with the parents it saw and when it first saw its target."""
    out = []
    parent_set = set(parent_types)
    for i, e in enumerate(episodes):
        seen_parents: list[str] = []
        if parent_set:
            for s in b.traces[i]:
                for t in world.visible_types(s):
                    if t in parent_set and t not in seen_parents:
                        seen_parents.append(t)
        res = EpisodeResult(
            model=model.label, seed=eval_seed, episode_id=e.id, room=e.room, floorplan=e.floorplan, target=e.target,
            optimal_length=e.optimal_length, success=bool(b.success[i]), length=int(b.length[i]),
            reward=float(b.reward[i]), ended_by=str(b.ended[i]), parents_seen=tuple(seen_parents),
        )
        in_view = np.flatnonzero(goal[i, b.traces[i]])
        out.append(EpisodeTrace(res, b.traces[i], actions=b.actions[i],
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
    import torch  # lazy: torch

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
    parents: Mapping[str, Sequence[str]] | None = None,
    on_chunk: Callable[[int], None] | None = None,
) -> dict[str, list[EpisodeTrace]]:
    """Every (stop rule, model, seed, episode), in parallel; ``{stop: traces}``, traces in a fixed order."""
    import torch  # lazy: torch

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
