"""Two operations that make the visual models' training step cheaper without changing what they compute.

* :func:`deferred_linear` — ``x @ W.T`` whose weight gradient is not formed step by step. In an A3C rollout
  the LSTM's input projection (3136+ -> 4 x 512) is applied once per step to a handful of rows; autograd would
  then write and accumulate a full 2048 x 3648 gradient matrix per step, which is memory-bound and dominated
  the visual models' backward. Here each step's backward only stashes ``(x, grad_out)``; at the end of the
  backward pass one matrix product over all stashed rows gives the weight gradient, added to ``W.grad``
  (the same sum, in one GEMM). The gradient with respect to ``x`` is returned at once, as usual.
  Only a plain ``loss.backward()`` defers (``torch.autograd.grad`` with respect to the weight would not see
  a deferred gradient, so call ``backward``); with ``create_graph=True`` the weight gradient is formed at
  once, differentiably.
* :func:`lowp_linear` — a linear map computed with bfloat16 inputs (float32 accumulation, float32 weights
  kept as the master copy); on CPUs with AMX / AVX512-BF16 the product is several times faster. An
  approximation (bfloat16 keeps 8 bits of mantissa), used only where a model's spec asks for it.
"""

from __future__ import annotations

import torch
from torch.nn import functional as F


class _Stash:
    __slots__ = ("task", "xs", "gs")

    def __init__(self) -> None:
        self.task = None
        self.xs: list[torch.Tensor] = []
        self.gs: list[torch.Tensor] = []


_STASHES: dict[int, _Stash] = {}


class _DeferredLinear(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, weight, acc):  # type: ignore[override]
        ctx.save_for_backward(x, weight)
        ctx.acc = acc
        return x @ weight.T

    @staticmethod
    def backward(ctx, grad):  # type: ignore[override]
        x, weight = ctx.saved_tensors
        gx = grad @ weight if ctx.needs_input_grad[0] else None
        try:
            will = ctx.acc is None or torch._C._will_engine_execute_node(ctx.acc)
        except RuntimeError:  # torch.autograd.grad with leaves as inputs: the weight may be one; form it now
            return gx, (grad.T @ x if ctx.needs_input_grad[1] else None), None
        if not will:
            return gx, None, None
        if ctx.needs_input_grad[1] and torch.is_grad_enabled():
            # create_graph (e.g. SAVN's inner step): a differentiable weight gradient, formed now
            return gx, grad.T @ x, None
        if ctx.needs_input_grad[1]:
            stash = _STASHES.setdefault(id(weight), _Stash())
            task = torch._C._current_graph_task_id()
            if stash.task != task:  # first use in this backward pass: flush once the pass is over
                stash.task, stash.xs, stash.gs = task, [], []

                def flush(w=weight, s=stash) -> None:
                    gw = torch.cat(s.gs).T @ torch.cat(s.xs)
                    s.xs, s.gs, s.task = [], [], None
                    if w.grad is None:
                        w.grad = gw
                    else:
                        w.grad += gw

                torch.autograd.Variable._execution_engine.queue_callback(flush)
            stash.xs.append(x)
            stash.gs.append(grad)
        return gx, None, None


def deferred_linear(x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """``x @ weight.T`` (no bias) whose weight gradient is summed in one product at the end of backward."""
    if not (torch.is_grad_enabled() and weight.requires_grad):
        return x @ weight.T
    # the weight's AccumulateGrad node: a backward that will not write weight.grad (torch.autograd.grad with
    # respect to other tensors, as SAVN's inner step) must neither form nor stash the weight gradient
    acc = None
    if weight.is_leaf:
        node = weight.view_as(weight).grad_fn
        assert node is not None  # a view of a leaf that requires grad has a backward node
        acc = node.next_functions[0][0]
    return _DeferredLinear.apply(x, weight, acc)


def lstm_cell(x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor], cell: torch.nn.LSTMCell
              ) -> tuple[torch.Tensor, torch.Tensor]:
    """``cell(x, state)`` (PyTorch's gate order i, f, g, o and parameters) with the input projection
    through :func:`deferred_linear`."""
    h, c = state
    gates = deferred_linear(x, cell.weight_ih) + cell.bias_ih + F.linear(h, cell.weight_hh, cell.bias_hh)
    i, f, g, o = gates.chunk(4, dim=1)
    c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
    return torch.sigmoid(o) * torch.tanh(c), c


def lowp_linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None,
                dtype: torch.dtype = torch.bfloat16) -> torch.Tensor:
    """``F.linear`` with inputs and weight rounded to ``dtype`` for the product; float32 out."""
    y = F.linear(x.to(dtype), weight.to(dtype)).float()
    return y if bias is None else y + bias


def parse_precision(value: str) -> torch.dtype:
    """``"float32"`` or ``"bfloat16"`` -> the torch dtype (anything else: ValueError)."""
    table = {"float32": torch.float32, "bfloat16": torch.bfloat16}
    if value not in table:
        raise ValueError(f"precision must be float32 or bfloat16, not {value!r}")
    return table[value]
