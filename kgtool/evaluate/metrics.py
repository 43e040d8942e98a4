"""Navigation metrics: success, SPL, their aggregates over episodes, bootstrap intervals and seed spread.

Conventions (those of the released SAVN / MJOLNIR code, which the paper's numbers come from):

- path lengths count **nodes**: the optimal length ``l`` of an episode is the number of states on a shortest
  path from the start to any state where the target is visible (1 when the start already is one);
- the agent's length ``e`` is the number of actions it took, its final ``Done`` included, so an agent that
  walks a shortest path and then says Done has ``e == l`` and SPL 1;
- ``SPL_i = S_i * l_i / max(l_i, e_i)``; SR and SPL are means over episodes, reported over the episodes with
  ``l >= 1`` (all reachable ones) and ``l >= 5``.

Confidence intervals are percentile bootstraps over episodes (the sampling unit); with several evaluation
seeds each episode's value is first averaged over the seeds, so the interval is paired across seeds. The
spread over seeds is reported separately (standard deviation of the per-seed means).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from kgtool.errors import KgtoolError

#: the optimal-length thresholds of the paper's tables
THRESHOLDS: tuple[int, ...] = (1, 5)

#: how an episode ended
END_DONE = "done"  # the agent said Done with the target visible (success)
END_DONE_EARLY = "done-not-visible"  # the agent said Done without the target visible (failure)
END_ENV = "env"  # the environment saw the target and stopped the episode (--stop sampled+env, success)
END_LIMIT = "step-limit"  # ran out of steps (failure)
END_KINDS = (END_DONE, END_DONE_EARLY, END_ENV, END_LIMIT)


def spl(success: bool | np.ndarray, optimal_length, agent_length) -> np.ndarray | float:
    """Success weighted by path length, ``S * l / max(l, e)`` (vectorised; lengths in nodes).

    An episode whose optimal length is not positive (target unreachable) scores 0.
    """
    s = np.asarray(success, dtype=bool)
    lo = np.asarray(optimal_length, dtype=np.float64)
    e = np.asarray(agent_length, dtype=np.float64)
    denom = np.maximum(lo, e)
    with np.errstate(divide="ignore", invalid="ignore"):
        value = np.where(s & (lo > 0) & (denom > 0), lo / np.where(denom > 0, denom, 1.0), 0.0)
    return float(value) if value.ndim == 0 else value


@dataclass(frozen=True)
class EpisodeResult:
    """One evaluated episode of one model under one evaluation seed."""

    model: str  # the label of the evaluated model (run name, or "Random")
    seed: int  # evaluation seed of the action sampling
    episode_id: str  # id in the episode list
    room: str  # room type
    floorplan: int  # floorplan number
    target: str  # target object type
    optimal_length: int  # shortest path in nodes (1 at a goal state)
    success: bool  # ended by a successful Done (or by the environment under --stop sampled+env)
    length: int  # actions the agent took, the final Done included
    reward: float  # total shaped reward of the episode (target, step penalty, parent rewards)
    ended_by: str  # one of END_KINDS
    parents_seen: tuple[str, ...] = ()  # parent types of the room seen during the episode, in order

    @property
    def spl(self) -> float:
        return float(spl(self.success, self.optimal_length, self.length))

    def row(self) -> dict[str, Any]:
        d = asdict(self)
        d["spl"] = self.spl
        d["parents_seen"] = " ".join(self.parents_seen)
        return d


@dataclass(frozen=True)
class Metric:
    """A rate over episodes: mean over seeds, bootstrap 95 % interval over episodes, spread over seeds."""

    value: float  # fraction in [0, 1]: mean over seeds of the mean over episodes
    ci_low: float  # lower end of the bootstrap interval
    ci_high: float  # upper end of the bootstrap interval
    seed_std: float  # standard deviation of the per-seed means (0 with one seed)
    per_seed: tuple[float, ...]  # the per-seed means, in seed order

    def pct(self, digits: int = 1) -> str:
        """``"65.3 [62.3, 68.2]"`` in percent."""
        return f"{100 * self.value:.{digits}f} [{100 * self.ci_low:.{digits}f}, {100 * self.ci_high:.{digits}f}]"

    def to_dict(self) -> dict[str, Any]:
        return {"value": self.value, "ci95": [self.ci_low, self.ci_high], "seed_std": self.seed_std,
                "per_seed": list(self.per_seed)}


@dataclass(frozen=True)
class Summary:
    """SR and SPL (with intervals) over one subset of episodes."""

    n: int  # episodes in the subset (per seed)
    sr: Metric
    spl: Metric
    mean_length: float  # mean agent length over episodes and seeds
    mean_reward: float  # mean episode reward over episodes and seeds
    ended_by: dict[str, float] = field(default_factory=dict)  # fraction of episodes per END_KINDS

    def to_dict(self) -> dict[str, Any]:
        return {"n": self.n, "sr": self.sr.to_dict(), "spl": self.spl.to_dict(), "mean_length": self.mean_length,
                "mean_reward": self.mean_reward, "ended_by": self.ended_by}


def bootstrap_ci(
    values: Sequence[float] | np.ndarray,
    n_resamples: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values``; identical for identical ``seed``.

    An empty input gives ``(nan, nan)``; a single value gives a zero-width interval.
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    if v.size == 0:
        return float("nan"), float("nan")
    if not 0 < confidence < 1:
        raise KgtoolError(f"confidence must be in (0, 1), got {confidence}")
    rng = np.random.default_rng(seed)
    means = np.empty(n_resamples, dtype=np.float64)
    chunk = max(1, 4_000_000 // v.size)  # bound memory to ~32 MB of indices at a time
    for start in range(0, n_resamples, chunk):
        stop = min(n_resamples, start + chunk)
        idx = rng.integers(0, v.size, size=(stop - start, v.size))
        means[start:stop] = v[idx].mean(axis=1)
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(means, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def rate(matrix: np.ndarray, n_resamples: int = 2000, seed: int = 0) -> Metric:
    """A :class:`Metric` from an (episodes, seeds) matrix of per-episode values."""
    m = np.asarray(matrix, dtype=np.float64)
    if m.ndim == 1:
        m = m[:, None]
    if m.shape[0] == 0:
        nan = float("nan")
        return Metric(nan, nan, nan, nan, tuple(nan for _ in range(m.shape[1])))
    per_seed = m.mean(axis=0)
    lo, hi = bootstrap_ci(m.mean(axis=1), n_resamples=n_resamples, seed=seed)
    std = float(per_seed.std(ddof=1)) if per_seed.size > 1 else 0.0
    return Metric(float(per_seed.mean()), lo, hi, std, tuple(float(x) for x in per_seed))


def summarize(
    results: Iterable[EpisodeResult],
    min_length: int = 1,
    n_resamples: int = 2000,
    seed: int = 0,
) -> Summary:
    """SR / SPL over the episodes with ``optimal_length >= min_length``, of ONE model.

    Every seed must cover the same episodes (the evaluator guarantees it); episodes are matched by id.
    """
    rows = [r for r in results if r.optimal_length >= min_length]
    seeds = sorted({r.seed for r in rows})
    ids = sorted({r.episode_id for r in rows})
    models = {r.model for r in rows}
    if len(models) > 1:
        raise KgtoolError(f"summarize() got several models at once: {sorted(models)}")
    if not rows:
        nan = float("nan")
        empty = Metric(nan, nan, nan, nan, ())
        return Summary(0, empty, empty, nan, nan, {})
    id_pos = {e: i for i, e in enumerate(ids)}
    seed_pos = {s: j for j, s in enumerate(seeds)}
    succ = np.full((len(ids), len(seeds)), np.nan)
    spls = np.full((len(ids), len(seeds)), np.nan)
    for r in rows:
        i, j = id_pos[r.episode_id], seed_pos[r.seed]
        succ[i, j] = float(r.success)
        spls[i, j] = r.spl
    if np.isnan(succ).any():
        raise KgtoolError("evaluation results are incomplete: some episodes are missing for some seeds")
    ended = {k: 0 for k in END_KINDS}
    for r in rows:
        ended[r.ended_by] = ended.get(r.ended_by, 0) + 1
    return Summary(
        n=len(ids),
        sr=rate(succ, n_resamples, seed),
        spl=rate(spls, n_resamples, seed),
        mean_length=float(np.mean([r.length for r in rows])),
        mean_reward=float(np.mean([r.reward for r in rows])),
        ended_by={k: v / len(rows) for k, v in ended.items()},
    )


def aggregate(
    results: Sequence[EpisodeResult],
    rooms: Sequence[str] | None = None,
    thresholds: Sequence[int] = THRESHOLDS,
    n_resamples: int = 2000,
    seed: int = 0,
) -> dict[str, dict[str, Any]]:
    """Every table's numbers: ``{model: {"overall": {L: Summary}, "rooms": {room: {L: Summary}}}}``.

    Models keep their first-seen order; rooms default to those present, in first-seen order.
    """
    by_model: dict[str, list[EpisodeResult]] = {}
    for r in results:
        by_model.setdefault(r.model, []).append(r)
    if rooms is None:
        rooms = list(dict.fromkeys(r.room for r in results))
    out: dict[str, dict[str, Any]] = {}
    for model, rows in by_model.items():
        overall = {t: summarize(rows, t, n_resamples, seed) for t in thresholds}
        per_room: dict[str, dict[int, Summary]] = {}
        for room in rooms:
            room_rows = [r for r in rows if r.room == room]
            per_room[room] = {t: summarize(room_rows, t, n_resamples, seed) for t in thresholds}
        out[model] = {"overall": overall, "rooms": per_room}
    return out


def aggregate_to_json(agg: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The :func:`aggregate` result as plain JSON-able data (keys ``"L>=1"``...)."""
    return {
        model: {
            "overall": {f"L>={t}": s.to_dict() for t, s in parts["overall"].items()},
            "rooms": {room: {f"L>={t}": s.to_dict() for t, s in by_t.items()}
                      for room, by_t in parts["rooms"].items()},
        }
        for model, parts in agg.items()
    }


