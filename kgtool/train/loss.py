"""The A3C loss of a rollout (the released code's, per episode, averaged over the batch)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch


@dataclass(frozen=True)
class LossConfig:
    gamma: float = 0.99
    tau: float = 1.0
    entropy_coef: float = 0.01
    value_loss_coef: float = 0.5


def a3c_loss(values: torch.Tensor, log_probs: torch.Tensor, entropies: torch.Tensor, rewards: torch.Tensor,
             valid: torch.Tensor, bootstrap: torch.Tensor, cfg: LossConfig, ended: torch.Tensor | None = None
             ) -> tuple[torch.Tensor, dict[str, float]]:
    """A3C loss of a rollout of B rows, all tensors (T, B) except bootstrap (B,).

    Row t of an episode is used where ``valid[t]`` (an episode's valid steps are a prefix of the rollout).
    ``bootstrap`` is V(s_T) of episodes still running at the rollout's end and 0 for ended ones. Per episode,
    exactly the released code's loss: ``R = gamma R + r``, value loss ``0.5 (R - V)^2``, GAE with
    ``delta = r + gamma V' - V``, policy loss ``-log pi * gae - entropy_coef * H``, total
    ``policy + value_loss_coef * value``; summed over steps and averaged over the B episodes.

    ``ended`` (T, B) bool, optional: True at the step where a row's episode ended (a refilled row then goes on
    with its next episode at step t + 1): the return, the next value and the GAE restart from 0 there, so the
    losses of the two episodes do not mix. ``bootstrap`` is then V(s_T) of the rows' episodes still running.
    Without ``ended`` each row holds one episode whose valid steps are a prefix (then the two agree).
    """
    T, B = values.shape
    R = bootstrap.detach().clone()
    next_v = bootstrap.detach().clone()
    gae = torch.zeros(B)
    policy_loss = torch.zeros(B)
    value_loss = torch.zeros(B)
    for t in range(T - 1, -1, -1):
        m = valid[t]
        if not bool(m.any()):
            continue
        mf = m.to(values.dtype)
        if ended is not None and bool(ended[t].any()):
            e = ended[t]
            R, next_v, gae = R.masked_fill(e, 0.0), next_v.masked_fill(e, 0.0), gae.masked_fill(e, 0.0)
        R = torch.where(m, cfg.gamma * R + rewards[t], R)
        adv = R - values[t]
        value_loss = value_loss + mf * 0.5 * adv.pow(2)
        v_t = values[t].detach()
        delta = rewards[t] + cfg.gamma * next_v - v_t
        gae = torch.where(m, gae * cfg.gamma * cfg.tau + delta, gae)
        policy_loss = policy_loss - mf * (log_probs[t] * gae + cfg.entropy_coef * entropies[t])
        next_v = torch.where(m, v_t, next_v)
    total = (policy_loss + cfg.value_loss_coef * value_loss).mean()
    return total, {"policy_loss": float(policy_loss.detach().mean()), "value_loss": float(value_loss.detach().mean())}


@dataclass
class RolloutRecord:
    """The per-step tensors of a rollout of ``n`` episodes that :func:`a3c_loss` needs, one (n,) row a step.

    Rows of episodes not active at a step stay 0 and are marked invalid, so the loss sees each episode's
    valid steps as a prefix of the rollout.
    """

    n: int
    values: list[torch.Tensor] = field(default_factory=list)
    log_probs: list[torch.Tensor] = field(default_factory=list)
    entropies: list[torch.Tensor] = field(default_factory=list)
    rewards: list[torch.Tensor] = field(default_factory=list)
    valid: list[torch.Tensor] = field(default_factory=list)

    def add(self, idx: torch.Tensor, value: torch.Tensor, logp_all: torch.Tensor, prob: torch.Tensor,
            action: torch.Tensor, reward: np.ndarray) -> None:
        """One step of the active rows ``idx``: value (k, 1), log-probabilities and probabilities (k, A)."""
        zeros = torch.zeros(self.n)
        self.values.append(zeros.index_copy(0, idx, value.squeeze(1)))
        self.log_probs.append(zeros.index_copy(0, idx, logp_all.gather(1, action[:, None]).squeeze(1)))
        self.entropies.append(zeros.index_copy(0, idx, -(logp_all * prob).sum(1)))
        self.rewards.append(zeros.index_copy(0, idx, torch.from_numpy(reward.astype(np.float32))))
        valid = torch.zeros(self.n, dtype=torch.bool)
        valid[idx] = True
        self.valid.append(valid)

    def __bool__(self) -> bool:
        return bool(self.values)

    def loss(self, bootstrap: torch.Tensor, cfg: LossConfig) -> tuple[torch.Tensor, dict[str, float]]:
        return a3c_loss(torch.stack(self.values), torch.stack(self.log_probs), torch.stack(self.entropies),
                        torch.stack(self.rewards), torch.stack(self.valid), bootstrap, cfg)
