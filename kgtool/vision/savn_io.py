"""Readers and writers of SAVN's per-scene HDF5 layout: one dataset per state key.

SAVN/MJOLNIR's offline data stores, per scene folder, ``images.hdf5`` (one uint8 (300, 300, 3) RGB frame
per state key ``"x|z|rotation|horizon"``) and ``resnet18_featuremap.hdf5`` (one float32 (512, 7, 7) map
per state key). kgtool writes exactly that layout and reads it back from any source (its own artifacts or a
real SAVN download), checking the keys against the simulator's states.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from kgtool.errors import KgtoolError

IMAGES_FILE = "images.hdf5"
FEATURES_FILE = "resnet18_featuremap.hdf5"
FEATURE_SHAPE = (512, 7, 7)


class SavnWriter:
    """Writes one dataset per state key into an HDF5 file, batch by batch."""

    def __init__(self, path: Path, shape: tuple[int, ...], dtype: str, attrs: dict | None = None,
                 compression: str | None = None):
        import h5py  # lazy: h5py

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.shape = tuple(shape)
        self.dtype = np.dtype(dtype)
        self._h5 = h5py.File(self.path, "w")
        for k, v in (attrs or {}).items():
            self._h5.attrs[k] = v
        self.count = 0
        # gzip is part of every HDF5 build, so compressed files stay readable by any HDF5 reader
        self._ds_kw = {"compression": "gzip", "compression_opts": 4} if compression == "gzip" else {}

    def write(self, keys: Sequence[str], arrays: np.ndarray) -> None:
        if len(keys) != len(arrays):
            raise ValueError("keys and arrays differ in length")
        for key, arr in zip(keys, arrays):
            if tuple(arr.shape) != self.shape:
                raise ValueError(f"{key}: array shape {arr.shape}, expected {self.shape}")
            self._h5.create_dataset(key, data=np.asarray(arr, dtype=self.dtype), **self._ds_kw)
            self.count += 1

    def close(self) -> None:
        self._h5.close()

    def __enter__(self) -> "SavnWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_feature_file(path: Path):
    import h5py  # lazy: h5py

    path = Path(path)
    if not path.is_file():
        raise KgtoolError(f"{path}: file not found")
    try:
        return h5py.File(path, "r")
    except (OSError, RuntimeError, ValueError, KeyError) as exc:
        raise KgtoolError(f"{path}: not a readable HDF5 file ({str(exc).splitlines()[0][:120]})") from None


@contextlib.contextmanager
def _h5_errors(path: Path):
    """What h5py raises on a damaged file (RuntimeError, KeyError, OSError, ...) as one error line."""
    try:
        yield
    except KgtoolError:
        raise
    except (RuntimeError, KeyError, OSError, ValueError, TypeError, AttributeError) as exc:
        first = (str(exc).strip("'\"").splitlines() or [""])[0][:120]
        raise KgtoolError(f"{path}: corrupt HDF5 file ({first})") from None


def _array(path: Path, h5, key: str) -> np.ndarray:
    """A dataset of the file as an array (a group or another object in its place is an error)."""
    import h5py  # lazy: h5py

    obj = h5[key]
    if not isinstance(obj, h5py.Dataset):
        raise KgtoolError(f"{path}: {key!r} is not a dataset")
    arr = np.asarray(obj)
    if arr.dtype.kind not in "fiub":
        raise KgtoolError(f"{path}: dataset {key!r} is not numeric ({arr.dtype})")
    return arr


def check_keys(path: Path, file_keys: Sequence[str], states: Sequence[str]) -> None:
    """KgtoolError unless the file's dataset names are exactly the scene's state keys."""
    have, want = set(file_keys), set(states)
    if have == want:
        return
    missing = [s for s in states if s not in have]
    extra = sorted(have - want)
    parts = []
    if missing:
        parts.append(f"{len(missing)} of the scene's {len(states)} states missing, e.g. {missing[0]!r}")
    if extra:
        parts.append(f"{len(extra)} keys that are not states of the scene, e.g. {extra[0]!r}")
    raise KgtoolError(f"{path}: state keys do not match the scene's states ({'; '.join(parts)})")


def read_savn(path: Path, states: Sequence[str] | None = None, shape: tuple[int, ...] | None = None) -> tuple[
        list[str], np.ndarray]:
    """Read a SAVN-layout HDF5 file whole: (keys, stacked arrays). With ``states``, the keys must match them
    and the arrays come in ``states`` order; with ``shape``, every dataset must have it (a leading 1, as some
    exports write (1, 512, 7, 7), is accepted)."""
    with open_feature_file(path) as h5, _h5_errors(path):
        keys = list(h5.keys())
        if states is not None:
            check_keys(path, keys, states)
            keys = list(states)
        if not keys:
            raise KgtoolError(f"{path}: no datasets")
        first = _array(path, h5, keys[0])
        one = fit_dataset_shape(path, keys[0], first, shape)
        out = np.empty((len(keys),) + one.shape, dtype=one.dtype)
        for i, key in enumerate(keys):
            out[i] = fit_dataset_shape(path, key, _array(path, h5, key), shape or one.shape)
    return keys, out


def fit_dataset_shape(path: Path, key: str, arr: np.ndarray, shape: tuple[int, ...] | None) -> np.ndarray:
    if shape is None:
        return arr
    if arr.shape != tuple(shape) and arr.shape[:1] == (1,) and arr.shape[1:] == tuple(shape):
        arr = arr[0]
    if arr.shape != tuple(shape):
        raise KgtoolError(f"{path}: dataset {key!r} has shape {arr.shape}, expected {tuple(shape)}")
    return arr


class SavnFeatureFile:
    """Random access to a ``resnet18_featuremap.hdf5`` for one world: ``wf[state_indices]`` -> (k, 512, 7, 7).

    The keys are checked against the world's states when opened. Reads go to the file per state (a dataset
    per state, as SAVN stores them); an optional in-memory copy (``preload=True``) turns them into a gather.
    The HDF5 handle is reopened after a fork (each worker process has its own).
    """

    def __init__(self, path: Path, states: Sequence[str], preload: bool = False):
        self.path = Path(path)
        self.states = list(states)
        self._pid = os.getpid()
        self._h5 = open_feature_file(self.path)
        with _h5_errors(self.path):
            check_keys(self.path, list(self._h5.keys()), self.states)
            first = _array(self.path, self._h5, self.states[0])
        self._fit_shape = FEATURE_SHAPE
        fit_dataset_shape(self.path, self.states[0], first, FEATURE_SHAPE)
        self._memory: np.ndarray | None = None
        if preload:
            _, self._memory = read_savn(self.path, self.states, FEATURE_SHAPE)
            self._memory = self._memory.astype(np.float32, copy=False)

    def __len__(self) -> int:
        return len(self.states)

    def _handle(self):
        if os.getpid() != self._pid:
            self._h5 = open_feature_file(self.path)
            self._pid = os.getpid()
        return self._h5

    def numpy(self, states) -> np.ndarray:
        idx = np.asarray(states, dtype=np.int64).reshape(-1)
        if self._memory is not None:
            return self._memory[idx]
        h5 = self._handle()
        out = np.empty((len(idx),) + FEATURE_SHAPE, dtype=np.float32)
        with _h5_errors(self.path):
            for i, s in enumerate(idx.tolist()):
                out[i] = fit_dataset_shape(self.path, self.states[s], _array(self.path, h5, self.states[s]),
                                           FEATURE_SHAPE)
        return out

    def __getitem__(self, states):
        import torch  # lazy: torch

        return torch.from_numpy(self.numpy(states))

    def __getstate__(self):
        d = dict(self.__dict__)
        d["_h5"] = None
        d["_pid"] = -1
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)
