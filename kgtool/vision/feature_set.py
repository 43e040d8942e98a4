"""Reading the features stage's artifact: :class:`FeatureSet` (per world, the feature maps of its states, keys
checked), :func:`load_features`, SAVN's own ``resnet18_featuremap.hdf5`` files, and the checks the trainer and
the evaluator make before using them."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.jsonio import load_json
from kgtool.vision.feature_cache import cache_path, cache_writable, open_cached
from kgtool.vision.savn_io import FEATURE_SHAPE, FEATURES_FILE, SavnFeatureFile
from kgtool.vocab import floorplan_id

FEATURES_STAGE = "features"
CLASS_HEAD_FILE = "class_head.npz"
ENCODER_INFO_FILE = "encoder.json"


class FeatureSet:
    """A features artifact: per floorplan, the SAVN-layout feature file; the encoder's class head."""

    def __init__(self, artifact: Artifact):
        self.artifact = artifact
        manifest = artifact.manifest
        self.encoder: dict[str, Any] = manifest.get("encoder") or load_json(artifact.file(ENCODER_INFO_FILE))
        self.horizons = tuple(manifest.get("horizons") or manifest.get("params", {}).get("horizons") or ())
        self._open: dict[int, Any] = {}
        self.use_cache = True  # False: read the HDF5 files per step (benchmarks compare the two)

    @property
    def floorplans(self) -> list[int]:
        out = []
        for child in self.artifact.path.iterdir():
            if child.name.startswith("FloorPlan") and (child / FEATURES_FILE).is_file():
                out.append(int(child.name[len("FloorPlan"):]))
        return sorted(out)

    def path(self, floorplan: int) -> Path:
        p = self.artifact.path / floorplan_id(int(floorplan)) / FEATURES_FILE
        if not p.is_file():
            raise KgtoolError(f"features {self.artifact.ref} have no {floorplan_id(floorplan)} (computed for "
                              f"{len(self.floorplans)} floorplans; rerun `kgtool features build` with it)")
        return p

    def for_world(self, floorplan: int, world, preload: bool = False) -> SavnFeatureFile:
        """The feature maps of ``world``'s states (keys checked against ``world.states``)."""
        fp = int(floorplan)
        hit = self._open.get(fp)
        if hit is not None and hit.states == list(world.states):
            return hit
        try:
            wf = self._open_file(fp, world, preload)
        except KgtoolError as exc:
            if self.horizons and tuple(getattr(world.config, "horizons", ())) != self.horizons:
                raise KgtoolError(f"{exc} [features computed for horizons {self.horizons}, the world has "
                                  f"{tuple(world.config.horizons)}]") from None
            raise
        self._open[fp] = wf
        return wf

    def _open_file(self, fp: int, world, preload: bool):
        """The memory-mapped training cache (kgtool.vision.feature_cache) where the store can hold it, else
        the HDF5 file itself."""
        source = self.path(fp)
        if not preload and self.use_cache and cache_writable(self.artifact.path):
            return open_cached(source, world.states, cache_path(self.artifact.path, fp))
        return SavnFeatureFile(source, world.states, preload=preload)

    def encoder_artifact(self, store: ArtifactStore) -> Artifact | None:
        """The ``encoders`` artifact the maps were computed with (None for a user checkpoint)."""
        for u in self.artifact.manifest.get("upstream", []):
            if u.get("stage") == "encoders":
                try:
                    return store.resolve(f"{u['name']}/v{u['version']}", "encoders")
                except KgtoolError:
                    return None
        return None

    def class_head(self) -> dict[str, Any]:
        with np.load(self.artifact.file(CLASS_HEAD_FILE)) as z:
            return {"weight": z["weight"], "bias": z["bias"], "activation": str(z["activation"])}

    def model_inputs(self) -> dict[str, Any]:
        """Extra factory keyword arguments of the visual models (the registry's factories ignore the rest)."""
        return {"class_head": self.class_head()}


def load_features(store: ArtifactStore, ref: str | Path | None = None, scenes: Artifact | None = None) -> FeatureSet:
    """The features artifact ``ref`` (or the latest one for the scene set ``scenes``, or the latest of all)."""
    if ref is None and scenes is not None:
        names = store.names(FEATURES_STAGE)
        if scenes.name not in names:
            raise KgtoolError(f"no features for scene set {scenes.name!r} under {store.root}; run "
                              f"`kgtool features build --scenes {scenes.name}` first")
        return FeatureSet(store.latest(FEATURES_STAGE, scenes.name))
    return FeatureSet(store.resolve(ref, FEATURES_STAGE))


def open_savn_features(path: Path, world, preload: bool = False) -> SavnFeatureFile:
    """A ``resnet18_featuremap.hdf5`` from anywhere (a real SAVN scene folder or the file itself) for a world."""
    path = Path(path)
    if path.is_dir():
        path = path / FEATURES_FILE
    return SavnFeatureFile(path, world.states, preload=preload)


def check_scene_set(fs: FeatureSet, scenes: Artifact) -> None:
    """KgtoolError when the features were computed for another scene set (its upstream says which)."""
    ups = [u for u in fs.artifact.manifest.get("upstream", []) if u.get("stage") == "scenes"]
    if not ups:
        return
    u = ups[0]
    same = (u.get("fingerprint") and u.get("fingerprint") == scenes.manifest.get("fingerprint")) or (
        u.get("name") == scenes.name and int(u.get("version", -1)) == scenes.version)
    if not same:
        raise KgtoolError(f"{fs.artifact.path}: features of scene set scenes/{u.get('name')}/v{u.get('version')}, "
                          f"not of {scenes.ref} (build features for it: kgtool features build --scenes "
                          f"{scenes.name})")


def has_features_for(store: ArtifactStore, scenes: Artifact | None) -> bool:
    """Whether a features artifact exists for the scene set's name."""
    return scenes is not None and scenes.name in store.names(FEATURES_STAGE)


def gather_features(env_worlds: Sequence[Any], world_ids: Sequence[int], states: Sequence[int]):
    """float32 (k, 512, 7, 7): the feature map of ``states[i]`` in ``env_worlds[world_ids[i]].visual``."""
    import torch  # lazy: torch

    w = np.asarray(world_ids, dtype=np.int64)
    s = np.asarray(states, dtype=np.int64)
    out = np.empty((len(s),) + FEATURE_SHAPE, dtype=np.float32)
    for wid in np.unique(w):
        rows = np.flatnonzero(w == wid)
        visual = env_worlds[int(wid)].visual
        if visual is None:
            raise KgtoolError(f"{env_worlds[int(wid)].name}: no visual features attached (visual model)")
        if len(rows) == len(s) and hasattr(visual, "gather_into"):  # one world: straight from the mapped array
            visual.gather_into(out, s)
        else:
            out[rows] = visual.numpy(s[rows])
    return torch.from_numpy(out)
