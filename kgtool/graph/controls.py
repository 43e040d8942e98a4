"""Control graphs: the same nodes with their edges shuffled (degrees kept) or removed.

Evaluation swaps a trained run's graph for one of these (``kgtool eval --graph-controls``) to measure how much
the policy relies on its graph; training on one (``kgtool train --graph-control``) asks whether the graph helps.
"""

from __future__ import annotations

import numpy as np

CONTROLS: tuple[str, ...] = ("rewired", "empty")
SWAPS_PER_EDGE = 10  # attempted double-edge swaps per edge: enough to leave no trace of the original wiring


def rewire_degree_preserving(adjacency: np.ndarray, seed: int, swaps_per_edge: int = SWAPS_PER_EDGE) -> np.ndarray:
    """A random directed graph with the same out-degree, in-degree and self-loops at every node.

    Repeated double-edge swaps: two edges ``a -> b`` and ``c -> d`` between distinct nodes become ``a -> d``
    and ``c -> b`` when neither exists yet and neither is a self-loop. An edge keeps its weight (a weighted
    adjacency keeps each node's out-weight). Deterministic in ``seed``."""
    a = np.asarray(adjacency)
    out = a.copy()
    rng = np.random.default_rng(seed)
    rows, cols = np.nonzero(out)
    off = rows != cols
    edges = np.stack([rows[off], cols[off]], axis=1)
    n = len(edges)
    if n < 2:
        return out
    for _ in range(swaps_per_edge * n):
        i, j = rng.choice(n, size=2, replace=False)
        (p, q), (r, s) = edges[i], edges[j]
        if p == s or r == q or out[p, s] != 0 or out[r, q] != 0:
            continue
        out[p, s], out[r, q] = out[p, q], out[r, s]
        out[p, q] = out[r, s] = 0
        edges[i], edges[j] = (p, s), (r, q)
    return out


def control_adjacency(adjacency: np.ndarray, control: str, seed: int) -> np.ndarray:
    """The replacement for ``adjacency`` under ``control`` (:data:`CONTROLS`)."""
    if control == "rewired":
        return rewire_degree_preserving(adjacency, seed)
    if control == "empty":
        return np.zeros_like(np.asarray(adjacency))
    raise ValueError(f"unknown graph control {control!r}; use {' or '.join(CONTROLS)}")
