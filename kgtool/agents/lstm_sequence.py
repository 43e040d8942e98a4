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
    def forward(ctx, xw: torch.Tensor, h0: torch.Tensor, c0: torch.Tensor, w_hh: torch.Tensor,
                keep: torch.Tensor | None = None):
        T, B, four_h = xw.shape
        H = four_h // 4
        gates_all = xw.new_empty(T, B, four_h)  # activated gates i, f, g, o
        c_all = xw.new_empty(T + 1, B, H)  # c_all[t]: the cell state entering step t (after a reset)
        h_all = xw.new_empty(T + 1, B, H)
        c_out = xw.new_empty(T, B, H)  # the cell state step t leaves
        h_all[0], c_all[0] = h0, c0
        if keep is not None:
            h_all[0] *= keep[0]
            c_all[0] *= keep[0]
        w_t = w_hh.t()
        for t in range(T):
            g = torch.addmm(xw[t], h_all[t], w_t)
            torch.sigmoid(g[:, : 2 * H], out=gates_all[t, :, : 2 * H])
            torch.tanh(g[:, 2 * H: 3 * H], out=gates_all[t, :, 2 * H: 3 * H])
            torch.sigmoid(g[:, 3 * H:], out=gates_all[t, :, 3 * H:])
            i, f, gg, o = gates_all[t].split(H, dim=1)
            c_out[t] = f * c_all[t] + i * gg
            h_all[t + 1] = o * torch.tanh(c_out[t])
            c_all[t + 1] = c_out[t]
            if keep is not None and t + 1 < T:
                h_all[t + 1] *= keep[t + 1]
                c_all[t + 1] *= keep[t + 1]
        ctx.save_for_backward(gates_all, c_all, c_out, h_all, w_hh, keep)
        hs = h_all[1:].clone()
        if keep is not None:  # h_all[t + 1] was reset for step t + 1; step t's output is o * tanh(c_out[t])
            hs = gates_all[:, :, 3 * H:] * torch.tanh(c_out)
        return hs, c_out[T - 1].clone()

    @staticmethod
    def backward(ctx, d_h: torch.Tensor, d_c_last: torch.Tensor):
        gates_all, c_all, c_out, h_all, w_hh, keep = ctx.saved_tensors
        T, B, four_h = gates_all.shape
        H = four_h // 4
        d_gates = gates_all.new_empty(T, B, four_h)
        dh_next = torch.zeros(B, H, dtype=d_h.dtype)
        dc_next = d_c_last.clone() if d_c_last is not None else torch.zeros(B, H, dtype=d_h.dtype)
        for t in range(T - 1, -1, -1):
            i, f, g, o = gates_all[t].split(H, dim=1)
            tc = torch.tanh(c_out[t])
            dh = d_h[t] + dh_next
            dc = dh * o * (1 - tc * tc) + dc_next
            dg_t = d_gates[t]
            dg_t[:, :H] = dc * g * i * (1 - i)
            dg_t[:, H: 2 * H] = dc * c_all[t] * f * (1 - f)
            dg_t[:, 2 * H: 3 * H] = dc * i * (1 - g * g)
            dg_t[:, 3 * H:] = dh * tc * o * (1 - o)
            dc_next = dc * f
            dh_next = dg_t @ w_hh
            if keep is not None:  # the state entering step t was multiplied by keep[t]
                dc_next = dc_next * keep[t]
                dh_next = dh_next * keep[t]
        d_w_hh = d_gates.reshape(T * B, four_h).t() @ h_all[:T].reshape(T * B, H)
        return d_gates, dh_next, dc_next, d_w_hh, None


def lstm_sequence(xw: torch.Tensor, h0: torch.Tensor, c0: torch.Tensor, w_hh: torch.Tensor,
                  keep: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Run an LSTM over T steps of B sequences.

    ``xw`` (T, B, 4H) is the input projection with both biases (``x_t W_ih^T + b_ih + b_hh``), ``h0``/``c0``
    (B, H) the initial state, ``w_hh`` (4H, H). ``keep`` (T, B, 1), optional: the state entering step t is
    multiplied by ``keep[t]`` (0 where a new episode starts in that row at step t, so its state restarts from
    zeros). Returns (hidden states (T, B, H), last cell state (B, H)).
    """
    return _LSTMSequence.apply(xw, h0, c0, w_hh, keep)


def lstm_over_steps(lstm: torch.nn.LSTMCell, x: torch.Tensor, valid: torch.Tensor, state0,
                    keep: torch.Tensor | None = None) -> torch.Tensor:
    """Hidden states (N, H) of an ``nn.LSTMCell`` run over a rollout's N valid steps at once.

    ``x`` (N, I) holds the LSTM inputs of the valid steps in time-major order, ``valid`` (T, B) marks them,
    ``state0`` = (h0, c0, ...) is the state at the rollout's start. The input projection is one product; the
    padded steps (episodes that had ended) get zero input and their outputs are dropped. ``keep`` (T, B) bool,
    optional: False where a row starts a new episode at step t (its recurrent state restarts from zeros).
    """
    xw = torch.addmm(lstm.bias_ih + lstm.bias_hh, x, lstm.weight_ih.t())  # (N, 4H)
    T, B = valid.shape
    padded = xw.new_zeros(T, B, xw.shape[1])
    padded[valid] = xw
    k = None if keep is None else keep.to(xw.dtype).unsqueeze(-1)
    hs, _ = lstm_sequence(padded, state0[0], state0[1], lstm.weight_hh, k)
    return hs[valid]
