"""What the trainer and the evaluator call to give a visual model its inputs: the feature maps attached to the
training worlds (:func:`attach_visual_inputs`) and the evaluator's observation builder (:func:`visual_builder`)."""

from __future__ import annotations

from pathlib import Path

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.scenes.store import load_scene_set
from kgtool.vision.feature_set import (
    FEATURES_STAGE,
    FeatureSet,
    check_scene_set,
    has_features_for,
    load_features,
    open_savn_features,
)
from kgtool.vision.observe import VisualObservationBuilder


def attach_visual_inputs(store: ArtifactStore, inputs, features_ref: str | None = None) -> FeatureSet | None:
    """Give the training stage's resolved inputs what a visual model needs: every train/validation EnvWorld
    gets ``visual`` (its floorplan's feature maps, keys checked against the world's states), the features
    artifact joins ``inputs.upstream`` and the encoder's class head joins the model inputs."""
    scene_set = load_scene_set(store, inputs.scenes_ref)
    assert scene_set.artifact is not None  # loaded from the store
    worlds = list(inputs.train_worlds) + list(inputs.val_worlds)
    if features_ref is None and not has_features_for(store, scene_set.artifact) and worlds and all(
            scene_set.scene(ew.floorplan).extras.get("savn_features") for ew in worlds):
        # imported SAVN offline data that ships its own resnet18_featuremap.hdf5 (ImageNet ResNet-18): use it
        for ew in worlds:
            ew.visual = open_savn_features(Path(scene_set.scene(ew.floorplan).extras["savn_features"]),
                                           scene_set.world(ew.floorplan))
        inputs.extra_model_inputs.setdefault("features_source", "savn-offline")
        return None
    fs = load_features(store, features_ref) if features_ref else load_features(store, scenes=scene_set.artifact)
    check_scene_set(fs, scene_set.artifact)
    for ew in worlds:
        ew.visual = fs.for_world(ew.floorplan, scene_set.world(ew.floorplan))
    inputs.upstream.append(fs.artifact)
    enc = fs.encoder_artifact(store)
    if enc is not None:  # so that reports name the encoder next to the features
        inputs.upstream.append(enc)
    inputs.extra_model_inputs.update(fs.model_inputs())
    return fs


def visual_builder(store: ArtifactStore, builder, upstream: dict[str, Artifact]):
    """The evaluator's observation builder for a visual model: the run's own features artifact (its
    upstream), or the latest features of its scene set when the run does not name one."""
    fs_art = upstream.get(FEATURES_STAGE)
    scenes = upstream.get("scenes")
    if fs_art is not None:
        fs = FeatureSet(fs_art)
    elif not has_features_for(store, scenes):
        fs = None  # imported SAVN offline data: each scene's own resnet18_featuremap.hdf5
    else:
        fs = load_features(store, scenes=scenes)
    return VisualObservationBuilder.wrap(builder, fs)
