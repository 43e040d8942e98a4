"""Honest ends of a training run: weights that stopped being numbers, and a policy no better than Random.

* :class:`NonFiniteGuard` looks at the run's weights and Adam state (the shared model of the local backend, the
  parameter server's weights pulled before each checkpoint on Ray) and raises :class:`NonFiniteWeights` at the
  first NaN or infinity, before a checkpoint is written: a non-finite loss or gradient reaches the weights with
  the update it feeds, so this one check covers all three, and no checkpoint ever holds a non-finite number.
* :func:`clip_finite_gradient` is a worker's gradient clipping: an update whose gradient is not finite is skipped
  and reported (counted in the manifest as ``skipped_updates``), never applied; :data:`SKIPS_IN_A_ROW` of them in a
  row stop the run.
* :func:`random_success_rate` is the exact expected success rate of the paper's Random baseline (each of the six
  actions with probability 1/6, Done included) on a list of episodes: a dynamic programme over the steps left,
  once per validation list, a fraction of a second. :func:`not_above_random` is the warning a run ends with when
  its best validation SR is not above it.
"""

from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from kgtool.actions import DONE
from kgtool.errors import KgtoolError


class NonFiniteWeights(KgtoolError):
    """The run's weights (or optimiser state) hold a NaN or an infinity."""


SKIPS_IN_A_ROW = 20
"""A worker whose last this many updates all had a non-finite gradient stops the run (it diverged)."""


def clip_finite_gradient(named: Sequence[tuple[str, Any]], max_norm: float, loss: Any) -> str | None:
    """Clip the gradients of ``named`` (name, parameter) to a total norm of ``max_norm``, as
    ``torch.nn.utils.clip_grad_norm_`` does; when that norm is not finite, leave them and return what was wrong
    (the parameters whose gradient holds a NaN or an infinity, and the loss), so the caller skips the update
    instead of writing NaN into the shared weights (clipping by a non-finite norm turns every gradient into NaN
    or zero)."""
    import torch  # lazy: torch

    grads = [(n, p.grad) for n, p in named if p.grad is not None]
    if not grads:
        return None
    norms = torch.stack([torch.linalg.vector_norm(g.detach()) for _, g in grads])
    total = torch.linalg.vector_norm(norms)
    if bool(torch.isfinite(total)):
        coef = float(max_norm) / (float(total) + 1e-6)
        if coef < 1.0:
            for _, g in grads:
                g.detach().mul_(coef)
        return None
    bad = [f"{n} ({'NaN' if bool(torch.isnan(g).any()) else 'inf'})" for (n, g), v in zip(grads, norms)
           if not bool(torch.isfinite(v))]
    value = float(loss.detach()) if torch.is_tensor(loss) else float("nan")
    return f"non-finite gradient in {', '.join(bad) or 'the total norm'} (loss {value:.6g})"


def is_finite(t: Any) -> bool:
    """True when the tensor holds no NaN and no infinity, also while another process writes it.

    ``torch.isfinite`` of a tensor that a worker is updating in shared memory can say False of values that are
    finite before and after the write (benchmarks/racy_isfinite.py: 205 of 1,525 looks in 10 s, a copy taken at once
    always finite): each element seems to be read twice, and the two reads differ. A copy reads each element
    once, so a False is checked again on a copy.
    """
    import torch  # lazy: torch

    return bool(torch.isfinite(t).all()) or bool(torch.isfinite(t.clone()).all())


def first_nonfinite(model: Any, optimizer: Any = None) -> str | None:
    """The name of the first tensor of the model's state (then the optimiser's) holding a NaN or an infinity."""
    import torch  # lazy: torch

    for name, t in model.state_dict().items():
        if torch.is_tensor(t) and t.is_floating_point() and not is_finite(t):
            return f"weight {name}"
    if optimizer is not None:
        for i, st in enumerate(optimizer.state_dict().get("state", {}).values()):
            for key, t in st.items():
                if torch.is_tensor(t) and t.is_floating_point() and not is_finite(t):
                    return f"Adam's {key} of parameter {i}"
    return None


class NonFiniteGuard:
    """Checks the weights at every checkpoint and, between checkpoints, at most every ``every_s`` seconds."""

    def __init__(self, name: str, checkpoints: Path, every_s: float = 1.0):
        self.name, self.checkpoints, self.every_s = name, Path(checkpoints), every_s
        self._last = 0.0

    def check(self, model: Any, optimizer: Any, episodes: int, force: bool = True) -> None:
        """Raise :class:`NonFiniteWeights` naming the episode when the weights are not finite (``force`` False:
        only when ``every_s`` passed since the last look)."""
        now = time.monotonic()
        if not force and now - self._last < self.every_s:
            return
        self._last = now
        bad = first_nonfinite(model, optimizer)
        if bad is None:
            return
        found = sorted(self.checkpoints.glob("checkpoint-ep*.pt"))
        keep = f"its latest checkpoint stays {found[-1].name}, the last finite one" if found else \
            "no checkpoint was written"
        raise NonFiniteWeights(f"training diverged: {bad} is not finite (NaN or infinity) at episode {episodes:,}; "
                               f"the run stopped and {keep}; try a smaller --lr, then `kgtool train --resume "
                               f"{self.name}` continues from it")


def random_success_rate(worlds: Sequence[Any], episodes: Sequence[Any]) -> float | None:
    """The exact expected success rate of the uniform random policy over ``episodes`` (EpisodeSpec: world index,
    target, start, max_steps) in ``worlds`` (EnvWorld: transitions (S, 6), goal masks); None for no episodes.

    p_k(s), the chance of success with k steps left from state s: p_0 = 0 and
    p_k(s) = (goal(T[s, Done]) + sum over the five moves a of p_{k-1}(T[s, a])) / 6."""
    if not episodes:
        return None
    by_world: dict[int, list[Any]] = defaultdict(list)
    for e in episodes:
        by_world[int(e.world)].append(e)
    total = 0.0
    for wi, eps in by_world.items():
        w = worlds[wi]
        trans = np.asarray(w.transitions, dtype=np.int64)
        n_actions = trans.shape[1]
        moves = [a for a in range(n_actions) if a != DONE]
        targets = sorted({int(e.target) for e in eps})
        goal_after_done = np.stack([np.asarray(w.goal[t], dtype=np.float64)[trans[:, DONE]] for t in targets], axis=1)
        col = {t: j for j, t in enumerate(targets)}
        want: dict[int, list[Any]] = defaultdict(list)
        for e in eps:
            want[int(e.max_steps)].append(e)
        p = np.zeros_like(goal_after_done)  # (S, targets): p_k
        for k in range(1, max(want) + 1):
            p = (goal_after_done + sum(p[trans[:, a]] for a in moves)) / n_actions
            for e in want.get(k, []):
                total += float(p[int(e.start), col[int(e.target)]])
    return total / len(episodes)


def not_above_random(best: dict[str, Any] | None, random_sr: float | None) -> str | None:
    """The warning a run ends with when its best validation SR is not above Random's on the same episodes."""
    if best is None or random_sr is None or float(best["sr"]) > random_sr:
        return None
    return (f"warning: the best validation SR, {float(best['sr']):.1%} ({best.get('checkpoint')}), is not above "
            f"Random's {random_sr:.1%} on the same {best.get('val_episodes', '?')} validation episodes: the policy "
            "did not learn to find targets (a smaller --lr or more episodes may)")
