"""Observations from a simulator world: the one code path training and evaluation share.

An :class:`ObservationBuilder` knows the vocabulary (node order) and the word vectors. For a world it caches
the per-state type features ``world.type_features(types)`` as one float32 tensor ``(S, V, 4)``, so an
observation is one gather plus the cosine column::

    builder = ObservationBuilder(types, word_vectors)
    obs = builder.build(world, states=[12, 40], targets=["Mug", "Toaster"], prev_actions=[6, 0])
    logits, value, state = model(obs, state)

The world only needs ``type_features(types) -> (S, V, 4)`` (any object with that method works, e.g. a
numpy stand-in in tests); a builder with ``box_rule="release"`` (imported MJOLNIR checkpoints: how the release
summarises several instances of a type) calls ``type_features(types, box_rule="release")``.
"""

from __future__ import annotations

import weakref
from typing import Any, Callable, Sequence

import numpy as np
import torch

from kgtool.actions import NO_ACTION
from kgtool.agents.base import ObsBatch, build_context
from kgtool.errors import KgtoolError
from kgtool.sim.world import BOX_RULES


def cosine_matrix(word_vectors: np.ndarray | torch.Tensor) -> torch.Tensor:
    """(V, V) cosine similarity of the rows; a zero row has cosine 0 with everything (1 with itself)."""
    w = torch.as_tensor(np.asarray(word_vectors, dtype=np.float32))
    norm = w.norm(dim=1, keepdim=True)
    unit = torch.where(norm > 0, w / norm.clamp_min(1e-12), torch.zeros_like(w))
    cos = unit @ unit.T
    cos.fill_diagonal_(1.0)
    return cos.clamp_(-1.0, 1.0)


class ObservationBuilder:
    """Turns (world, state indices, targets, previous actions) into an :class:`ObsBatch`."""

    def __init__(self, types: Sequence[str], word_vectors: np.ndarray | torch.Tensor, box_rule: str = "largest"):
        if box_rule not in BOX_RULES:
            raise KgtoolError(f"unknown box rule {box_rule!r}; use one of: {', '.join(BOX_RULES)}")
        self.types = tuple(types)
        self.box_rule = box_rule  # how several instances of a type make its row (World.type_features)
        wv = np.asarray(word_vectors, dtype=np.float32)
        if wv.ndim != 2 or wv.shape[0] != len(self.types):
            raise KgtoolError(f"word vectors have shape {wv.shape}, expected ({len(self.types)}, D)")
        self.word_vectors = wv
        self.cosine = cosine_matrix(wv)
        self._index = {t: i for i, t in enumerate(self.types)}
        self._features: dict[int, tuple[Any, torch.Tensor]] = {}

    @property
    def num_types(self) -> int:
        return len(self.types)

    def type_index(self, object_type: str) -> int:
        try:
            return self._index[object_type]
        except KeyError:
            raise KgtoolError(f"target {object_type!r} is not a node of the graph") from None

    def target_indices(self, targets: Sequence[str | int] | np.ndarray | torch.Tensor) -> torch.Tensor:
        """Target names or indices -> int64 (B,) indices."""
        if isinstance(targets, torch.Tensor):
            return targets.to(torch.int64)
        if isinstance(targets, np.ndarray) and targets.dtype.kind in "iu":
            return torch.from_numpy(targets.astype(np.int64))
        return torch.tensor([t if isinstance(t, (int, np.integer)) else self.type_index(t) for t in targets],
                            dtype=torch.int64)

    def features(self, world: Any) -> torch.Tensor:
        """float32 (S, V, 4) type features of every state of ``world`` (computed once per world)."""
        key = id(world)
        hit = self._features.get(key)
        if hit is not None and hit[0]() is world:
            return hit[1]
        feats = np.asarray(world.type_features(self.types) if self.box_rule == "largest"
                           else world.type_features(self.types, box_rule=self.box_rule), dtype=np.float32)
        if feats.ndim != 3 or feats.shape[1:] != (len(self.types), 4):
            raise KgtoolError(f"world type features have shape {feats.shape}, expected (S, {len(self.types)}, 4)")
        tensor = torch.from_numpy(np.ascontiguousarray(feats))
        ref: Callable[[], Any]  # a weak reference, or a strong one where the world takes none
        try:
            ref = weakref.ref(world)
        except TypeError:
            ref = (lambda w: (lambda: w))(world)
        self._features[key] = (ref, tensor)
        return tensor

    def context(self, type_features: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """(B, V, 4) type features + (B,) target indices -> (B, V, 5) context matrix."""
        return build_context(type_features, targets, self.cosine)

    def build(
        self,
        world: Any,
        states: Sequence[int] | np.ndarray | torch.Tensor,
        targets: Sequence[str | int] | np.ndarray | torch.Tensor,
        prev_actions: Sequence[int] | np.ndarray | torch.Tensor | None = None,
    ) -> ObsBatch:
        """The observation of each (state, target) pair in one world."""
        feats = self.features(world)
        idx = torch.as_tensor(np.asarray(states, dtype=np.int64))
        tgt = self.target_indices(targets)
        if prev_actions is None:
            prev = torch.full((len(idx),), NO_ACTION, dtype=torch.int64)
        else:
            prev = torch.as_tensor(np.asarray(prev_actions, dtype=np.int64))
        if not (len(idx) == len(tgt) == len(prev)):
            raise KgtoolError("states, targets and prev_actions must have the same length")
        return ObsBatch(self.context(feats[idx], tgt), tgt, prev)

    def build_many(
        self,
        worlds: Sequence[Any],
        states: Sequence[int],
        targets: Sequence[str | int] | np.ndarray | torch.Tensor,
        prev_actions: Sequence[int] | np.ndarray | torch.Tensor | None = None,
    ) -> ObsBatch:
        """Like :meth:`build` with one world per row."""
        feats = torch.stack([self.features(w)[int(s)] for w, s in zip(worlds, states)])
        tgt = self.target_indices(targets)
        prev = (torch.full((len(tgt),), NO_ACTION, dtype=torch.int64) if prev_actions is None
                else torch.as_tensor(np.asarray(prev_actions, dtype=np.int64)))
        return ObsBatch(self.context(feats, tgt), tgt, prev)

    def state_dict(self) -> dict[str, Any]:
        return {"types": list(self.types), "word_vectors": self.word_vectors, "box_rule": self.box_rule}

    @classmethod
    def from_state_dict(cls, d: dict[str, Any]) -> "ObservationBuilder":
        return cls(d["types"], np.asarray(d["word_vectors"], dtype=np.float32), d.get("box_rule", "largest"))
