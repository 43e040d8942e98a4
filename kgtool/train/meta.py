"""The inner loop of models that adapt within an episode (SAVN): their rollout.

* the inner SGD step itself is the model's (:func:`kgtool.agents.savn.inner_update`, called from its forward);
* :func:`run_batch` — the trainer's batch loop for such a model (the model spec's ``rollout``, dispatched
  from :func:`kgtool.train.rollout.run_batch`): B episodes run to their end in one rollout, so the A3C loss covers
  the whole episode and reaches back through every inner step (SAVN updates once per episode, as its
  ``savn_train``); the recurrent state, which carries the adapted weights, is re-indexed only when episodes
  end instead of at every step.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import torch
import torch.nn.functional as F

from kgtool.train.loss import LossConfig, RolloutRecord


def _select(state: tuple, keep: torch.Tensor) -> tuple:
    return tuple(t[keep] for t in state)


def run_batch(model, env, episodes: Sequence, *, generator: torch.Generator, loss_cfg=None, rollout_steps: int = 50,
              update: Callable[[torch.Tensor], None] | None = None,
              before_rollout: Callable[[], None] | None = None) -> tuple[list[dict[str, Any]], int]:
    """:func:`kgtool.train.rollout.run_batch` for an in-episode-adapting model: the whole episode is one rollout
    (``rollout_steps`` is ignored), the state is re-indexed only when episodes end."""
    env.reset(episodes)
    n = len(episodes)
    training = update is not None
    if before_rollout is not None:
        before_rollout()
    state = model.initial_state(n)
    rows = env.active_rows()
    steps_taken = 0
    record = RolloutRecord(n)
    with torch.enable_grad() if training else torch.no_grad():
        while len(rows):
            idx = torch.from_numpy(rows)
            logits, value, state = model(env.observe(rows), state)
            logp_all = F.log_softmax(logits, dim=1)
            prob = logp_all.exp()
            action = torch.multinomial(prob.detach(), 1, generator=generator).squeeze(1)
            reward, _ = env.step(rows, action.numpy())
            steps_taken += len(rows)
            if training:
                record.add(idx, value, logp_all, prob, action, reward)
            still = env.active[rows]
            if not still.all():
                state = _select(state, torch.from_numpy(still))
            rows = rows[still]
        if update is not None and record:
            loss, _ = record.loss(torch.zeros(n), loss_cfg or LossConfig())
            update(loss)
    return env.results(), steps_taken
