"""The observation builder of the visual models: the context matrix plus the ResNet feature map per state."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from kgtool.agents.base import ObsBatch
from kgtool.agents.observation import ObservationBuilder
from kgtool.errors import KgtoolError
from kgtool.vision.feature_set import open_savn_features
from kgtool.vocab import floorplan_id


class VisualObservationBuilder(ObservationBuilder):
    """An :class:`ObservationBuilder` whose observations also carry ``features`` (B, 512, 7, 7), read from a
    :class:`kgtool.vision.feature_set.FeatureSet` for the world's floorplan (keys checked once per world)."""

    feature_set: Any = None

    @classmethod
    def wrap(cls, builder: ObservationBuilder, feature_set: Any) -> "VisualObservationBuilder":
        new = cls(builder.types, builder.word_vectors, getattr(builder, "box_rule", "largest"))
        new.feature_set = feature_set
        return new

    def maps(self, world: Any, states) -> torch.Tensor:
        fp = int(world.scene.floorplan)
        idx = np.asarray(states, dtype=np.int64).reshape(-1)
        if self.feature_set is not None:
            return self.feature_set.for_world(fp, world)[idx]
        # no features artifact: the scene's own SAVN offline resnet18_featuremap.hdf5
        cache = self.__dict__.setdefault("_savn_files", {})
        wf = cache.get(fp)
        if wf is None or wf.states != list(world.states):
            path = world.scene.extras.get("savn_features")
            if not path:
                raise KgtoolError(f"{floorplan_id(fp)}: no visual features (no features artifact for its scene set "
                                  "and no SAVN resnet18_featuremap.hdf5); run `kgtool features build`")
            wf = cache[fp] = open_savn_features(path, world)
        return wf[idx]

    def build(self, world, states, targets, prev_actions=None) -> ObsBatch:
        obs = super().build(world, states, targets, prev_actions)
        obs.features = self.maps(world, states)
        return obs

    def build_many(self, worlds, states, targets, prev_actions=None) -> ObsBatch:
        obs = super().build_many(worlds, states, targets, prev_actions)
        obs.features = torch.cat([self.maps(w, [s]) for w, s in zip(worlds, states)], dim=0)
        return obs
