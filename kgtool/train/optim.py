"""The shared Adam of A3C: its state allocated up front so that it can live in shared memory (Hogwild)."""

from __future__ import annotations

import math
from typing import Any, Callable

import torch


class SharedAdam(torch.optim.Optimizer):
    """Adam (AMSGrad by default) whose state tensors are allocated up front and can live in shared memory."""

    def __init__(self, params, lr: float = 1e-4, betas=(0.9, 0.999), eps: float = 1e-8, weight_decay: float = 0.0,
                 amsgrad: bool = True):
        super().__init__(params, dict(lr=lr, betas=betas, eps=eps, weight_decay=weight_decay, amsgrad=amsgrad))
        for group in self.param_groups:
            for p in group["params"]:
                state = self.state[p]
                state["step"] = torch.zeros(1)
                state["exp_avg"] = torch.zeros_like(p.data)
                state["exp_avg_sq"] = torch.zeros_like(p.data)
                state["max_exp_avg_sq"] = torch.zeros_like(p.data)

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:  # type: ignore[override]
        """Restore the moments of a checkpoint but keep this optimiser's learning rate (a resume may change it)."""
        lrs = [group["lr"] for group in self.param_groups]
        super().load_state_dict(state_dict)
        for group, lr in zip(self.param_groups, lrs):
            group["lr"] = lr

    def share_memory(self) -> "SharedAdam":
        for group in self.param_groups:
            for p in group["params"]:
                for v in self.state[p].values():
                    v.share_memory_()
        return self

    @torch.no_grad()
    def step(self, closure: Callable | None = None):  # type: ignore[override]
        loss = closure() if closure is not None else None
        if _FUSED_ADAM is not None:
            for group in self.param_groups:
                self._fused_step(group)
            return loss
        for group in self.param_groups:
            beta1, beta2 = group["betas"]
            for p in group["params"]:
                if p.grad is None:
                    continue
                grad = p.grad
                state = self.state[p]
                if group["weight_decay"]:
                    grad = grad.add(p, alpha=group["weight_decay"])
                state["step"] += 1
                step = float(state["step"].item())
                exp_avg, exp_avg_sq = state["exp_avg"], state["exp_avg_sq"]
                exp_avg.mul_(beta1).add_(grad, alpha=1 - beta1)
                exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
                if group["amsgrad"]:
                    torch.maximum(state["max_exp_avg_sq"], exp_avg_sq, out=state["max_exp_avg_sq"])
                    second = state["max_exp_avg_sq"]
                else:
                    second = exp_avg_sq
                bc1 = 1 - beta1**step
                bc2 = 1 - beta2**step
                denom = (second.sqrt() / math.sqrt(bc2)).add_(group["eps"])
                p.addcdiv_(exp_avg, denom, value=-group["lr"] / bc1)
        return loss

    def _fused_step(self, group: dict[str, Any]) -> None:
        """The same update as the loop below in one fused kernel over every parameter (a few times faster)."""
        assert _FUSED_ADAM is not None  # step() calls this only where torch has the fused kernel
        params = [p for p in group["params"] if p.grad is not None]
        if not params:
            return
        states = [self.state[p] for p in params]
        steps = [st["step"] for st in states]
        torch._foreach_add_(steps, 1.0)
        beta1, beta2 = group["betas"]
        _FUSED_ADAM(params, [p.grad for p in params], [st["exp_avg"] for st in states],
                    [st["exp_avg_sq"] for st in states], [st["max_exp_avg_sq"] for st in states], steps,
                    lr=group["lr"], beta1=beta1, beta2=beta2, weight_decay=group["weight_decay"], eps=group["eps"],
                    amsgrad=group["amsgrad"], maximize=False)


_FUSED_ADAM = getattr(torch, "_fused_adam_", None)  # torch >= 2.4 has a CPU kernel; else the loop
