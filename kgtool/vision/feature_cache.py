"""The training-time cache of a features artifact: one memory-mapped array per floorplan.

The exported format stays SAVN's ``resnet18_featuremap.hdf5`` (one dataset per state key). Reading it per
step costs one HDF5 dataset lookup and read per row; the trainer instead reads
``<store>/.cache/features/<name>/vN/FloorPlan<N>.npy``: the floorplan's maps stacked in the world's state
order, in the artifact's own dtype (float16 features stay float16, so the cache is exact), written once from
the HDF5 file (keys checked then) and memory-mapped by every reader. A batch of maps is then one fancy-index
gather on the mapped array; forked worker processes share its pages through the OS page cache.

The cache is keyed by the artifact version (finished artifacts never change) and by the world's state list
(a sha256 in the sidecar ``.json``), so a world with other states is refused, as the HDF5 reader does. It is
written to a temporary file and renamed, so a reader never sees a half-written cache; deleting the
``.cache`` folder is always safe.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from kgtool.jsonio import load_json
from kgtool.vision.savn_io import FEATURE_SHAPE, SavnFeatureFile, check_keys, fit_dataset_shape, open_feature_file
from kgtool.vocab import floorplan_id

CACHE_DIR = ".cache"


def states_digest(states: Sequence[str]) -> str:
    """sha256 of the state keys in order (what a cached array's rows are)."""
    return hashlib.sha256("\n".join(states).encode("utf-8")).hexdigest()


def cache_path(artifact_path: Path, floorplan: int) -> Path:
    """Where the cache of ``FloorPlan<floorplan>`` of the features artifact at ``artifact_path`` lives:
    ``<store root>/.cache/features/<name>/vN/FloorPlan<N>.npy`` (artifact_path is ``<root>/features/<name>/vN``)."""
    p = Path(artifact_path).resolve()
    return p.parents[2] / CACHE_DIR / p.parents[1].name / p.parent.name / p.name / f"{floorplan_id(int(floorplan))}.npy"


class MemmapFeatureFile:
    """The maps of one world's states from the cache: ``mf[state_indices]`` -> float32 (k, 512, 7, 7).

    Same interface as :class:`~kgtool.vision.savn_io.SavnFeatureFile` (``path``, ``states``, ``numpy``,
    ``__getitem__``); ``path`` is the HDF5 source, ``cache`` the mapped file. Pickles without its data (the
    array is mapped again on first use), so spawned workers and Ray actors map the same file.
    """

    def __init__(self, source: Path, cache: Path, states: Sequence[str]):
        self.path = Path(source)
        self.cache = Path(cache)
        self.states = list(states)
        self._array: np.ndarray | None = None

    @property
    def array(self) -> np.ndarray:
        if self._array is None:
            self._array = np.load(self.cache, mmap_mode="r")
        return self._array

    def __len__(self) -> int:
        return len(self.states)

    def numpy(self, states) -> np.ndarray:
        idx = np.asarray(states, dtype=np.int64).reshape(-1)
        return self.array[idx].astype(np.float32, copy=False)

    def gather_into(self, out: np.ndarray, states) -> None:
        """Write the maps of ``states`` into the float32 rows ``out`` (no intermediate float32 copy)."""
        out[...] = self.array[np.asarray(states, dtype=np.int64).reshape(-1)]

    def __getitem__(self, states):
        import torch  # lazy: torch

        return torch.from_numpy(self.numpy(states))

    def __getstate__(self):
        d = dict(self.__dict__)
        d["_array"] = None
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)


def open_cached(source: Path, states: Sequence[str], cache: Path) -> MemmapFeatureFile:
    """The cached maps of ``source`` (a ``resnet18_featuremap.hdf5``) for a world with ``states``; the cache
    is written first when absent (keys checked against the states, as the HDF5 reader does)."""
    digest = states_digest(states)
    meta_path = cache.with_suffix(".json")
    if cache.is_file() and meta_path.is_file():
        try:
            meta = load_json(meta_path)
        except (OSError, json.JSONDecodeError):
            meta = {}
        if meta.get("states_sha256") == digest and meta.get("source_size") == os.path.getsize(source):
            return MemmapFeatureFile(source, cache, states)
        if meta.get("states_sha256") not in (None, digest):
            # same artifact, other states: the HDF5 keys decide (the usual one-line error when they differ)
            SavnFeatureFile(source, states)
    _write_cache(Path(source), list(states), cache, digest)
    return MemmapFeatureFile(source, cache, states)


def _write_cache(source: Path, states: list[str], cache: Path, digest: str) -> None:
    cache.parent.mkdir(parents=True, exist_ok=True)
    tmp = cache.with_name(f".{cache.stem}.{os.getpid()}.tmp.npy")
    with open_feature_file(source) as h5:
        check_keys(source, list(h5.keys()), states)
        first = np.asarray(h5[states[0]])
        dtype = first.dtype if first.dtype in (np.float16, np.float32) else np.dtype(np.float32)
        arr = np.lib.format.open_memmap(tmp, mode="w+", dtype=dtype, shape=(len(states),) + FEATURE_SHAPE)
        done = False
        try:
            for i, key in enumerate(states):
                arr[i] = fit_dataset_shape(source, key, np.asarray(h5[key]), FEATURE_SHAPE)
            arr.flush()
            done = True
        finally:
            del arr  # unmap before the rename (or the removal of a half-written file)
            if not done:
                tmp.unlink(missing_ok=True)
    os.replace(tmp, cache)
    meta = {"source": str(source), "source_size": os.path.getsize(source), "states": len(states),
            "states_sha256": digest, "dtype": str(dtype)}
    meta_tmp = cache.with_name(f".{cache.stem}.{os.getpid()}.tmp.json")
    meta_tmp.write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    os.replace(meta_tmp, cache.with_suffix(".json"))


def cache_writable(artifact_path: Path) -> bool:
    """Whether the store root above a features artifact can take the cache folder."""
    root = Path(artifact_path).resolve().parents[2]
    target = root / CACHE_DIR
    return os.access(target if target.exists() else root, os.W_OK)

