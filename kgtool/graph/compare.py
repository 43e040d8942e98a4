"""``--reference``: compare a built binary adjacency with a reference adjacency in the same node order."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from kgtool.errors import KgtoolError
from kgtool.jsonio import read_npy


def load_reference(path: Path | str, types: tuple[str, ...]) -> np.ndarray:
    """Read a reference adjacency (``.npy``, or ``.csv`` with or without a header row/column of type names).

    A labelled CSV must list the same types in the same order as the vocabulary; an unlabelled one (or a
    ``.npy``) must be V x V. Any non-zero entry is an edge.
    """
    return (load_matrix(path, types, "reference adjacency") != 0).astype(np.int64)


def load_matrix(path: Path | str, types: tuple[str, ...], what: str = "reference adjacency") -> np.ndarray:
    """A V x V matrix in the vocabulary's node order from ``.npy`` or ``.csv`` (as :func:`load_reference`
    reads it), its values kept; every entry finite."""
    path = Path(path)
    if not path.is_file():
        raise KgtoolError(f"{path}: {what} not found")
    v = len(types)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        mat = read_npy(path, what)
    elif suffix == ".csv":
        try:
            with open(path, newline="", encoding="utf-8-sig") as fh:  # -sig: a BOM is not part of the first cell
                rows = [r for r in csv.reader(fh) if r]
        except UnicodeDecodeError:
            raise KgtoolError(f"{path}: not UTF-8 text") from None
        if not rows:
            raise KgtoolError(f"{path}: empty {what} CSV")
        labelled = not _is_number(rows[0][-1])
        if labelled:
            header = [c.strip() for c in rows[0][1:]] if len(rows[0]) == v + 1 else [c.strip() for c in rows[0]]
            if tuple(header) != types:
                diff = next((i for i, (a, b) in enumerate(zip(header, types)) if a != b), min(len(header), v))
                raise KgtoolError(
                    f"{path}: {what} columns are not the vocabulary's node order (first difference at column"
                    f" {diff + 1}: {header[diff] if diff < len(header) else '(missing)'!r} vs"
                    f" {types[diff] if diff < v else '(none)'!r})"
                )
            body = rows[1:]
            if body and len(body[0]) == v + 1:
                labels = tuple(r[0].strip() for r in body)
                if labels != types:
                    raise KgtoolError(f"{path}: {what} row labels are not the vocabulary's node order")
                body = [r[1:] for r in body]
        else:
            body = rows
        try:
            mat = np.array([[float(x) for x in r] for r in body], dtype=float)
        except ValueError as exc:
            raise KgtoolError(f"{path}: non-numeric cell in the {what} CSV ({exc})") from None
    else:
        raise KgtoolError(f"{path}: unknown {what} format {suffix or '(none)'!r}; use .npy or .csv")
    mat = np.asarray(mat)
    if mat.shape != (v, v):
        raise KgtoolError(f"{path}: {what} is {mat.shape}, expected {v} x {v} (vocabulary size)")
    if mat.dtype.kind not in "biuf" or not np.isfinite(mat.astype(np.float64)).all():
        raise KgtoolError(f"{path}: {what} must hold finite numbers (dtype {mat.dtype})")
    return mat


def _is_number(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


def compare_adjacency(built: np.ndarray, reference: np.ndarray, types: tuple[str, ...], top: int = 10) -> dict:
    """Edge precision, recall and Jaccard of ``built`` against ``reference``, and the rows that differ most."""
    b = built != 0
    r = reference != 0
    both = int((b & r).sum())
    nb, nr = int(b.sum()), int(r.sum())
    union = int((b | r).sum())
    diff = b ^ r
    per_row = diff.sum(axis=1)
    order = sorted(range(len(types)), key=lambda i: (-int(per_row[i]), i))
    rows = []
    for i in order[:top]:
        if per_row[i] == 0:
            break
        rows.append({
            "type": types[i],
            "differing": int(per_row[i]),
            "only_built": [types[j] for j in np.flatnonzero(b[i] & ~r[i])],
            "only_reference": [types[j] for j in np.flatnonzero(r[i] & ~b[i])],
        })
    return {
        "built_edges": nb,
        "reference_edges": nr,
        "common_edges": both,
        "precision": both / nb if nb else 0.0,
        "recall": both / nr if nr else 0.0,
        "jaccard": both / union if union else 1.0,
        "rows_differing_most": rows,
    }
