"""Exact structure of a normalised adjacency that lets a graph convolution skip work: :func:`plan_adjacency`.

A layer ``relu(A (H W^T + b))`` over V nodes costs ``V x in x out`` multiply-adds per sample for ``H W^T``.
Two properties of the knowledge graphs here make most of that redundant, without changing the function:

* **Equal rows.** Nodes whose rows of ``A`` are equal (isolated nodes, leaves hanging off the same objects)
  get equal rows in every layer's output, so each layer is computed once per *distinct* row (``d`` of V;
  the demo graph: 81 of 101) and the rows are spread back only where the next aggregation needs them.
* **Low rank.** ``A`` has rank ``r`` well below V (the demo graph: 53; MJOLNIR's released ``adjmat.npy``: 63),
  so with ``M = U S`` (an exact rank-``r`` factorisation, from an SVD in float64) the aggregation is applied
  to the narrow side: ``M (H W^T) = U ((S H) W^T)``, and the big product is ``r x in x out``.

The factors are computed from the adjacency's values; they are not parameters and not in any state dict.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

#: Singular values below this fraction of the largest are zero: the float32 matrix is exactly rank r up to
#: its own rounding (about 1e-7 relative), so dropping them changes nothing at float32 precision.
RANK_RTOL = 1e-7


@dataclass(frozen=True)
class AdjacencyPlan:
    """The pieces of ``A`` (V x V) for :meth:`kgtool.agents.visual.SceneGCN.forward` (in A's dtype).

    ``rows`` (d, V): the distinct rows of A; ``row_sums`` (d,) their sums; ``left`` (d, r) and ``right`` (r, d):
    ``left @ right = rows @ P``, with P (V, d) the 0/1 matrix giving each node its distinct row; ``spread``
    (V, d) = ``A @ P``; ``node_sums`` (V,) = the row sums of A.
    """

    rows: torch.Tensor
    row_sums: torch.Tensor
    left: torch.Tensor
    right: torch.Tensor
    spread: torch.Tensor
    node_sums: torch.Tensor

    @property
    def rank(self) -> int:
        return int(self.right.shape[0])

    @property
    def distinct(self) -> int:
        return int(self.rows.shape[0])


def plan_adjacency(adjacency: torch.Tensor) -> AdjacencyPlan:
    """The equal rows and an exact low-rank factorisation of ``adjacency`` (see the module docstring)."""
    a = adjacency.detach().cpu().double().numpy()
    rows, group = np.unique(a, axis=0, return_inverse=True)
    group = np.asarray(group).reshape(-1)
    p = np.zeros((a.shape[0], rows.shape[0]))
    p[np.arange(a.shape[0]), group] = 1.0
    m = rows @ p  # (d, d): distinct row i aggregated over the distinct rows of its neighbours
    u, s, vt = np.linalg.svd(m)
    r = max(1, int((s > s[0] * RANK_RTOL).sum())) if s.size and s[0] > 0 else 1
    if r >= m.shape[0]:  # full rank: the aggregation itself, no factorisation
        left, right = np.eye(m.shape[0]), m
    else:
        left, right = u[:, :r] * s[:r], vt[:r]

    def out(x: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(x)).to(adjacency.dtype)

    return AdjacencyPlan(out(rows), out(rows.sum(axis=1)), out(left), out(right), out(a @ p), out(a.sum(axis=1)))
