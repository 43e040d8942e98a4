"""The reward shaping of MJOLNIR (paper, Algorithm 1), as small pure functions.

Two entry points compute the same thing:

* :func:`batch_step_reward` — vectorised over a batch of episodes (numpy), what the trainer and the
  simulator call once per step;
* :class:`EpisodeReward` — one episode, one step at a time, with a breakdown of each step's reward; written
  independently of the batch code so that the tests can check one against the other.

The rules (defaults, the paper's algorithm as we read it; ``docs/rewards.md`` gives the reasoning):

1. A *parent* of the current target is a type ``p`` with ``Pr(t | p) > 0`` in the partial reward matrix
   (``parent_probs``; zero for every other type).
2. On a step that is not Done, every parent that is visible and not in the episode's seen list is a
   candidate; the step's partial reward is ``R_p = Pr(t | p) * R_t * k`` of the best candidate (ties: the
   lowest type index). Only that parent joins the seen list (Algorithm 1: ``p <- argmax M[t]; SeenList <- p``),
   so a second parent that was visible at the same time can still pay later; ``seen_marks="visible"`` marks
   every visible parent instead.
3. Done while the target is visible: ``R_t`` plus the partial reward of that step, computed by rule 2
   (``done_partial="new"``: only parents not yet seen pay). ``done_partial="visible"`` follows the literal
   line order of Algorithm 1, which empties the seen list *before* computing the partial reward, so any
   visible parent pays on success.
4. Every other step (no partial reward, no target reward — including Done without the target) gets the step
   penalty ``-0.01``, exactly as the paper's case equation says ("otherwise"). ``penalty_always=True`` adds
   the penalty to partial-reward steps too, as SAVN-derived code does (``reward = STEP_PENALTY; reward +=
   partial``); a success never pays the penalty (SAVN's code replaces it by the goal reward).
5. Any Done ends the episode and empties its seen list; a new episode starts with an empty seen list
   (:func:`reset_seen`).

Quirks of the released code, off by default, for faithfulness studies (``RewardConfig.quirks``):

* ``"revisit-only"`` — a partial reward is paid only on a step whose new pose is already in the worker's
  list of visited poses (pass ``revisited``). The release never clears that list between episodes, so it
  soon holds nearly every pose (docs/rewards.md, ``benchmarks/release_revisits.py``);
* ``"no-reset"`` — the seen list is not emptied when an episode ends by the step limit; only a Done empties it,
  so it carries over into the next episode (:func:`reset_seen` keeps those rows);
* ``"substring"`` — type names match by substring, so a visible ``Potato`` counts as a ``Pot`` and a visible
  ``SinkBasin`` as a ``Sink`` (pass ``types``; :func:`substring_target_visible` does the same for the target).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

import numpy as np

QUIRKS: tuple[str, ...] = ("revisit-only", "no-reset", "substring")


@dataclass(frozen=True)
class RewardConfig:
    """Parameters of the reward of one step (paper, Section 4 and Algorithm 1)."""

    target_reward: float = 5.0
    """R_t: paid on Done while the target is visible."""
    step_penalty: float = -0.01
    """Added on a step that earns neither a partial nor the target reward (negative)."""
    partial_scale: float = 0.1
    """k in R_p = Pr(t|p) * R_t * k."""
    partial: bool = True
    """Pay partial rewards at all (False: the plain SAVN reward, R_t on success, the penalty otherwise)."""
    penalty_always: bool = False
    """Also add the step penalty on steps that earn a partial reward (SAVN-derived code); never on success."""
    done_partial: str = "new"
    """On a successful Done: "new" = only parents not seen before pay; "visible" = any visible parent pays
    (Algorithm 1's literal line order, which empties the seen list first)."""
    seen_marks: str = "rewarded"
    """Which parents join the seen list on a paying step: "rewarded" (the one paid, Algorithm 1) or "visible"."""
    quirks: frozenset[str] = field(default_factory=frozenset)
    """Subset of QUIRKS reproducing the released code's behaviour (see the module docstring)."""

    def __post_init__(self) -> None:
        if self.done_partial not in ("new", "visible"):
            raise ValueError(f"done_partial must be 'new' or 'visible', not {self.done_partial!r}")
        if self.seen_marks not in ("rewarded", "visible"):
            raise ValueError(f"seen_marks must be 'rewarded' or 'visible', not {self.seen_marks!r}")
        quirks = frozenset(self.quirks)
        unknown = sorted(quirks - set(QUIRKS))
        if unknown:
            raise ValueError(f"unknown reward quirk(s) {', '.join(unknown)}; known: {', '.join(QUIRKS)}")
        object.__setattr__(self, "quirks", quirks)

    def partial_reward(self, prob: float | np.ndarray) -> float | np.ndarray:
        """R_p = Pr(t|p) * R_t * k."""
        return prob * self.target_reward * self.partial_scale


def substring_matrix(types: Sequence[str]) -> np.ndarray:
    """(V, V) bool: ``S[j, i]`` is True when type ``types[i]`` occurs inside the name ``types[j]``.

    The ``"substring"`` quirk: a visible type j counts as every type i whose name it contains.
    """
    names = list(types)
    return np.array([[a in b for a in names] for b in names], dtype=bool)


def substring_target_visible(visible: np.ndarray, target: np.ndarray, types: Sequence[str]) -> np.ndarray:
    """(B,) bool: the target counts as visible when any visible type's name contains the target's name."""
    visible = np.asarray(visible, dtype=bool)
    expanded = (visible.astype(np.int32) @ substring_matrix(types).astype(np.int32)) > 0
    return expanded[np.arange(len(expanded)), np.asarray(target, dtype=np.int64)]


def reset_seen(cfg: RewardConfig, seen: np.ndarray, new_episode: np.ndarray, ended_by_done: np.ndarray | None = None
               ) -> np.ndarray:
    """The seen lists at the start of new episodes: rows where ``new_episode`` is True are emptied.

    With the ``"no-reset"`` quirk only rows whose previous episode ended by a Done are emptied (pass
    ``ended_by_done``; :func:`batch_step_reward` already empties those).
    """
    seen = np.array(seen, dtype=bool, copy=True)
    mask = np.asarray(new_episode, dtype=bool)
    if "no-reset" in cfg.quirks:
        mask = mask & (np.zeros_like(mask) if ended_by_done is None else np.asarray(ended_by_done, dtype=bool))
    seen[mask] = False
    return seen


def batch_step_reward(
    cfg: RewardConfig,
    done: np.ndarray,
    target_visible: np.ndarray,
    visible: np.ndarray,
    seen: np.ndarray,
    parent_probs: np.ndarray,
    revisited: np.ndarray | None = None,
    types: Sequence[str] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Reward of one step for a batch of B episodes, and the updated seen lists.

    done: (B,) bool, the action was Done. target_visible: (B,) bool, the target counts as visible (the
    success test). visible: (B, V) bool, the types visible in the new frame. seen: (B, V) bool, the parents
    already paid in this episode. parent_probs: (B, V) float, Pr(target_b | type) (0 for non-parents), e.g.
    ``m.prob_table(types)[targets]``. revisited: (B,) bool, needed by the ``"revisit-only"`` quirk.
    types: the vocabulary, needed by the ``"substring"`` quirk.

    Returns (reward (B,) float64, new_seen (B, V) bool). Rows where ``done`` is True have an empty seen list
    (the episode ended).
    """
    done = np.asarray(done, dtype=bool).reshape(-1)
    target_visible = np.asarray(target_visible, dtype=bool).reshape(-1)
    visible = np.asarray(visible, dtype=bool)
    seen = np.asarray(seen, dtype=bool)
    probs = np.asarray(parent_probs, dtype=np.float64)
    b = done.shape[0]
    if visible.ndim != 2 or visible.shape[0] != b or seen.shape != visible.shape or probs.shape != visible.shape:
        raise ValueError(
            f"shapes disagree: done {done.shape}, target_visible {target_visible.shape}, visible {visible.shape}, "
            f"seen {seen.shape}, parent_probs {probs.shape}; expected (B,), (B,), (B, V), (B, V), (B, V)"
        )
    if target_visible.shape[0] != b:
        raise ValueError(f"target_visible has {target_visible.shape[0]} rows, done has {b}")

    if "substring" in cfg.quirks:
        if types is None or len(types) != visible.shape[1]:
            raise ValueError("the 'substring' quirk needs types (the vocabulary, one name per column)")
        visible = (visible.astype(np.int32) @ substring_matrix(types).astype(np.int32)) > 0

    success = done & target_visible
    is_parent = probs > 0
    new_seen = seen.copy()
    reward = np.zeros(b, dtype=np.float64)
    paid = np.zeros(b, dtype=bool)

    if cfg.partial:
        # which parents can pay: visible, a parent, and not yet seen (on success with done_partial="visible":
        # the seen list is emptied first, so any visible parent)
        ignore_seen = success if cfg.done_partial == "visible" else np.zeros(b, dtype=bool)
        candidates = visible & is_parent & (~seen | ignore_seen[:, None])
        # a Done without the target pays no partial reward (Algorithm 1 calls Partial only on the two branches)
        candidates &= (~done | success)[:, None]
        if "revisit-only" in cfg.quirks:
            if revisited is None:
                raise ValueError("the 'revisit-only' quirk needs revisited (B,) bool")
            candidates &= np.asarray(revisited, dtype=bool).reshape(-1)[:, None]
        scores = np.where(candidates, probs, -np.inf)
        best = np.argmax(scores, axis=1)  # first maximum: lowest type index on ties
        paid = candidates.any(axis=1)
        rows = np.nonzero(paid)[0]
        reward[rows] = cfg.partial_reward(probs[rows, best[rows]])
        if cfg.seen_marks == "visible":
            new_seen |= candidates
        else:
            new_seen[rows, best[rows]] = True

    reward[success] += cfg.target_reward
    penalty = ~success & (~paid | cfg.penalty_always)
    reward[penalty] += cfg.step_penalty
    new_seen[done] = False
    return reward, new_seen


@dataclass
class StepBreakdown:
    """What one step of :class:`EpisodeReward` paid, and why."""

    reward: float
    partial: float = 0.0
    parent: str | None = None  # the parent that paid the partial reward
    target: float = 0.0
    penalty: float = 0.0


class EpisodeReward:
    """The reward of one episode, step by step (a scalar, readable twin of :func:`batch_step_reward`).

    ``parent_probs`` maps each parent type of the current target to Pr(target | parent) (e.g. one row of the
    partial reward matrix, ``dict(zip(m.parents, m.values[i]))``). Visible types are given by name. Ties
    between equally likely new parents go to the first in ``parent_probs`` order (the batch version: the
    lowest type index), so give the dict in vocabulary order when comparing the two.
    """

    def __init__(self, cfg: RewardConfig, parent_probs: Mapping[str, float]):
        self.cfg = cfg
        self.parent_probs = {p: float(v) for p, v in parent_probs.items() if float(v) > 0}
        self.seen: list[str] = []
        self.total = 0.0
        self.steps: list[StepBreakdown] = []

    def new_episode(self, parent_probs: Mapping[str, float] | None = None, ended_by_done: bool = False) -> None:
        """Start a new episode (optionally with a new target's parents); the seen list empties (see quirks)."""
        if parent_probs is not None:
            self.parent_probs = {p: float(v) for p, v in parent_probs.items() if float(v) > 0}
        if "no-reset" not in self.cfg.quirks or ended_by_done:
            self.seen = []
        self.total = 0.0
        self.steps = []

    def _matches(self, parent: str, visible: Iterable[str]) -> bool:
        if "substring" in self.cfg.quirks:
            return any(parent in v for v in visible)
        return parent in visible

    def step(self, done: bool, target_visible: bool, visible: Iterable[str], revisited: bool = False) -> float:
        """The reward of one step: ``done`` = the action was Done, ``visible`` = the types in the new frame."""
        cfg = self.cfg
        visible = set(visible)
        success = bool(done and target_visible)
        out = StepBreakdown(0.0)
        if cfg.partial and (not done or success) and ("revisit-only" not in cfg.quirks or revisited):
            seen = set() if (success and cfg.done_partial == "visible") else set(self.seen)
            best_p, best_v = None, -1.0
            candidates = []
            for p, v in self.parent_probs.items():
                if p not in seen and self._matches(p, visible):
                    candidates.append(p)
                    if v > best_v:
                        best_p, best_v = p, v
            if best_p is not None:
                out.partial = float(cfg.partial_reward(best_v))
                out.parent = best_p
                marks = candidates if cfg.seen_marks == "visible" else [best_p]
                for p in marks:
                    if p not in self.seen:
                        self.seen.append(p)
        if success:
            out.target = cfg.target_reward
        if not success and (out.parent is None or cfg.penalty_always):
            out.penalty = cfg.step_penalty
        out.reward = out.partial + out.target + out.penalty
        if done:
            self.seen = []
        self.total += out.reward
        self.steps.append(out)
        return out.reward
