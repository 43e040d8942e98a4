"""MJOLNIR-o and its ablations: the Contextualized Graph Network over the knowledge graph, an LSTM, actor-critic.

Dimensions are the released code's (see ``docs/train.md``). With V node types and D-dimensional word vectors:

* node features ``X = [one-hot of the types detected in the frame (same row for every node) ⊕ node's word vector]``
  (V x (V+D));
* ``H1 = relu(Â X W0)``, ``H2 = relu(Â H1 W1)``, ``H3 = relu(Â H2 W2)`` with W0, W1: (V+D)->(V+D), W2: (V+D)->5;
* the third stage concatenates the 5-d context vector of each node: ``H4 = relu(Â [H3 ⊕ context] W3)``,
  W3: 10->1, giving V values, mapped by Linear(V->512) to the graph embedding;
* LSTMCell input = action embedding (10) ⊕ flattened context matrix (V*5) ⊕ graph embedding (512); hidden
  512; actor (6) and critic (1) heads; dropout 0.25 on the LSTM input.

``mjolnir-o-no-g`` removes the third stage and feeds the flattened 5-d node embedding H3 (V*5) in place of
the 512-d graph embedding. ``mjolnir-o-w`` uses the weighted (relationship-count) adjacency.

Speed: the word-vector half of X never changes, so ``Â X W0 = (Â 1) ⊗ (onehot · W0a) + (Â Wv) W0b``. ``Â Wv``
is a buffer computed once (when the adjacency is frozen) and ``(Â Wv) W0b`` is computed once per rollout
(the weights only change between rollouts) through :meth:`MjolnirO.rollout_cache`. ``forward_reference``
is the plain per-sample computation kept for tests and benchmarks.
"""

from __future__ import annotations

import contextlib
from typing import Iterator

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from kgtool.agents.base import ObsBatch
from kgtool.agents.graph_activity import ActivityTally
from kgtool.agents.policy_head import LstmActorCritic
from kgtool.errors import KgtoolError

CONTEXT_DIM = 5
FEATURE_ALIGN = 8  # node-feature width padded to a multiple of this (MjolnirO.graph_embedding)
GRAPH_UNITS = ("relu", "leaky", "norm")
"""The unit of the graph stages: the release's ReLU, a leaky ReLU (slope :data:`LEAKY_SLOPE`), or a ReLU of the
narrow stages' pre-activations standardised over each state's nodes and units (:meth:`MjolnirO.unit`)."""
NORM_EPS = 1e-5
GRAPH_INITS = ("default", "zero")
"""How the graph embedding's last mapping starts: PyTorch's default, or zero (the embedding is 0 at first)."""
LEAKY_SLOPE = 0.01