def episodes_ended_otherwise(a: Sequence[EpisodeResult], b: Sequence[EpisodeResult]) -> int:
    """How many (episode, seed) runs of ``a`` end otherwise in ``b``: another outcome, length or ending, or
    absent from ``b`` (0: the two models played every episode of ``a`` alike)."""
    key = {(r.episode_id, r.seed): (r.success, r.length, r.ended_by) for r in b}
    return sum(key.get((r.episode_id, r.seed)) != (r.success, r.length, r.ended_by) for r in a)


def paired_difference(
    a: Sequence[EpisodeResult],
    b: Sequence[EpisodeResult],
    metric: str = "success",
    min_length: int = 1,
    n_resamples: int = 2000,
    seed: int = 0,
) -> Metric:
    """Mean of ``a - b`` over the episodes both models ran (paired by episode id, averaged over seeds),
    with a paired bootstrap interval: the interval excludes 0 when the models differ on these episodes.

    ``metric``: ``"success"`` or ``"spl"``.
    """
    if metric not in ("success", "spl"):
        raise KgtoolError(f"unknown metric {metric!r}; use success or spl")

    def per_episode(rows: Sequence[EpisodeResult]) -> dict[str, float]:
        acc: dict[str, list[float]] = {}
        for r in rows:
            if r.optimal_length >= min_length:
                acc.setdefault(r.episode_id, []).append(float(r.success) if metric == "success" else r.spl)
        return {k: float(np.mean(v)) for k, v in acc.items()}

    va, vb = per_episode(a), per_episode(b)
    ids = sorted(set(va) & set(vb))
    if not ids:
        nan = float("nan")
        return Metric(nan, nan, nan, nan, ())
    diff = np.array([va[i] - vb[i] for i in ids])
    lo, hi = bootstrap_ci(diff, n_resamples=n_resamples, seed=seed)
    return Metric(float(diff.mean()), lo, hi, 0.0, ())
