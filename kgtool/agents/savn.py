"""SAVN (Wortsman et al., CVPR 2019): self-adaptive visual navigation with a meta-learned interaction loss.

The base network is SAVN's ``BaseModel`` (Zhu et al.'s A3C over the ResNet-18 map):

* the (512, 7, 7) map -> 1x1 conv to 64 (ReLU, dropout); the target's word vector -> Linear to 64 (ReLU);
  the previous step's action *probabilities* (zeros at the start) -> Linear to 10 (ReLU); the last two tiled
  over 7 x 7; the 138 channels -> pointwise conv to 64 (ReLU, dropout), flattened: 3136;
* LSTMCell(3136 -> 512), actor (6) and critic (1), initialised as the other A3C models.

The **learned interaction loss** (SAVN's ``ll_tc``): the last ``k`` steps' rows ``h_t ⊕ π_t`` (hidden state and
action probabilities, 518 wide) are the ``k`` input channels of two causal 1-D convolutions along the feature
axis (k -> 10, kernel 2; 10 -> 1, kernel 2, dilation 2; leaky ReLU after each); the loss is the L2 norm of
the result. Every ``k`` steps of an episode (at most ``gradient_limit`` times) the agent takes one SGD step
of size ``inner_lr`` on that loss with respect to every parameter except the loss network's own (and the
critic's, which the loss does not reach), and acts with the adapted weights from then on — in training and at
test time alike. Training (:mod:`kgtool.train.meta`) differentiates the episode's A3C loss through those
inner steps to the initial weights and to the loss network (the full second-order meta-gradient).

How the adapted weights are held. Each episode adapts its own copy of the weights, and a batch of B episodes
would need B copies of the 7.4M LSTM weights per inner step. An SGD step's change of a linear map is a sum of
outer products over the window's steps, ``ΔW = -α Σ_t δ_t x_tᵀ`` (δ_t the loss gradient at the layer's
output, x_t its input), so it is kept in that form: for the LSTM as ``k`` rank-one factors per inner step
(applied as ``u (vᵀ x)``, a few hundred thousand multiply-adds), for the small layers as the summed per-episode
matrix. The gradients δ_t come from ``torch.autograd.grad`` with respect to the layer outputs of the window,
recomputed from the window's stored inputs (features, dropout masks, the recurrent state at the window's
start) with the current weights: the same values as during the rollout, so the update is exactly SAVN's.

The recurrent state is one tuple of tensors (rows = episodes), so the trainer's and the evaluator's row
selection works unchanged; the rows of one batch must have started together (they always do there).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from kgtool.actions import NUM_ACTIONS
from kgtool.agents.fastops import deferred_linear
from kgtool.agents.policy_head import init_policy_head
from kgtool.agents.registry import register_model
from kgtool.errors import KgtoolError

#: Hyper-parameters of SAVN's released code (main.py, utils/flag_parser.py).
K_STEPS = 6  # main.py: args.num_steps = 6 for the SAVN model (an inner step every 6 actions)
GRADIENT_LIMIT = 4  # flag_parser --gradient_limit: at most 4 inner steps per episode
INNER_LR = 1e-4  # flag_parser --inner_lr
FEATURE_SHAPE = (512, 7, 7)
PIXELS = 49
CHANNELS = 64
TARGET_DIM = 64
ACTION_DIM = 10

# state tuple layout (all tensors have the episodes as rows)
H, C, PROBS, COUNT, WIN_FEAT, WIN_MASK, H0, C0, P0 = range(9)
DELTAS = ("conv_w", "conv_b", "glove_w", "glove_b", "act_w", "act_b", "pw_w", "pw_b",
          "lstm_u", "lstm_vih", "lstm_vhh", "lstm_b", "actor_w", "actor_b")
D0 = 9


class LearnedLoss(nn.Module):
    """SAVN's interaction loss over the last ``k`` rows ``h_t ⊕ π_t``: (B, k, W) -> (B,)."""

    def __init__(self, k: int):
        super().__init__()
        self.ll_conv1 = nn.Conv1d(k, 10, 2, padding=1)
        self.ll_conv2 = nn.Conv1d(10, 1, 2, padding=2, dilation=2)

    def forward(self, rows: torch.Tensor) -> torch.Tensor:
        x = F.leaky_relu(self.ll_conv1(rows)[..., :-1])  # causal: drop the padding's tail (SAVN's chomp)
        x = F.leaky_relu(self.ll_conv2(x)[..., :-2])
        return (x.squeeze(1).pow(2).sum(dim=1) + 1e-12).sqrt()  # the epsilon keeps the gradient finite at 0


