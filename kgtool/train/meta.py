"""The inner loop of models that adapt within an episode (SAVN): the inner SGD step and the rollout.

* :func:`inner_update` — one SGD step of a :class:`~kgtool.agents.savn.SavnModel` episode batch on its learned
  interaction loss over the last ``k`` steps (per episode: each row adapts its own weights). In training the
  step is taken with ``create_graph=True``, so the episode's A3C loss differentiates through it to the
  initial weights and to the loss network: the exact second-order meta-gradient of SAVN's code, no
  first-order approximation. At evaluation (no grad) the same step is taken and its result detached.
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


def inner_update(model, s: list, wv: torch.Tensor, window: int) -> list[torch.Tensor]:
    """The adapted-weight deltas after one SGD step on the learned loss of the window that just ended.

    ``s`` is the model's state list (window inputs filled), ``wv`` the rows' target word vectors, ``window``
    the number of inner steps already taken (0 for the first). The window is recomputed from its stored
    inputs with the current weights (the same values as during the rollout: same features, dropout masks
    and starting state), the loss is summed over rows (rows are independent, so each row's gradient is its
    own), and the gradient of each linear layer is formed from its output gradients and inputs.
    """
    from kgtool.agents.savn import C0, D0, DELTAS, H0, P0, WIN_FEAT, WIN_MASK

    k, alpha = model.k, float(model.inner_lr)
    old = dict(zip(DELTAS, s[D0:]))
    create = model.training and torch.is_grad_enabled()
    with torch.enable_grad():
        h, c, p = s[H0], s[C0], s[P0]
        rows, taps = [], []
        for t in range(k):
            logits, _, h, c, tap = model._step(s[WIN_FEAT][:, t], wv, p, h, c, s[WIN_MASK][:, t],
                                               old if window > 0 else None)
            p = torch.softmax(logits, dim=1)
            rows.append(torch.cat([h, p], dim=1))
            taps.append(tap)
        loss = model.loss_net(torch.stack(rows, dim=1)).sum()
        if not loss.requires_grad:  # nothing to adapt (frozen weights)
            return list(s[D0:])
        outputs = [z for tap in taps for _, z, _ in tap]
        grads = iter(torch.autograd.grad(loss, outputs, create_graph=create, allow_unused=True))
        new = dict(old)
        u, vih, vhh = new["lstm_u"].clone(), new["lstm_vih"].clone(), new["lstm_vhh"].clone()
        for t, tap in enumerate(taps):
            for name, _, x in tap:
                g = next(grads)
                if g is None:
                    continue
                if name in ("conv", "pw"):
                    new[f"{name}_w"] = new[f"{name}_w"] - alpha * torch.einsum("bop,bcp->boc", g, x)
                    new[f"{name}_b"] = new[f"{name}_b"] - alpha * g.sum(dim=2)
                elif name == "lstm":
                    x_l, h_prev = x
                    slot = window * k + t
                    u[:, slot] = -alpha * g
                    vih[:, slot] = x_l
                    vhh[:, slot] = h_prev
                    new["lstm_b"] = new["lstm_b"] - 2.0 * alpha * g  # b_ih and b_hh both take the step
                else:  # glove, act, actor: (B, out) outputs of (B, in) inputs
                    new[f"{name}_w"] = new[f"{name}_w"] - alpha * g[:, :, None] * x[:, None, :]
                    new[f"{name}_b"] = new[f"{name}_b"] - alpha * g
        new["lstm_u"], new["lstm_vih"], new["lstm_vhh"] = u, vih, vhh
    out = [new[name] for name in DELTAS]
    return out if create else [t.detach() for t in out]


def _select(state: tuple, keep: torch.Tensor) -> tuple:
    return tuple(t[keep] for t in state)


def run_batch(model, env, episodes: Sequence, *, generator: torch.Generator, loss_cfg=None, rollout_steps: int = 50,
              update: Callable[[torch.Tensor], None] | None = None,
              before_rollout: Callable[[], None] | None = None) -> tuple[list[dict[str, Any]], int]:
    """:func:`kgtool.train.rollout.run_batch` for an in-episode-adapting model: the whole episode is one rollout
    (``rollout_steps`` is ignored), the state is re-indexed only when episodes end."""
    from kgtool.train.loss import LossConfig, RolloutRecord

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
        if training and record:
            loss, _ = record.loss(torch.zeros(n), loss_cfg or LossConfig())
            update(loss)
    return env.results(), steps_taken
