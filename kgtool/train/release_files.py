"""Reading the released files behind ``kgtool runs import``: checkpoints (``weights_only``), per-type word
vectors (SAVN/MJOLNIR's HDF5 or text), the node order (``objects.txt``) and the adjacency (``adjmat.dat``).

Every reader turns a bad file into one :class:`~kgtool.errors.KgtoolError` line naming it; nothing in a
file runs (torch files are read with ``weights_only=True``).
"""

from __future__ import annotations

import pickle
import re
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from kgtool.errors import KgtoolError
from kgtool.jsonio import read_text
from kgtool.train.checkpoints import safe_globals
from kgtool.vocab import DEFAULT_VOCABULARY


def read_state_dict(path: Path) -> dict[str, Any]:
    """The tensors of a released checkpoint (``weights_only``: nothing in the file runs)."""
    import torch  # lazy: torch

    path = Path(path)
    if not path.is_file():
        raise KgtoolError(f"{path}: checkpoint not found")

    try:
        with torch.serialization.safe_globals(safe_globals()), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            data = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        m = re.search(r"GLOBAL ([\w.]+)", str(exc))
        what = f"calls or builds {m.group(1)}" if m else "holds objects other than tensors"
        raise KgtoolError(f"{path}: refused: the file {what}, which a released checkpoint (plain tensors) never "
                          f"does; nothing of it was run") from None
    except (RuntimeError, EOFError, zipfile.BadZipFile, ValueError, OSError, TypeError, KeyError, IndexError,
            AttributeError, UnicodeDecodeError) as exc:
        first = (str(exc).splitlines() or [""])[0][:120]
        raise KgtoolError(f"{path}: corrupt checkpoint ({type(exc).__name__}: {first})") from None
    if isinstance(data, dict) and str(data.get("format", "")).startswith("kgtool-"):
        raise KgtoolError(f"{path}: this is a kgtool training checkpoint, not a released one; evaluate its run "
                          f"with kgtool eval --run (or --checkpoint FILE)")
    if isinstance(data, dict):
        for key in ("state_dict", "model", "model_state"):
            if isinstance(data.get(key), dict):
                data = data[key]
                break
    if not isinstance(data, dict) or not data or not all(isinstance(v, torch.Tensor) for v in data.values()):
        raise KgtoolError(f"{path}: not a state dict of tensors (a released MJOLNIR/SAVN checkpoint is one)")
    return {str(k).removeprefix("module."): v for k, v in data.items()}


def read_vectors(path: Path, types: tuple[str, ...]) -> tuple[np.ndarray, list[str]]:
    """Word vectors for ``types`` from a per-type table: SAVN/MJOLNIR's HDF5 (one dataset per type name) or
    text lines ``Type v1 ... vD``. Returns (V, D) float32 (zero rows for types absent) and the absent types."""
    path = Path(path)
    if not path.is_file():
        raise KgtoolError(f"{path}: word-vector file not found")
    table: dict[str, np.ndarray] = {}
    if path.suffix in (".hdf5", ".h5"):
        import h5py  # lazy: h5py

        try:
            with h5py.File(path, "r") as f:
                for t in types:
                    if t in f:
                        table[t] = np.asarray(f[t][()], dtype=np.float32).reshape(-1)
        except OSError as exc:
            raise KgtoolError(f"{path}: cannot read HDF5 ({exc})") from None
    else:
        wanted = set(types)
        for i, line in enumerate(read_text(path).splitlines(), 1):
            parts = line.split()
            if len(parts) > 1 and parts[0] in wanted:
                try:
                    table[parts[0]] = np.array(parts[1:], dtype=np.float32)
                except ValueError:
                    raise KgtoolError(f"{path}: line {i}: not numbers after {parts[0]!r}") from None
    if not table:
        raise KgtoolError(f"{path}: none of the {len(types)} types has a vector here (expected type names as keys)")
    dims = {len(x) for x in table.values()}
    if len(dims) != 1:
        raise KgtoolError(f"{path}: vectors of different lengths {sorted(dims)}")
    d = dims.pop()
    out = np.zeros((len(types), d), dtype=np.float32)
    absent = []
    for i, t in enumerate(types):
        if t in table:
            out[i] = table[t]
        else:
            absent.append(t)
    return out, absent


def read_types(path: Path | None) -> tuple[str, ...]:
    """The node order: ``objects.txt`` (one type per line, the release's ``data/gcn/objects.txt``), or kgtool's
    vocabulary (MJOLNIR's 101 types in MJOLNIR's order)."""
    if path is None:
        return tuple(DEFAULT_VOCABULARY)

    types = tuple(t.strip() for t in read_text(Path(path)).splitlines() if t.strip())
    if not types or len(set(types)) != len(types):
        raise KgtoolError(f"{path}: expected one distinct type name per line")
    return types


def read_adjacency(path: Path, v: int) -> np.ndarray:
    """A 0/1 (or count) adjacency in node order: ``.npy``, or the release's ``adjmat.dat`` (a torch file)."""
    if not path.is_file():
        raise KgtoolError(f"{path}: graph file not found")
    if path.suffix == ".npy":
        try:
            a = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise KgtoolError(f"{path}: cannot read ({exc})") from None
    else:
        a = np.asarray(read_state_dict_like(path))
    if a.shape != (v, v):
        raise KgtoolError(f"{path}: adjacency of shape {a.shape}, expected ({v}, {v})")
    return a.astype(np.float32)


def read_state_dict_like(path: Path):
    """A tensor or array saved with torch.save (the release's adjmat.dat), read with weights_only."""
    import torch  # lazy: torch

    try:
        with torch.serialization.safe_globals(safe_globals()):
            obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # any failure of a foreign file is one line
        raise KgtoolError(f"{path}: cannot read as a tensor file ({type(exc).__name__}); convert it to .npy") from None
    return obj.numpy() if hasattr(obj, "numpy") else obj
