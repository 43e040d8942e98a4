"""An LSTM over a whole rollout at once, with the weight gradients computed as one matrix product each.

Autograd through a loop of ``nn.LSTMCell`` calls writes a full gradient of every LSTM weight at every step
(a (4H, I) and a (4H, H) matrix per step for a batch of a few episodes): on a CPU that memory traffic, not
arithmetic, is what a training update costs. The input projection ``W_ih x_t`` does not depend on the
recurrence, so the caller computes it for every step in one product; :func:`lstm_sequence` runs the
recurrence and, in its backward, the back-propagation through time keeping only the per-step ``(B, 4H)``
gate gradients, from which ``dW_hh`` comes out as one product at the end.

Gate order and equations are PyTorch's (``i, f, g, o``; ``c' = f c + i g``, ``h' = o tanh(c')``), so the
weights are those of an ``nn.LSTMCell`` and the result equals a loop over it (tested, values and gradients).
"""

from __future__ import annotations

import torch


class _LSTMSequence(torch.autograd.Function):
    @staticmethod
    def forward(ctx, xw: torch.Tensor, h0: torch.Tensor, c0: torch.Tensor, w_hh: torch.Tensor):
        T, B, four_h = xw.shape
        H = four_h // 4
        gates_all = xw.new_empty(T, B, four_h)  # activated gates i, f, g, o
        c_all = xw.new_empty(T + 1, B, H)
        h_all = xw.new_empty(T + 1, B, H)
        h_all[0], c_all[0] = h0, c0
        w_t = w_hh.t()
        for t in range(T):
            g = torch.addmm(xw[t], h_all[t], w_t)
            torch.sigmoid(g[:, : 2 * H], out=gates_all[t, :, : 2 * H])
            torch.tanh(g[:, 2 * H: 3 * H], out=gates_all[t, :, 2 * H: 3 * H])
            torch.sigmoid(g[:, 3 * H:], out=gates_all[t, :, 3 * H:])
            i, f, gg, o = gates_all[t].split(H, dim=1)
            c_all[t + 1] = f * c_all[t] + i * gg
            h_all[t + 1] = o * torch.tanh(c_all[t + 1])
        ctx.save_for_backward(gates_all, c_all, h_all, w_hh)
        return h_all[1:].clone(), c_all[T].clone()

    @staticmethod
    def backward(ctx, d_h: torch.Tensor, d_c_last: torch.Tensor):
        gates_all, c_all, h_all, w_hh = ctx.saved_tensors
        T, B, four_h = gates_all.shape
        H = four_h // 4
        d_gates = gates_all.new_empty(T, B, four_h)
        dh_next = torch.zeros(B, H, dtype=d_h.dtype)
        dc_next = d_c_last.clone() if d_c_last is not None else torch.zeros(B, H, dtype=d_h.dtype)
        for t in range(T - 1, -1, -1):
            i, f, g, o = gates_all[t].split(H, dim=1)
            tc = torch.tanh(c_all[t + 1])
            dh = d_h[t] + dh_next
            dc = dh * o * (1 - tc * tc) + dc_next
            dg_t = d_gates[t]
            dg_t[:, :H] = dc * g * i * (1 - i)
            dg_t[:, H: 2 * H] = dc * c_all[t] * f * (1 - f)
            dg_t[:, 2 * H: 3 * H] = dc * i * (1 - g * g)
            dg_t[:, 3 * H:] = dh * tc * o * (1 - o)
            dc_next = dc * f
            dh_next = dg_t @ w_hh
        d_w_hh = d_gates.reshape(T * B, four_h).t() @ h_all[:T].reshape(T * B, H)
        return d_gates, dh_next, dc_next, d_w_hh


def lstm_sequence(xw: torch.Tensor, h0: torch.Tensor, c0: torch.Tensor, w_hh: torch.Tensor
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """Run an LSTM over T steps of B sequences.

    ``xw`` (T, B, 4H) is the input projection with both biases (``x_t W_ih^T + b_ih + b_hh``), ``h0``/``c0``
    (B, H) the initial state, ``w_hh`` (4H, H). Returns (hidden states (T, B, H), last cell state (B, H)).
    """
    return _LSTMSequence.apply(xw, h0, c0, w_hh)


def lstm_over_steps(lstm: torch.nn.LSTMCell, x: torch.Tensor, valid: torch.Tensor, state0) -> torch.Tensor:
    """Hidden states (N, H) of an ``nn.LSTMCell`` run over a rollout's N valid steps at once.

    ``x`` (N, I) holds the LSTM inputs of the valid steps in time-major order, ``valid`` (T, B) marks them,
    ``state0`` = (h0, c0, ...) is the state at the rollout's start. The input projection is one product; the
    padded steps (episodes that had ended) get zero input and their outputs are dropped.
    """
    xw = torch.addmm(lstm.bias_ih + lstm.bias_hh, x, lstm.weight_ih.t())  # (N, 4H)
    T, B = valid.shape
    padded = xw.new_zeros(T, B, xw.shape[1])
    padded[valid] = xw
    hs, _ = lstm_sequence(padded, state0[0], state0[1], lstm.weight_hh)
    return hs[valid]