def normalize_adjacency(adjacency: np.ndarray) -> np.ndarray:
    """``D^-1/2 Aᵀ D^-1/2`` with D the row sums of A (MJOLNIR's ``normalize_adj``), no self-loops added.

    Entry (i, j) is ``A[j, i] / sqrt(d_i d_j)``: node i aggregates from the subjects j of VG relationships
    "j -> i". Nodes with a zero row sum get an all-zero row and column. Scaling A by a constant does not
    change the result, so relationship counts (the weighted ablation) are normalised the same way.
    """
    a = np.asarray(adjacency, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise KgtoolError(f"adjacency must be a square matrix, got shape {a.shape}")
    if not np.all(np.isfinite(a)) or (a < 0).any():
        raise KgtoolError("adjacency has negative or non-finite entries")
    d = a.sum(axis=1)
    with np.errstate(divide="ignore"):
        inv = np.where(d > 0, 1.0 / np.sqrt(np.where(d > 0, d, 1.0)), 0.0)
    return (inv[:, None] * a.T * inv[None, :]).astype(np.float32)


class MjolnirO(LstmActorCritic):
    """MJOLNIR-o (``use_context_layer=True``) or its no-g ablation (``False``); the recurrent head is
    :class:`~kgtool.agents.policy_head.LstmActorCritic`."""

    a_hat: torch.Tensor  # a buffer, or a Parameter with train_adjacency
    word_vectors: torch.Tensor  # buffers
    a_wv: torch.Tensor

    def __init__(
        self,
        adjacency: np.ndarray,
        word_vectors: np.ndarray,
        hidden_size: int = 512,
        graph_embedding: int = 512,
        dropout: float = 0.25,
        use_context_layer: bool = True,
        train_adjacency: bool = False,
        prev_action: str = "index",
        graph_unit: str = "relu",
        graph_init: str = "default",
    ) -> None:
        super().__init__()
        adjacency = np.asarray(adjacency)
        word_vectors = np.asarray(word_vectors, dtype=np.float32)
        v = adjacency.shape[0]
        if word_vectors.ndim != 2 or word_vectors.shape[0] != v:
            raise KgtoolError(
                f"word vectors have shape {word_vectors.shape}, expected ({v}, D) for a {v}-node graph"
            )
        d = word_vectors.shape[1]
        self.num_types, self.word_dim, self.hidden_size = v, d, hidden_size
        self.use_context_layer = use_context_layer
        self.train_adjacency = train_adjacency
        a_hat = torch.from_numpy(normalize_adjacency(adjacency))
        if train_adjacency:
            self.a_hat = nn.Parameter(a_hat)
        else:
            self.register_buffer("a_hat", a_hat)
        self.register_buffer("word_vectors", torch.from_numpy(word_vectors))
        self.register_buffer("a_wv", a_hat @ torch.from_numpy(word_vectors))  # (V, D), used when frozen
        f = v + d
        self.W0 = nn.Linear(f, f, bias=False)
        self.W1 = nn.Linear(f, f, bias=False)
        self.W2 = nn.Linear(f, CONTEXT_DIM, bias=False)
        if graph_init not in GRAPH_INITS:
            raise KgtoolError(f"graph_init must be {' or '.join(GRAPH_INITS)}, not {graph_init!r}")
        self.graph_init = graph_init
        if use_context_layer:
            self.W3 = nn.Linear(2 * CONTEXT_DIM, 1, bias=False)
            self.final_mapping = nn.Linear(v, graph_embedding)
            if graph_init == "zero":  # the graph embedding starts at 0 and grows where it helps the policy
                nn.init.zeros_(self.final_mapping.weight)
                nn.init.zeros_(self.final_mapping.bias)
            g = graph_embedding
        else:
            g = v * CONTEXT_DIM
        if graph_unit not in GRAPH_UNITS:
            raise KgtoolError(f"graph_unit must be {', '.join(GRAPH_UNITS[:-1])} or {GRAPH_UNITS[-1]}, "
                              f"not {graph_unit!r}")
        self.graph_unit = graph_unit
        self.activity: ActivityTally | None = None  # set by record_graph_activity (validation only)
        self.build_head(v * CONTEXT_DIM + g, hidden_size, dropout, prev_action)
        self._cache: torch.Tensor | None = None

    # ----- the per-rollout cache -----
    @property
    def padded_width(self) -> int:
        """The node-feature width F = V + D rounded up to a multiple of 8 (see :meth:`graph_embedding`)."""
        f = self.num_types + self.word_dim
        return -(-f // FEATURE_ALIGN) * FEATURE_ALIGN

    def _pad_rows(self, w: torch.Tensor) -> torch.Tensor:
        """``w`` (F, k) with zero rows appended up to the padded width."""
        extra = self.padded_width - w.shape[0]
        return F.pad(w, (0, 0, 0, extra)) if extra else w

    def _static_term(self) -> torch.Tensor:
        """``(Â Wv) W0b``: the word-vector half of the first layer, (V, F) padded with zero columns."""
        a_wv = self.a_hat @ self.word_vectors if self.train_adjacency else self.a_wv
        w0b = self.W0.weight[:, self.num_types:]  # (F, D)
        return a_wv @ self._pad_rows(w0b).T

    @contextlib.contextmanager
    def rollout_cache(self) -> Iterator[None]:
        """Compute the static term once for every forward inside the block (weights must not change in it)."""
        self._cache = self._static_term()
        try:
            yield
        finally:
            self._cache = None

    # ----- forward -----
    def node_embedding(self, detected: torch.Tensor, repeats: torch.Tensor | None = None) -> torch.Tensor:
        """(B, V) one-hot of the detected types -> H3 (B, V, 5), once per distinct detected set.

        The three GCN layers see nothing of a frame but its detected set, and a rollout's frames repeat
        one often (about half of them are repeats: the same view again, or nothing in view); the layers run
        on the distinct rows and the result is gathered back (its gradient summed over the repeats).
        ``repeats`` (the recursive call's): how many states each distinct row stands for, for the activity
        tally.
        The node features are carried F wide padded with zero columns to a multiple of 8 (W0 and W1 get zero
        rows and columns to match): the values are the same, and on CPUs whose matrix-product kernels are
        slow for a width like 151 (AMD's Zen cores with MKL: 1.8x) the products run at full speed.
        """
        if detected.shape[0] > 1 and repeats is None:
            distinct, inverse = torch.unique(detected, dim=0, return_inverse=True)
            if distinct.shape[0] < detected.shape[0]:  # a recorded tally counts each row as often as it came
                return self.node_embedding(distinct, torch.bincount(inverse, minlength=len(distinct)))[inverse]
        a = self.a_hat
        static = self._cache if self._cache is not None else self._static_term()  # (V, Fp)
        w0a = self._pad_rows(self.W0.weight[:, : self.num_types])  # (Fp, V)
        pad = self.padded_width - self.W1.weight.shape[0]
        w1 = F.pad(self.W1.weight, (0, pad, 0, pad)) if pad else self.W1.weight  # (Fp, Fp)
        w2 = F.pad(self.W2.weight, (0, pad)) if pad else self.W2.weight  # (5, Fp)
        row_sum = a.sum(dim=1)  # (V,)
        f = self.num_types + self.word_dim  # the real width (the padded columns are always 0)
        h = self.unit(row_sum[None, :, None] * (detected @ w0a.T)[:, None, :] + static[None])  # (B, V, Fp)
        self._tally("gcn1", h[..., :f], repeats)
        h = self.unit(torch.matmul(a, F.linear(h, w1)))
        self._tally("gcn2", h[..., :f], repeats)
        h = self.unit(torch.matmul(a, F.linear(h, w2)), narrow=True)  # (B, V, 5)
        self._tally("gcn3", h, repeats)
        return h

    def graph_embedding(self, context: torch.Tensor) -> torch.Tensor:
        """(B, V, 5) context -> (B, 512) graph embedding (or (B, V*5) for no-g)."""
        h = self.node_embedding(context[..., 0])
        if not self.use_context_layer:
            return h.flatten(1)
        x = torch.cat([h, context], dim=-1)  # (B, V, 10)
        x = self.unit(torch.matmul(self.a_hat, self.W3(x)), narrow=True).squeeze(-1)  # (B, V)
        self._tally("context", x)
        return self.final_mapping(x)

    def unit(self, x: torch.Tensor, narrow: bool = False) -> torch.Tensor:
        """The graph stages' unit (:data:`GRAPH_UNITS`) on pre-activations ``x`` (B, V, F); ``narrow``: one of
        the stages that can die (H3, 5 units per node, and the context stage, 1).

        The release's ReLU, without a bias, can die for good in the narrow stages: every pre-activation <= 0,
        no gradient again (docs/train.md, "is the graph alive"). A leaky ReLU always passes a gradient;
        ``norm`` standardises each state's pre-activations of a narrow stage over its nodes and units (mean 0,
        variance 1) before the ReLU, so that about half of its values stay active whatever its weights (the
        wide stages keep the ReLU)."""
        if self.graph_unit == "leaky":
            return F.leaky_relu(x, LEAKY_SLOPE)
        if self.graph_unit == "norm" and narrow:
            dims = tuple(range(1, x.dim()))
            mean = x.mean(dim=dims, keepdim=True)
            var = x.var(dim=dims, keepdim=True, unbiased=False)
            return F.relu((x - mean) / torch.sqrt(var + NORM_EPS))
        return F.relu(x)

    def _tally(self, stage: str, values: torch.Tensor, repeats: torch.Tensor | None = None) -> None:
        if self.activity is not None:
            self.activity.add(stage, values, repeats)

    def lstm_parts(self, obs: ObsBatch) -> list[torch.Tensor]:
        """The LSTM input after the action embedding: the flattened context matrix and the graph embedding."""
        return [obs.context.flatten(1), self.graph_embedding(obs.context)]

    def forward_reference(self, obs: ObsBatch, state=None):
        """The straightforward computation (one sample at a time, X built and multiplied in full)."""
        if state is None:
            state = self.initial_state(obs.batch_size)
        a = self.a_hat
        graphs = []
        for b in range(obs.batch_size):
            ctx = obs.context[b]
            x = torch.cat([ctx[:, 0].unsqueeze(0).expand(self.num_types, -1), self.word_vectors], dim=1)
            x = self.unit(self.W0(a @ x))
            x = self.unit(self.W1(a @ x))
            x = self.unit(self.W2(a @ x)[None], narrow=True)[0]
            if self.use_context_layer:
                x = self.unit(self.W3(a @ torch.cat([x, ctx], dim=1))[None], narrow=True).view(1, -1)
                graphs.append(self.final_mapping(x))
            else:
                graphs.append(x.reshape(1, -1))
        return self.step(obs, [obs.context.flatten(1), torch.cat(graphs, dim=0)], state)
