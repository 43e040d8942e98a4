"""mjolnir-zs: a navigation model for target types it never trained on (kgtool's model beyond the paper).

MJOLNIR-o reads its inputs type by type: the context matrix is flattened into the LSTM and the graph's last
stage is mapped by a ``Linear(V -> 512)``, so every weight that reads a row is tied to that row's type and
nothing learnt about finding a Toaster is used for a CD. Here no layer is indexed by type position. Each node
i gets the same computation, with weights shared by every node:

* its context row (visible, box x, y, area, cosine of its word vector with the target's);
* its graph relation to the target ``t``: ``Â[i, t]``, ``Â[t, i]``, ``Â²[i, t]``, ``Â²[t, i]`` (scaled by V
  so that they are of order 1) and whether i is linked to t in one hop or two;
* its graph embedding: two graph convolutions with shared weights over what each node reads
  (``node_input``): ``words``, ``[visible_i, W_word · wordvec_i]``, so that a node knows its type and which of
  its neighbours are in view; or ``context``, the node's context row (visible, box, cosine to the target), so
  that a node knows what of its neighbourhood is in view and how like the target it is, and nothing names a
  type. With ``words`` a model can learn what each type is for in training (a held-out target's own node among
  them: a type that was never a goal), which a held-out target then inherits; ``context`` removes that path.

These are mixed per node, then pooled over the nodes by attention (4 heads) and by a max over nodes. The
attention's query (``query``) is the target's word vector through a linear map (``target``), or one learnt
vector for every target (``learned``): a map fitted to the trained targets' word vectors need not point
anywhere useful for a held-out one, while with ``learned`` (and ``context`` node inputs) every weight sees the
world only relative to the target, through the cosines and the graph relations. The LSTM (hidden 512) reads
the pooled vectors and the previous action, and with ``target_row`` the target's own context row (whether it is
in view, its box): the stop decision then has an input that means the same for every target, instead of having
to find the target's node through the attention. Permuting the node order together with the target permutes nothing
in the output (tested). A held-out target's episode
therefore runs only on weights trained on other targets: what carries it is its word vector, its cosine to
what is in view and its place in the graph.

The recurrent head (previous action, dropout on the LSTM input, actor, critic, the batched learning pass) is
MJOLNIR-o's, :class:`~kgtool.agents.policy_head.LstmActorCritic`, so the trainer, the evaluator and resume
treat it as they treat MJOLNIR-o.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from kgtool.agents.base import ObsBatch
from kgtool.agents.mjolnir import CONTEXT_DIM, normalize_adjacency
from kgtool.agents.policy_head import LstmActorCritic
from kgtool.errors import KgtoolError

NODE_SIZE = 64
"""Width of the per-node features after the shared layers."""
HEADS = 4
"""Attention heads of the pooling over nodes."""
RELATION_DIM = 6
NODE_INPUTS = ("words", "context")
"""What the graph convolutions read at each node (see the module's docstring)."""
QUERIES = ("target", "learned")
"""The attention's query: from the target's word vector, or one learnt vector per head for every target."""


class MjolnirZS(LstmActorCritic):
    """The zero-shot model: shared per-node layers, attention over the nodes keyed by the target, an LSTM."""

    a_hat: torch.Tensor  # buffers (register_buffer)
    a_hat2: torch.Tensor
    linked: torch.Tensor
    linked2: torch.Tensor
    word_vectors: torch.Tensor
    no_cosine: torch.Tensor

    def __init__(self, adjacency: np.ndarray, word_vectors: np.ndarray, hidden_size: int = 512,
                 node_size: int = NODE_SIZE, dropout: float = 0.25, prev_action: str = "index",
                 node_input: str = "words", query: str = "target", target_row: bool = False,
                 node_cosine: bool = True) -> None:
        super().__init__()
        adjacency = np.asarray(adjacency, dtype=np.float64)
        word_vectors = np.asarray(word_vectors, dtype=np.float32)
        v = adjacency.shape[0]
        if word_vectors.ndim != 2 or word_vectors.shape[0] != v:
            raise KgtoolError(f"word vectors have shape {word_vectors.shape}, expected ({v}, D) for a {v}-node graph")
        if node_size % HEADS:
            raise KgtoolError(f"node_size must be a multiple of {HEADS}, got {node_size}")
        if node_input not in NODE_INPUTS:
            raise KgtoolError(f"node_input must be one of {', '.join(NODE_INPUTS)}, not {node_input!r}")
        if query not in QUERIES:
            raise KgtoolError(f"query must be one of {', '.join(QUERIES)}, not {query!r}")
        self.num_types, self.word_dim, self.hidden_size = v, word_vectors.shape[1], hidden_size
        self.node_input, self.query_mode = node_input, query
        self.target_row = bool(target_row)
        self.node_cosine = bool(node_cosine)
        a_hat = torch.from_numpy(normalize_adjacency(adjacency))
        linked = torch.from_numpy((adjacency > 0).astype(np.float32))
        self.register_buffer("a_hat", a_hat)
        self.register_buffer("a_hat2", a_hat @ a_hat)
        self.register_buffer("linked", linked)  # i -> j in one hop (either direction is read below)
        self.register_buffer("linked2", ((linked @ linked) > 0).float())
        self.register_buffer("word_vectors", torch.from_numpy(word_vectors))
        self.register_buffer("no_cosine", torch.tensor([1.0] * (CONTEXT_DIM - 1) + [0.0]), persistent=False)
        if node_input == "words":
            self.word = nn.Linear(self.word_dim, node_size)
            self.gcn1 = nn.Linear(node_size + 1, node_size)
        else:
            self.gcn1 = nn.Linear(CONTEXT_DIM, node_size)
        self.gcn2 = nn.Linear(node_size, node_size)
        self.node = nn.Linear(CONTEXT_DIM + RELATION_DIM + node_size, node_size)
        if query == "target":
            self.query = nn.Linear(self.word_dim, node_size)
        else:  # the same query for every target: what singles the target out is then its node's features
            self.query_vector = nn.Parameter(torch.randn(node_size) / math.sqrt(node_size))
        self.key = nn.Linear(node_size, node_size)
        self.value = nn.Linear(node_size, node_size)
        self.build_head(2 * node_size + (CONTEXT_DIM if target_row else 0), hidden_size, dropout, prev_action)

    # ----- the per-node layers -----
    def relations(self, target: torch.Tensor) -> torch.Tensor:
        """(B,) target indices -> (B, V, 6): each node's relation to its state's target in the graph."""
        v = float(self.num_types)
        cols = [self.a_hat[:, target].T * v, self.a_hat[target, :] * v, self.a_hat2[:, target].T * v,
                self.a_hat2[target, :] * v, torch.maximum(self.linked[:, target].T, self.linked[target, :]),
                torch.maximum(self.linked2[:, target].T, self.linked2[target, :])]
        return torch.stack(cols, dim=-1)

    def node_features(self, context: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """(B, V, 5) context and (B,) targets -> (B, V, node_size), the same layers at every node.

        Without ``node_cosine`` the cosine column is zero here: only the graph's relations then say how a node
        stands to the target."""
        if not self.node_cosine:
            context = context * self.no_cosine
        if self.node_input == "words":
            words = self.word(self.word_vectors)  # (V, n)
            x = torch.cat([context[..., :1], words.expand(context.shape[0], -1, -1)], dim=-1)  # (B, V, n + 1)
        else:
            x = context  # (B, V, 5): nothing in it names the node's type
        h = F.relu(self.gcn1(torch.matmul(self.a_hat, x)))
        h = F.relu(self.gcn2(torch.matmul(self.a_hat, h)))
        return F.relu(self.node(torch.cat([context, self.relations(target), h], dim=-1)))

    def attention(self, nodes: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """(B, H, 1, V): each head's attention weights over the nodes (B, V, n) of states with ``target``."""
        b, v, n = nodes.shape
        d = n // HEADS
        if self.query_mode == "target":
            q = self.query(self.word_vectors[target]).view(b, HEADS, 1, d)
        else:
            q = self.query_vector.view(1, HEADS, 1, d).expand(b, -1, -1, -1)
        k = self.key(nodes).view(b, v, HEADS, d).transpose(1, 2)  # (B, H, V, d)
        return torch.softmax(torch.matmul(q, k.transpose(-1, -2)) / math.sqrt(d), dim=-1)

    def pooled(self, obs: ObsBatch) -> torch.Tensor:
        """(B, 2 * node_size): attention over the nodes keyed by the target's word vector, and a max over them;
        with ``target_row`` also the target's own context row (B, 5 more)."""
        nodes = self.node_features(obs.context, obs.target)  # (B, V, n)
        b, v, n = nodes.shape
        val = self.value(nodes).view(b, v, HEADS, n // HEADS).transpose(1, 2)
        attended = torch.matmul(self.attention(nodes, obs.target), val).reshape(b, n)
        pooled = [attended, nodes.max(dim=1).values]
        if self.target_row:  # whether the target is in view, its box and cosine (1): the same for every target
            pooled.append(obs.context[torch.arange(b), obs.target])
        return torch.cat(pooled, dim=-1)

    def lstm_parts(self, obs: ObsBatch) -> list[torch.Tensor]:
        """The LSTM input after the action embedding: the pooled nodes (and the target's row)."""
        return [self.pooled(obs)]