def inner_update(model, s: list, wv: torch.Tensor, window: int) -> list[torch.Tensor]:
    """The adapted-weight deltas after one SGD step on the learned loss of the window that just ended.

    ``s`` is the model's state list (window inputs filled), ``wv`` the rows' target word vectors, ``window``
    the number of inner steps already taken (0 for the first). The window is recomputed from its stored
    inputs with the current weights (the same values as during the rollout: same features, dropout masks
    and starting state), the loss is summed over rows (rows are independent, so each row's gradient is its
    own), and the gradient of each linear layer is formed from its output gradients and inputs. In training the
    step is taken with ``create_graph=True``, so the episode's A3C loss differentiates through it to the initial
    weights and to the loss network (the exact second-order meta-gradient, no first-order approximation); at
    evaluation (no grad) the same step is taken and its result detached.
    """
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



class SavnModel(nn.Module):
    """SAVN's base A3C model with its learned loss and the in-episode adaptation (see the module docstring)."""

    word_vectors: torch.Tensor  # a buffer (register_buffer)

    model_name = "savn"
    rows_start_together = True  # a batch's rows adapt together every k steps (kgtool.train.refill.act_episodes)

    def __init__(self, word_vectors: torch.Tensor, dropout: float = 0.25, hidden_size: int = 512,
                 k: int = K_STEPS, gradient_limit: int = GRADIENT_LIMIT, inner_lr: float = INNER_LR):
        super().__init__()
        if k < 1 or gradient_limit < 0 or not inner_lr >= 0:
            raise ValueError("SAVN needs k >= 1, gradient_limit >= 0 and inner_lr >= 0")
        self.register_buffer("word_vectors", torch.as_tensor(word_vectors, dtype=torch.float32).clone())
        self.hidden_size, self.k, self.gradient_limit, self.inner_lr = hidden_size, k, gradient_limit, inner_lr
        self.p = float(dropout)
        self.conv1 = nn.Conv2d(FEATURE_SHAPE[0], CHANNELS, 1)
        self.embed_glove = nn.Linear(self.word_vectors.shape[1], TARGET_DIM)
        self.embed_action = nn.Linear(NUM_ACTIONS, ACTION_DIM)
        self.pointwise = nn.Conv2d(CHANNELS + TARGET_DIM + ACTION_DIM, CHANNELS, 1)
        self.lstm = nn.LSTMCell(CHANNELS * PIXELS, hidden_size)
        self.actor = nn.Linear(hidden_size, NUM_ACTIONS)
        self.critic = nn.Linear(hidden_size, 1)
        init_policy_head(self.lstm, self.actor, self.critic)
        self.loss_net = LearnedLoss(k)

    # ----- the recurrent state -----
    def initial_state(self, batch: int) -> tuple[torch.Tensor, ...]:
        z = lambda *shape: torch.zeros(batch, *shape)  # noqa: E731
        hs, r, d = self.hidden_size, self.k * max(self.gradient_limit, 1), self.word_vectors.shape[1]
        return (z(hs), z(hs), z(NUM_ACTIONS), torch.zeros(batch, dtype=torch.int64),
                z(self.k, *FEATURE_SHAPE), z(self.k, 2, CHANNELS, PIXELS), z(hs), z(hs), z(NUM_ACTIONS),
                z(CHANNELS, FEATURE_SHAPE[0]), z(CHANNELS), z(TARGET_DIM, d), z(TARGET_DIM),
                z(ACTION_DIM, NUM_ACTIONS), z(ACTION_DIM), z(CHANNELS, CHANNELS + TARGET_DIM + ACTION_DIM),
                z(CHANNELS), z(r, 4 * hs), z(r, CHANNELS * PIXELS), z(r, hs), z(4 * hs),
                z(NUM_ACTIONS, hs), z(NUM_ACTIONS))

    # ----- one step with the (possibly adapted) weights -----
    def _step(self, feat, wv, prev_probs, h, c, mask, d: dict[str, torch.Tensor] | None):
        """One step; returns (logits, value, h, c, taps) with taps = [(name, layer output, layer input)]."""
        f = feat.reshape(feat.shape[0], FEATURE_SHAPE[0], PIXELS)
        conv_b, pw_b = self.conv1.bias, self.pointwise.bias
        assert conv_b is not None and pw_b is not None  # both convolutions are built with a bias
        z_conv = torch.einsum("oc,bcp->bop", self.conv1.weight[:, :, 0, 0], f) + conv_b[:, None]
        z_glove = F.linear(wv, self.embed_glove.weight, self.embed_glove.bias)
        z_act = F.linear(prev_probs, self.embed_action.weight, self.embed_action.bias)
        if d is not None:
            z_conv = z_conv + torch.bmm(d["conv_w"], f) + d["conv_b"][:, :, None]
            z_glove = z_glove + torch.bmm(d["glove_w"], wv[:, :, None]).squeeze(2) + d["glove_b"]
            z_act = z_act + torch.bmm(d["act_w"], prev_probs[:, :, None]).squeeze(2) + d["act_b"]
        img = F.relu(z_conv) * mask[:, 0]
        tiled = torch.cat([F.relu(z_glove), F.relu(z_act)], dim=1)[:, :, None].expand(-1, -1, PIXELS)
        x_pw = torch.cat([img, tiled], dim=1)  # (B, 138, 49)
        z_pw = torch.einsum("oc,bcp->bop", self.pointwise.weight[:, :, 0, 0], x_pw) + pw_b[:, None]
        if d is not None:
            z_pw = z_pw + torch.bmm(d["pw_w"], x_pw) + d["pw_b"][:, :, None]
        x_l = (F.relu(z_pw) * mask[:, 1]).reshape(f.shape[0], CHANNELS * PIXELS)
        lstm = self.lstm
        gates = deferred_linear(x_l, lstm.weight_ih) + lstm.bias_ih + F.linear(h, lstm.weight_hh, lstm.bias_hh)
        if d is not None:
            coef = torch.einsum("bri,bi->br", d["lstm_vih"], x_l) + torch.einsum("brj,bj->br", d["lstm_vhh"], h)
            gates = gates + torch.einsum("brg,br->bg", d["lstm_u"], coef) + d["lstm_b"]
        i, fg, g, o = gates.chunk(4, dim=1)
        c_new = torch.sigmoid(fg) * c + torch.sigmoid(i) * torch.tanh(g)
        h_new = torch.sigmoid(o) * torch.tanh(c_new)
        logits = F.linear(h_new, self.actor.weight, self.actor.bias)
        if d is not None:
            logits = logits + torch.bmm(d["actor_w"], h_new[:, :, None]).squeeze(2) + d["actor_b"]
        value = self.critic(h_new)
        taps = [("conv", z_conv, f), ("glove", z_glove, wv), ("act", z_act, prev_probs), ("pw", z_pw, x_pw),
                ("lstm", gates, (x_l, h)), ("actor", logits, h_new)]
        return logits, value, h_new, c_new, taps

    def _masks(self, batch: int) -> torch.Tensor:
        if not self.training or self.p == 0:
            return torch.ones(batch, 2, CHANNELS, PIXELS)
        keep = (torch.rand(batch, 2, CHANNELS, PIXELS) >= self.p).float()
        return keep / (1.0 - self.p)

    def forward(self, obs, state: Any = None):
        feat = obs.features
        if feat is None or tuple(feat.shape[1:]) != FEATURE_SHAPE:
            raise ValueError("SAVN needs obs.features, the (B, 512, 7, 7) ResNet-18 conv map")
        feat = feat.float()
        b = feat.shape[0]
        s = list(self.initial_state(b) if state is None else state)
        count = s[COUNT]
        n = int(count[0]) if b else 0
        if b and bool((count != n).any()):
            raise ValueError("SAVN: the rows of a batch must have started their episodes together")
        wv = self.word_vectors[obs.target]
        d = dict(zip(DELTAS, s[D0:])) if n >= self.k and self.gradient_limit > 0 else None
        mask = self._masks(b)
        logits, value, h, c, _ = self._step(feat, wv, s[PROBS], s[H], s[C], mask, d)
        probs = torch.softmax(logits, dim=1)
        t = n % self.k
        adapting = n < self.k * self.gradient_limit
        if adapting:
            if t == 0:  # the window starts here: keep the state it starts from
                s[H0], s[C0], s[P0] = s[H], s[C], s[PROBS]
            win_feat, win_mask = s[WIN_FEAT].clone(), s[WIN_MASK].clone()
            win_feat[:, t] = feat
            win_mask[:, t] = mask
            s[WIN_FEAT], s[WIN_MASK] = win_feat, win_mask
        s[H], s[C], s[PROBS], s[COUNT] = h, c, probs, count + 1
        if adapting and t == self.k - 1:  # k steps done: one inner SGD step on the learned loss
            s[D0:] = inner_update(self, s, wv, window=n // self.k)
        return logits, value, tuple(s)


# default_lr: SAVN's code trains at 1e-4 for millions of episodes. Two 20,000-episode trials through kgtool
# pipeline (BENCHMARKS.md, "Learning-rate trials"): best validation SR 29 % at 5e-4 (rising to the end), 18 %
# at 2e-3 (flat from 9,440 episodes).
@register_model("savn", needs_features=True, rollout="kgtool.train.meta:run_batch", default_lr=5e-4,
                description="SAVN (Wortsman et al. 2019): A3C over ResNet-18 features that adapts its weights "
                            "every 6 steps with a meta-learned interaction loss")
def _make_savn(*, word_vectors=None, dropout=0.25, hidden_size=512, k=K_STEPS, gradient_limit=GRADIENT_LIMIT,
               inner_lr=INNER_LR, **_: Any) -> nn.Module:
    if word_vectors is None:
        raise KgtoolError("model savn needs word_vectors")
    return SavnModel(torch.as_tensor(np.asarray(word_vectors, dtype=np.float32)), dropout, hidden_size, k,
                     gradient_limit, inner_lr)
