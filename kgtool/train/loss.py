"""The A3C loss of a rollout (the released code's, per episode, averaged over the batch)."""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class LossConfig:
    gamma: float = 0.99
    tau: float = 1.0
    entropy_coef: float = 0.01
    value_loss_coef: float = 0.5


def a3c_loss(values: torch.Tensor, log_probs: torch.Tensor, entropies: torch.Tensor, rewards: torch.Tensor,
             valid: torch.Tensor, bootstrap: torch.Tensor, cfg: LossConfig) -> tuple[torch.Tensor, dict[str, float]]:
    """A3C loss of a rollout of B episodes, all tensors (T, B) except bootstrap (B,).

    Row t of an episode is used where ``valid[t]`` (an episode's valid steps are a prefix of the rollout).
    ``bootstrap`` is V(s_T) of episodes still running at the rollout's end and 0 for ended ones. Per episode,
    exactly the released code's loss: ``R = gamma R + r``, value loss ``0.5 (R - V)^2``, GAE with
    ``delta = r + gamma V' - V``, policy loss ``-log pi * gae - entropy_coef * H``, total
    ``policy + value_loss_coef * value``; summed over steps and averaged over the B episodes.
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
