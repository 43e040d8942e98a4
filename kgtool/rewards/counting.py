"""Counting target instances near parent instances in scenes: the numbers behind M.

Counting units (``count``):

* ``"targets"`` (default): for each parent type, the number of target instances with at least one instance
  of that parent type within the radius. A target instance counts once per parent type, however many
  instances of the type surround it (three drawers around one mug count one).
* ``"pairs"``: the number of (target instance, parent instance) pairs within the radius (three drawers
  around one mug count three).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from kgtool.rewards.config import check_counting
from kgtool.scenes.model import Scene

_EPS = 1e-9


@dataclass
class Counts:
    """Raw counts behind M: totals (T, P), per floorplan (F, T, P), and instance numbers."""

    targets: tuple[str, ...]
    parents: tuple[str, ...]
    floorplans: tuple[int, ...]
    total: np.ndarray  # int64 (T, P)
    by_floorplan: np.ndarray  # int64 (F, T, P)
    target_instances: np.ndarray  # int64 (T,): instances of each target over the floorplans
    parent_instances: np.ndarray  # int64 (P,)
    lonely_targets: np.ndarray  # int64 (T,): target instances near no parent at all


def count_near(
    scenes: Sequence[Scene],
    targets: Sequence[str],
    parents: Sequence[str],
    radius: float = 1.0,
    distance: str = "3d",
    count: str = "targets",
    progress: Callable[[int], None] | None = None,
) -> Counts:
    """Count target instances near parent instances in each scene (see the module docstring for the units).

    ``distance``: ``"3d"`` (Euclidean between object centres) or ``"floor"`` (x-z plane only). A pair is
    near when the distance is ``<= radius``. An object is never near itself (a type that is both a target
    and a parent is not counted against its own instance).
    """
    check_counting(radius, distance, count)
    t_index = {t: i for i, t in enumerate(targets)}
    p_index = {p: j for j, p in enumerate(parents)}
    n_t, n_p = len(targets), len(parents)
    by_fp = np.zeros((len(scenes), n_t, n_p), dtype=np.int64)
    t_inst = np.zeros(n_t, dtype=np.int64)
    p_inst = np.zeros(n_p, dtype=np.int64)
    lonely = np.zeros(n_t, dtype=np.int64)
    dims = [0, 1, 2] if distance == "3d" else [0, 2]
    r2 = radius * radius * (1 + 1e-12) + _EPS
    for k, scene in enumerate(scenes):
        t_objs = [o for o in scene.objects if o.type in t_index]
        p_objs = [o for o in scene.objects if o.type in p_index]
        t_types = np.array([t_index[o.type] for o in t_objs], dtype=np.int64)
        p_types = np.array([p_index[o.type] for o in p_objs], dtype=np.int64)
        np.add.at(t_inst, t_types, 1)
        np.add.at(p_inst, p_types, 1)
        if t_objs and p_objs:
            tc = np.array([o.center for o in t_objs], dtype=np.float64)[:, dims]
            pc = np.array([o.center for o in p_objs], dtype=np.float64)[:, dims]
            p_onehot = np.zeros((len(p_objs), n_p), dtype=np.int64)
            p_onehot[np.arange(len(p_objs)), p_types] = 1
            t_onehot = np.zeros((len(t_objs), n_t), dtype=np.int64)
            t_onehot[np.arange(len(t_objs)), t_types] = 1
            p_ids = np.array([o.object_id for o in p_objs], dtype=object)
            # chunk the target instances so a scene with many objects stays within bounded memory
            chunk = max(1, 4_000_000 // max(1, len(p_objs)))
            for s in range(0, len(t_objs), chunk):
                d2 = ((tc[s:s + chunk, None, :] - pc[None, :, :]) ** 2).sum(axis=-1)
                near = d2 <= r2
                ids = np.array([o.object_id for o in t_objs[s:s + chunk]], dtype=object)
                near &= ids[:, None] != p_ids[None, :]
                per_type = near.astype(np.int64) @ p_onehot  # (chunk, P): parent instances of each type near
                if count == "targets":
                    per_type = (per_type > 0).astype(np.int64)
                by_fp[k] += t_onehot[s:s + chunk].T @ per_type
                np.add.at(lonely, t_types[s:s + chunk], (~near.any(axis=1)).astype(np.int64))
        elif t_objs:
            np.add.at(lonely, t_types, 1)
        if progress is not None:
            progress(k + 1)
    return Counts(tuple(targets), tuple(parents), tuple(s.floorplan for s in scenes), by_fp.sum(axis=0), by_fp,
                  t_inst, p_inst, lonely)
