"""Scene Priors' graph network (Yang et al. 2018): :class:`SceneGCN`, computed with as little arithmetic as its
function allows.

The function is :meth:`SceneGCN.forward_reference` (three graph convolutions over all V nodes); ``forward``
computes the same values and gradients (tested to 1e-10 in float64) with less work:

* every layer once per *distinct row* of the adjacency and its 1024 x 1024 product after the rank-r
  aggregation (:mod:`kgtool.agents.graph_plan`), node-major so that each product is one matrix product;
* the frame-independent part of layer 1 (the word vectors' term) once per rollout (:meth:`rollout_cache`);
* every distinct frame once: the network's only per-sample input is the frame's pooled map, so rows of a
  batch with equal pooled maps (an agent revisiting a state: about 40 % of an untrained policy's
  frames) are computed once, and inside a rollout's acting (no gradient, weights fixed) a frame seen
  earlier in the rollout is not computed again.
"""

from __future__ import annotations

import contextlib
from typing import Iterator

import torch
import torch.nn.functional as F
from torch import nn

from kgtool.agents.fastops import lowp_linear, parse_precision
from kgtool.agents.graph_plan import AdjacencyPlan, plan_adjacency

HIDDEN = 512


class SceneGCN(nn.Module):
    """Yang et al.'s (2018) scene-prior graph convolutions: (B, 512, 7, 7) -> (B, 512).

    ``class_weight`` / ``class_bias`` are the encoder's frozen classification head (C x 512, C), applied to
    the globally pooled map; ``class_activation`` is ``softmax`` (ImageNet head, as in the original) or
    ``sigmoid`` (kgtool's multi-label stand-in head). ``adjacency`` is the normalised (V, V) graph.
    """

    word_vectors: torch.Tensor  # buffers (register_buffer)
    adjacency: torch.Tensor
    class_weight: torch.Tensor
    class_bias: torch.Tensor

    def __init__(self, word_vectors: torch.Tensor, adjacency: torch.Tensor, class_weight: torch.Tensor,
                 class_bias: torch.Tensor, class_activation: str = "softmax", node_dim: int = 512,
                 hidden: int = 1024, precision: str = "float32"):
        super().__init__()
        self._dtype = parse_precision(precision)
        if class_activation not in ("softmax", "sigmoid"):
            raise ValueError(f"class_activation must be softmax or sigmoid, not {class_activation!r}")
        wv = torch.as_tensor(word_vectors, dtype=torch.float32)
        adj = torch.as_tensor(adjacency, dtype=torch.float32)
        if adj.shape != (wv.shape[0], wv.shape[0]):
            raise ValueError(f"adjacency {tuple(adj.shape)} does not match {wv.shape[0]} word vectors")
        self.register_buffer("word_vectors", wv.clone())
        self.register_buffer("adjacency", adj.clone())
        self.register_buffer("class_weight", torch.as_tensor(class_weight, dtype=torch.float32).clone())
        self.register_buffer("class_bias", torch.as_tensor(class_bias, dtype=torch.float32).clone())
        self.class_activation = class_activation
        n_classes = self.class_weight.shape[0]
        self.node_dim = node_dim
        self.embed_scores = nn.Linear(n_classes, node_dim)
        self.embed_words = nn.Linear(wv.shape[1], node_dim)
        self.gc1 = nn.Linear(2 * node_dim, hidden)
        self.gc2 = nn.Linear(hidden, hidden)
        self.gc3 = nn.Linear(hidden, 1)
        self.mapping = nn.Linear(wv.shape[0], HIDDEN)
        self._plan: AdjacencyPlan | None = None
        self._plan_adj: torch.Tensor | None = None
        self._plan_key: tuple[int, int] | None = None
        self._cache: torch.Tensor | None = None
        self._memo: dict[bytes, torch.Tensor] | None = None

    def class_scores(self, features: torch.Tensor) -> torch.Tensor:
        """(B, 512, 7, 7) -> (B, C): the class head on the globally pooled map."""
        return self._scores(features.mean(dim=(2, 3)))

    def _scores(self, pooled: torch.Tensor) -> torch.Tensor:
        logits = F.linear(pooled, self.class_weight, self.class_bias)
        return logits.softmax(dim=1) if self.class_activation == "softmax" else logits.sigmoid()

    # ----- the graph's structure and the per-rollout term -----
    def plan(self) -> AdjacencyPlan:
        """The adjacency's distinct rows and low-rank factors (kgtool.agents.graph_plan), recomputed only when
        the buffer's values change (``load_state_dict`` writes it in place)."""
        a = self.adjacency
        key = (a.data_ptr(), a._version)
        if self._plan_key != key:
            if self._plan is None or self._plan_adj is None or not torch.equal(self._plan_adj, a):
                self._plan, self._plan_adj = plan_adjacency(a), a.detach().clone()
            self._plan_key = key
        assert self._plan is not None  # the key is set only with a plan
        return self._plan

    def _word_term(self, plan: AdjacencyPlan) -> torch.Tensor:
        """(d, hidden): layer 1's part that does not depend on the frame, ``A_d words W_w + b1``."""
        words = F.relu(self.embed_words(self.word_vectors))  # (V, 512)
        return plan.rows @ (words @ self.gc1.weight[:, self.node_dim:].T) + self.gc1.bias

    @contextlib.contextmanager
    def rollout_cache(self) -> Iterator[None]:
        """Inside the block (weights fixed in it): the frame-independent term computed once, and, without
        gradient (acting), each distinct frame's output computed once and reused."""
        self._cache, self._memo = self._word_term(self.plan()), {}
        try:
            yield
        finally:
            self._cache = self._memo = None

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """:meth:`forward_reference`'s values and gradients with less arithmetic (see the module docstring).

        Frames are told apart by their pooled map, the network's only per-sample input (a per-row mean, so
        the same frame gives the same bits in any batch; the class head's product does not)."""
        pooled = features.mean(dim=(2, 3))
        if self._memo is not None and not torch.is_grad_enabled():
            return self._memoised(pooled)
        if pooled.shape[0] > 1:
            uniq, inv = torch.unique(pooled, dim=0, return_inverse=True)
            if uniq.shape[0] < pooled.shape[0]:  # the gradient of each copy flows back to its one row
                return self._from_scores(self._scores(uniq))[inv]
        return self._from_scores(self._scores(pooled))

    def _memoised(self, pooled: torch.Tensor) -> torch.Tensor:
        memo = self._memo
        assert memo is not None  # forward calls this only with a memo
        keys = [row.tobytes() for row in pooled.contiguous().numpy()]
        todo: dict[bytes, int] = {}
        for i, key in enumerate(keys):
            if key not in memo and key not in todo:
                todo[key] = i
        if todo:
            new = self._from_scores(self._scores(pooled[list(todo.values())]))
            for key, row in zip(todo, new):
                memo[key] = row
        return torch.stack([memo[key] for key in keys])

    def _from_scores(self, scores: torch.Tensor) -> torch.Tensor:
        """(B, C) class scores -> (B, 512): every layer once per distinct row of the adjacency, node-major
        ``(rows, B, hidden)`` so that each product is one matrix product, and the 1024 x 1024 layer applied
        after the rank-r aggregation (``U ((S H) W^T)``, r of V rows)."""
        plan = self.plan()
        cls = F.relu(self.embed_scores(scores))  # (B, 512), the same for every node
        q = self._cache if self._cache is not None else self._word_term(plan)  # (d, hidden)
        b = cls.shape[0]
        c = cls @ self.gc1.weight[:, : self.node_dim].T  # (B, hidden)
        h = F.relu(plan.row_sums[:, None, None] * c[None] + q[:, None, :])  # (d, B, hidden): layer 1
        width = h.shape[2]
        x = (plan.right @ h.reshape(plan.distinct, b * width)).reshape(plan.rank * b, width)  # (r * B, hidden)
        if self._dtype == torch.float32:
            m = x @ self.gc2.weight.T
        else:  # the 1024 x 1024 layer is the model's cost: its product in low precision (float32 out)
            m = lowp_linear(x, self.gc2.weight, None, self._dtype)
        z = plan.left @ m.reshape(plan.rank, b * width)  # (d, B * hidden)
        h = F.relu(z.reshape(plan.distinct, b, width) + plan.row_sums[:, None, None] * self.gc2.bias)  # layer 2
        t = h @ self.gc3.weight[0]  # (d, B)
        s = (plan.spread @ t).T + plan.node_sums * self.gc3.bias  # (B, V): layer 3
        return F.relu(self.mapping(s))

    def forward_reference(self, features: torch.Tensor) -> torch.Tensor:
        """The plain computation over all V nodes, as Yang et al. write it (kept for tests and benchmarks)."""
        a = self.adjacency
        cls = F.relu(self.embed_scores(self.class_scores(features)))  # (B, 512), the same for every node
        words = F.relu(self.embed_words(self.word_vectors))  # (V, 512)
        # Layer 1, A [1 cls, words] W = (A 1)(cls W_c) + A words W_w: the word part is shared by the batch.
        w_cls, w_words = self.gc1.weight[:, : self.node_dim], self.gc1.weight[:, self.node_dim:]
        deg = a.sum(dim=1)  # (V,)
        h = deg[None, :, None] * (cls @ w_cls.T)[:, None, :] + (a @ (words @ w_words.T))[None] + self.gc1.bias
        h = F.relu(h)  # (B, V, 1024)
        if self._dtype == torch.float32:
            h = F.relu(torch.matmul(a, self.gc2(h)))
        else:
            h = F.relu(torch.matmul(a, lowp_linear(h, self.gc2.weight, self.gc2.bias, self._dtype)))
        h = torch.matmul(a, self.gc3(h)).squeeze(-1)  # (B, V)
        return F.relu(self.mapping(h))
