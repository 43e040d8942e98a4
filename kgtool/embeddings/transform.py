"""How a run's word vectors are prepared before its model and environment see them.

GloVe vectors share a large common component (the mean over the 101 node types of the offline 50-d table is
0.30 per dimension in absolute value, against a spread of 0.67), so every node's features, and every cosine
between a target and what is in view, carry it. The transforms below act on the node types' table as a whole:

* ``raw``: the vectors as exported (the paper's and the released code's);
* ``center``: minus their mean over the node types;
* ``standardize``: centred, then each dimension divided by its spread over the types (a constant one stays 0);
* ``pca:K``: centred and projected on their first K principal directions, K values per type (a 300-d table
  at the cost of a 50-d one), each direction's sign fixed so that its largest loading is positive.

Every transform is deterministic; BENCHMARKS.md ("which property of the vectors") measures them.
"""

from __future__ import annotations

import numpy as np

from kgtool.errors import KgtoolError

VECTOR_MODES = ("raw", "center", "standardize", "pca:K")


def parse_vector_mode(text: str, flag: str = "--vectors") -> str:
    """``text`` checked and normalised (``PCA:050`` -> ``pca:50``), else one KgtoolError naming ``flag``."""
    mode = str(text).strip().lower()
    if mode in ("raw", "center", "standardize"):
        return mode
    if mode.startswith("pca:"):
        digits = mode[4:]
        if digits.isdigit() and int(digits) > 0:
            return f"pca:{int(digits)}"
    raise KgtoolError(f"{flag} must be one of {', '.join(VECTOR_MODES)} (K a whole number > 0), not {text!r}")


def prepare_vectors(vectors: np.ndarray, mode: str) -> np.ndarray:
    """The (V, D) table transformed by ``mode`` (see the module); float32, a new array."""
    mode = parse_vector_mode(mode)
    table = np.asarray(vectors, dtype=np.float64)
    if table.ndim != 2 or table.shape[0] == 0:
        raise KgtoolError(f"word vectors have shape {table.shape}, expected (types, dimensions)")
    if mode == "raw":
        return table.astype(np.float32)
    centred = table - table.mean(axis=0)
    if mode == "center":
        return centred.astype(np.float32)
    if mode == "standardize":
        spread = centred.std(axis=0)
        scaled = np.divide(centred, spread, out=np.zeros_like(centred), where=spread > 1e-12)
        return scaled.astype(np.float32)
    k = int(mode[4:])
    if k > min(table.shape):
        raise KgtoolError(f"--vectors {mode}: the table has {table.shape[0]} types of {table.shape[1]} values, "
                          f"so at most {min(table.shape)} principal directions")
    _, _, directions = np.linalg.svd(centred, full_matrices=False)
    directions = directions[:k]
    largest = np.argmax(np.abs(directions), axis=1)
    directions *= np.sign(directions[np.arange(k), largest])[:, None]
    return (centred @ directions.T).astype(np.float32)
