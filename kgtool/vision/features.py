"""The rendering and feature-extraction stages, and the reader the visual models' trainer uses.

* ``render_scenes`` -> ``frames/<name>/vN/FloorPlan<N>/images.hdf5``: SAVN's ``images.hdf5`` layout, one uint8
  (R, R, 3) RGB frame per state key, gzip-compressed (standard HDF5; the flat-shaded frames shrink several
  times over the 270 KB of a raw 300 x 300 frame).
* ``build_features`` -> ``features/<name>/vN/FloorPlan<N>/resnet18_featuremap.hdf5``: SAVN's layout, one
  float32 (512, 7, 7) ResNet-18 conv map per state key; frames are rendered and encoded batch by batch and
  never stored. Beside them ``class_head.npz`` (the encoder's classification head, for Scene Priors) and
  ``encoder.json`` (which encoder: a user checkpoint, or the stand-in pretrained one).
* ``load_features`` -> :class:`FeatureSet`: per world, the feature maps of its states, keys checked.

Pipeline per batch of states: render at ``resolution`` (the simulator's camera), resize to ``input_size``
(bilinear, antialiased; SAVN resized AI2-THOR's 300 x 300 frames to 224), ImageNet-normalise, ResNet-18 up
to ``layer4``, and adaptive average pooling to 7 x 7 when the input is not 224 (a 112 input gives a 4 x 4 map).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.vision.resnet import MIN_INPUT_SIZE
from kgtool.vision.savn_io import FEATURE_SHAPE, FEATURES_FILE, IMAGES_FILE, SavnFeatureFile, SavnWriter

FEATURES_STAGE = "features"
FRAMES_STAGE = "frames"
CLASS_HEAD_FILE = "class_head.npz"
ENCODER_INFO_FILE = "encoder.json"
DTYPES = ("float32", "float16")


@dataclass(frozen=True)
class FeaturesConfig:
    """What the feature maps are computed from (all of it is in the artifact's fingerprint)."""

    resolution: int = 300  # side of the rendered frame in pixels (AI2-THOR's offline frames are 300)
    input_size: int = 224  # encoder input side; frames are resized to it (224: a native 7 x 7 map)
    horizons: tuple[int, ...] = (0, 30)  # camera pitches, i.e. the states of SimConfig(horizons=...)
    floorplans: tuple[int, ...] = ()  # floorplans to process; empty = every floorplan of the scene set
    dtype: str = "float32"  # dataset dtype in the HDF5 files (SAVN: float32; float16 halves the disk)

    def __post_init__(self) -> None:
        if self.resolution < MIN_INPUT_SIZE:
            raise KgtoolError(f"resolution {self.resolution} is below what the encoder accepts "
                              f"({MIN_INPUT_SIZE} px, ResNet-18's total stride)")
        if self.input_size < MIN_INPUT_SIZE:
            raise KgtoolError(f"input size {self.input_size} is below what the encoder accepts "
                              f"({MIN_INPUT_SIZE} px, ResNet-18's total stride)")
        if self.dtype not in DTYPES:
            raise KgtoolError(f"dtype {self.dtype!r}: use one of {', '.join(DTYPES)}")
        if not self.horizons:
            raise KgtoolError("horizons: give at least one camera pitch")


@dataclass(frozen=True)
class RuntimeConfig:
    """How the work is run (not part of the fingerprint: it does not change the results)."""

    batch_size: int = 32  # frames per encoder batch
    threads: int = 1  # torch threads per process
    workers: int = 1  # processes, each taking whole floorplans
    device: str = "cpu"  # torch device of the encoder ("cuda" where there is one)

    def __post_init__(self) -> None:
        for name in ("batch_size", "threads", "workers"):
            if getattr(self, name) <= 0:
                raise KgtoolError(f"{name} must be > 0 (got {getattr(self, name)})")


@dataclass(frozen=True)
class RenderConfig:
    """Parameters of ``kgtool render`` (the frames artifact)."""

    resolution: int = 300  # side of the frame in pixels
    horizons: tuple[int, ...] = (0, 30)  # camera pitches of the states
    floorplans: tuple[int, ...] = ()  # floorplans; empty = all (beware: ~270 KB per state at 300 x 300)

    def __post_init__(self) -> None:
        from kgtool.vision.render import MIN_RESOLUTION

        if self.resolution < MIN_RESOLUTION:
            raise KgtoolError(f"resolution {self.resolution} is below the renderer's minimum of {MIN_RESOLUTION} px")
        if not self.horizons:
            raise KgtoolError("horizons: give at least one camera pitch")


@dataclass
class StageResult:
    artifact: Artifact
    reused: bool
    stats: dict[str, Any] = field(default_factory=dict)


# ------------------------------------------------------------------------------------------- the encoder
@dataclass
class Encoder:
    """A ResNet-18 ready to encode frames, and what it is (for manifests and reports)."""

    model: Any
    info: dict[str, Any]
    artifact: Artifact | None = None  # the encoders artifact, when it is one
    weights_path: Path | None = None  # the user's checkpoint, when it is one

    def class_head(self) -> dict[str, np.ndarray | str]:
        fc = self.model.fc
        return {"weight": fc.weight.detach().cpu().numpy().astype(np.float32),
                "bias": fc.bias.detach().cpu().numpy().astype(np.float32),
                "activation": np.array(self.info.get("activation", "softmax"))}


def resolve_encoder(store: ArtifactStore, resnet_weights: Path | None = None, encoder_ref: str | None = None,
                    scenes_ref: str | None = None, pretrain_cfg=None, threads: int = 1,
                    show_progress: bool = True) -> Encoder:
    """The user's torchvision checkpoint (strictly checked), or an ``encoders`` artifact (given, or the
    stand-in pretrained on the scene set, built when absent)."""
    from kgtool.artifacts import sha256_file
    from kgtool.vision.pretrain import ENCODER_STAGE, PretrainConfig, load_encoder, pretrain_encoder
    from kgtool.vision.resnet import load_resnet18_state_dict

    if resnet_weights is not None and encoder_ref is not None:
        raise KgtoolError("give either --resnet-weights or --encoder, not both")
    if resnet_weights is not None:
        model = load_resnet18_state_dict(resnet_weights).eval()
        info = {"kind": "checkpoint", "architecture": "resnet18", "path": str(resnet_weights),
                "sha256": sha256_file(Path(resnet_weights)), "num_classes": model.num_classes,
                "activation": "softmax",
                "note": "user-supplied torchvision-format ResNet-18 checkpoint (e.g. ImageNet)"}
        return Encoder(model, info, weights_path=Path(resnet_weights))
    if encoder_ref is not None:
        artifact = store.resolve(encoder_ref, ENCODER_STAGE)
    elif pretrain_cfg is None and (found := _stand_in_for(store, scenes_ref)) is not None:
        artifact = found  # the latest stand-in already trained on this scene set
    else:
        artifact = pretrain_encoder(store, pretrain_cfg or PretrainConfig(), scenes_ref, threads=threads,
                                    show_progress=show_progress).artifact
    model, info = load_encoder(artifact)
    info = {k: v for k, v in info.items() if k != "classes"} | {"artifact": artifact.ref,
                                                                "num_classes": model.num_classes}
    return Encoder(model, info, artifact=artifact)


def _stand_in_for(store: ArtifactStore, scenes_ref: str | None) -> Artifact | None:
    """The newest ``encoders`` artifact whose upstream is this scene set (same fingerprint), if any."""
    from kgtool.scenes.store import STAGE as SCENES_STAGE
    from kgtool.vision.pretrain import ENCODER_STAGE

    scenes = store.resolve(scenes_ref, SCENES_STAGE)
    fingerprint = scenes.manifest.get("fingerprint")
    found = [a for a in store.list(ENCODER_STAGE)
             if any(u.get("stage") == SCENES_STAGE and u.get("fingerprint") == fingerprint
                    for u in a.manifest.get("upstream", []))]
    return max(found, key=lambda a: (a.manifest.get("created", ""), a.version)) if found else None


def encode_frames(model, frames: np.ndarray, input_size: int, device: str = "cpu") -> np.ndarray:
    """uint8 (B, R, R, 3) frames -> float32 (B, 512, 7, 7) conv maps (see the module docstring)."""
    import torch
    import torch.nn.functional as F

    from kgtool.vision.resnet import normalise

    with torch.inference_mode():
        x = normalise(torch.from_numpy(np.ascontiguousarray(frames))).to(device)
        if x.shape[-1] != input_size or x.shape[-2] != input_size:
            x = F.interpolate(x, size=(input_size, input_size), mode="bilinear", align_corners=False,
                              antialias=True)
        fmap = model.feature_map(x)
        if tuple(fmap.shape[-2:]) != FEATURE_SHAPE[1:]:
            fmap = F.adaptive_avg_pool2d(fmap, FEATURE_SHAPE[1:])
        return fmap.float().cpu().numpy()


# ------------------------------------------------------------------------------------- helpers
def _floorplans(scene_set, wanted: Sequence[int]) -> list[int]:
    have = list(scene_set.floorplans())
    if not wanted:
        return have
    missing = [f for f in wanted if f not in have]
    if missing:
        raise KgtoolError(f"scene set {scene_set.artifact.ref} has no floorplan {missing[0]} "
                          f"(it has {len(have)}: {have[0]}..{have[-1]})")
    return list(dict.fromkeys(int(f) for f in wanted))


def _sim_config(horizons: Sequence[int]):
    from kgtool.sim.world import SimConfig

    try:
        return SimConfig(horizons=tuple(int(h) for h in horizons))
    except (ValueError, TypeError) as exc:
        raise KgtoolError(f"horizons {tuple(horizons)}: {exc}") from None


def _rate(n: int, seconds: float) -> float:
    return round(n / seconds, 2) if seconds > 0 else float("nan")


# ------------------------------------------------------------------------------------- features stage
def _extract_floorplan(scene_set, fp: int, cfg: FeaturesConfig, rt: RuntimeConfig, encoder_model, out_dir: Path,
                       tick=None) -> dict[str, Any]:
    """Render and encode every state of one floorplan into ``out_dir/FloorPlan<fp>/resnet18_featuremap.hdf5``."""
    from kgtool.vision.render import Renderer

    world = scene_set.world(fp, _sim_config(cfg.horizons))
    renderer = Renderer.for_world(world, cfg.resolution)
    render_s = encode_s = 0.0
    path = out_dir / f"FloorPlan{fp}" / FEATURES_FILE
    attrs = {"kgtool": "resnet18_featuremap", "resolution": cfg.resolution, "input_size": cfg.input_size}
    with SavnWriter(path, FEATURE_SHAPE, cfg.dtype, attrs) as writer:
        for start in range(0, world.n_states, rt.batch_size):
            states = range(start, min(world.n_states, start + rt.batch_size))
            t0 = time.perf_counter()
            frames = renderer.render_world_states(world, states)
            t1 = time.perf_counter()
            fmap = encode_frames(encoder_model, frames, cfg.input_size, rt.device)
            t2 = time.perf_counter()
            writer.write([world.states[s] for s in states], fmap)
            render_s += t1 - t0
            encode_s += t2 - t1
            if tick is not None:
                tick(len(states))
    return {"floorplan": fp, "states": world.n_states, "render_seconds": render_s, "encode_seconds": encode_s}


def _worker_init(threads: int) -> None:
    import torch

    torch.set_num_threads(threads)


def _worker_run(args) -> dict[str, Any]:
    store_root, scenes_ref, fp, cfg, rt, state_path, out_dir = args
    import torch

    from kgtool.scenes.store import load_scene_set
    from kgtool.vision.resnet import ResNet18

    scene_set = load_scene_set(ArtifactStore(store_root), scenes_ref)
    state = torch.load(state_path, map_location="cpu", weights_only=True)
    model = ResNet18(num_classes=int(state["fc.weight"].shape[0]))
    model.load_state_dict(state, strict=False)
    model.eval().to(rt.device)
    return _extract_floorplan(scene_set, fp, cfg, rt, model, Path(out_dir))


def build_features(store: ArtifactStore, cfg: FeaturesConfig = FeaturesConfig(),
                   runtime: RuntimeConfig = RuntimeConfig(), scenes_ref: str | None = None,
                   resnet_weights: Path | None = None, encoder_ref: str | None = None, name: str | None = None,
                   force: bool = False, show_progress: bool = True, pretrain_cfg=None) -> StageResult:
    """ResNet-18 feature maps of every state of the scene set (or of ``cfg.floorplans``): a features artifact."""
    import torch

    from kgtool.scenes.store import load_scene_set

    torch.set_num_threads(runtime.threads)
    scene_set = load_scene_set(store, scenes_ref)
    fps = _floorplans(scene_set, cfg.floorplans)
    _sim_config(cfg.horizons)  # validate before any work
    encoder = resolve_encoder(store, resnet_weights, encoder_ref, scenes_ref, pretrain_cfg, runtime.threads,
                              show_progress)
    upstream = [scene_set.artifact] + ([encoder.artifact] if encoder.artifact is not None else [])
    params = {**asdict(cfg), "floorplans": fps, "encoder": encoder.info.get("artifact") or encoder.info["sha256"]}
    build = store.begin(FEATURES_STAGE, name or scene_set.artifact.name, params=params,
                        inputs={"resnet_weights": resnet_weights}, upstream=upstream)
    if build.existing is not None and not force:
        return StageResult(build.existing, True, build.existing.manifest.get("stats", {}))
    encoder.model.to(runtime.device)
    from kgtool.vision.progress import Progress

    per_fp: list[dict[str, Any]] = []
    t_start = time.perf_counter()
    with build as work:
        total = sum(scene_set.world(fp, _sim_config(cfg.horizons)).n_states for fp in fps)
        with Progress(show_progress) as prog:
            task = prog.task(f"features for {len(fps)} floorplan(s)", total)
            done = [0]

            def tick(k: int) -> None:
                done[0] += k
                prog.advance(task, k, rate=f"{done[0] / max(time.perf_counter() - t_start, 1e-9):.1f} states/s")

            if runtime.workers == 1 or len(fps) == 1:
                for fp in fps:
                    per_fp.append(_extract_floorplan(scene_set, fp, cfg, runtime, encoder.model, work, tick))
            else:
                import multiprocessing as mp

                state_path = work / ".encoder-state.pt"
                torch.save(encoder.model.state_dict(), state_path)
                jobs = [(str(store.root), scenes_ref, fp, cfg, runtime, str(state_path), str(work)) for fp in fps]
                ctx = mp.get_context("spawn")
                with ctx.Pool(min(runtime.workers, len(fps)), initializer=_worker_init,
                              initargs=(runtime.threads,)) as pool:
                    for rec in pool.imap_unordered(_worker_run, jobs):
                        per_fp.append(rec)
                        tick(rec["states"])
                state_path.unlink()
        wall = time.perf_counter() - t_start
        n = sum(r["states"] for r in per_fp)
        render_s = sum(r["render_seconds"] for r in per_fp)
        encode_s = sum(r["encode_seconds"] for r in per_fp)
        stats = {"floorplans": len(per_fp), "states": n, "wall_seconds": round(wall, 2),
                 "states_per_second": _rate(n, wall), "render_frames_per_second": _rate(n, render_s),
                 "encode_frames_per_second": _rate(n, encode_s), "runtime": asdict(runtime)}
        head = encoder.class_head()
        np.savez(work / CLASS_HEAD_FILE, **head)
        (work / ENCODER_INFO_FILE).write_text(json.dumps(encoder.info, indent=2) + "\n", encoding="utf-8")
        build.extra["stats"] = stats
        build.extra["encoder"] = encoder.info
        build.extra["horizons"] = list(cfg.horizons)
    assert build.artifact is not None
    return StageResult(build.artifact, False, stats)


# ------------------------------------------------------------------------------------- reading features
class FeatureSet:
    """A features artifact: per floorplan, the SAVN-layout feature file; the encoder's class head."""

    def __init__(self, artifact: Artifact):
        self.artifact = artifact
        manifest = artifact.manifest
        self.encoder: dict[str, Any] = manifest.get("encoder") or json.loads(
            artifact.file(ENCODER_INFO_FILE).read_text(encoding="utf-8"))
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
        p = self.artifact.path / f"FloorPlan{int(floorplan)}" / FEATURES_FILE
        if not p.is_file():
            raise KgtoolError(f"features {self.artifact.ref} have no FloorPlan{floorplan} (computed for "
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
        from kgtool.vision.feature_cache import cache_path, cache_writable, open_cached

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


# ------------------------------------------------------------------------------------- frames stage
def render_scenes(store: ArtifactStore, cfg: RenderConfig = RenderConfig(), scenes_ref: str | None = None,
                  name: str | None = None, force: bool = False, show_progress: bool = True) -> StageResult:
    """Rendered frames of every state, SAVN's ``images.hdf5`` per floorplan, plus a preview PNG per floorplan."""
    from kgtool.scenes.store import load_scene_set
    from kgtool.vision.progress import Progress
    from kgtool.vision.render import Renderer

    scene_set = load_scene_set(store, scenes_ref)
    fps = _floorplans(scene_set, cfg.floorplans)
    sim_cfg = _sim_config(cfg.horizons)
    params = {**asdict(cfg), "floorplans": fps}
    build = store.begin(FRAMES_STAGE, name or scene_set.artifact.name, params=params, upstream=[scene_set.artifact])
    if build.existing is not None and not force:
        return StageResult(build.existing, True, build.existing.manifest.get("stats", {}))
    r = cfg.resolution
    t0 = time.perf_counter()
    n = 0
    with build as work:
        worlds = {fp: scene_set.world(fp, sim_cfg) for fp in fps}
        with Progress(show_progress) as prog:
            task = prog.task(f"rendering {len(fps)} floorplan(s)", sum(w.n_states for w in worlds.values()))
            for fp, world in worlds.items():
                renderer = Renderer.for_world(world, r)
                with SavnWriter(work / f"FloorPlan{fp}" / IMAGES_FILE, (r, r, 3), "uint8",
                                {"kgtool": "images", "resolution": r}, compression="gzip") as writer:
                    for start in range(0, world.n_states, 64):
                        states = range(start, min(world.n_states, start + 64))
                        writer.write([world.states[s] for s in states], renderer.render_world_states(world, states))
                        n += len(states)
                        prog.advance(task, len(states),
                                     rate=f"{n / max(time.perf_counter() - t0, 1e-9):.1f} frames/s")
                _preview(world, renderer, work / f"FloorPlan{fp}" / "preview.png")
        wall = time.perf_counter() - t0
        stats = {"floorplans": len(fps), "frames": n, "wall_seconds": round(wall, 2),
                 "frames_per_second": _rate(n, wall)}
        build.extra["stats"] = stats
    assert build.artifact is not None
    return StageResult(build.artifact, False, stats)


def _preview(world, renderer, path: Path, n: int = 8) -> None:
    """A strip of the 8 rotations at the first reachable cell (horizon 0), for a quick look."""
    from kgtool.vision.render import write_png

    first = [s for s in range(world.n_states) if world.state_cell[s] == world.state_cell[0]
             and world.state_horizon[s] == world.config.horizons[0]][:n]
    frames = renderer.render_world_states(world, first)
    write_png(np.concatenate(list(frames), axis=1), path)


def render_view(store: ArtifactStore, floorplan: int, state: str, png: Path, resolution: int = 300,
                scenes_ref: str | None = None, horizons: Sequence[int] = (0, 30)) -> Path:
    """Write the frame of one state (a SAVN key) of one floorplan to a PNG file."""
    from kgtool.scenes.store import load_scene_set
    from kgtool.vision.render import Renderer, write_png

    scene_set = load_scene_set(store, scenes_ref)
    _floorplans(scene_set, [floorplan])
    world = scene_set.world(int(floorplan), _sim_config(horizons))
    if state not in world.state_index:
        example = world.states[0]
        raise KgtoolError(f"{state!r} is not a state of FloorPlan{floorplan} (states look like {example!r})")
    renderer = Renderer.for_world(world, resolution)
    frame = renderer.render(renderer.pose_of_state(world, world.state_index[state]))
    return write_png(frame, Path(png))


def feature_files_summary(fs: FeatureSet) -> dict[str, Any]:
    """Floorplans, encoder and sizes of a features artifact (for ``kgtool features show``)."""
    files = [fs.path(fp) for fp in fs.floorplans]
    return {"artifact": fs.artifact.ref, "floorplans": len(files), "encoder": fs.encoder,
            "bytes": sum(os.path.getsize(f) for f in files), "horizons": list(fs.horizons)}


# ------------------------------------------------------------------------------------- trainer / evaluator hooks
def attach_visual_inputs(store: ArtifactStore, inputs, features_ref: str | None = None) -> FeatureSet | None:
    """Give the training stage's resolved inputs what a visual model needs: every train/validation EnvWorld
    gets ``visual`` (its floorplan's feature maps, keys checked against the world's states), the features
    artifact joins ``inputs.upstream`` and the encoder's class head joins the model inputs."""
    from kgtool.scenes.store import load_scene_set

    scene_set = load_scene_set(store, inputs.scenes_ref)
    worlds = list(inputs.train_worlds) + list(inputs.val_worlds)
    if features_ref is None and FEATURES_STAGE not in _names_for(store, scene_set.artifact) and worlds and all(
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


def _names_for(store: ArtifactStore, scenes: Artifact | None) -> set[str]:
    """{"features"} when a features artifact exists for the scene set's name."""
    return {FEATURES_STAGE} if scenes is not None and scenes.name in store.names(FEATURES_STAGE) else set()


def gather_features(env_worlds: Sequence[Any], world_ids: Sequence[int], states: Sequence[int]):
    """float32 (k, 512, 7, 7): the feature map of ``states[i]`` in ``env_worlds[world_ids[i]].visual``."""
    import torch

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


def visual_builder(store: ArtifactStore, builder, upstream: dict[str, Artifact]):
    """The evaluator's observation builder for a visual model: the run's own features artifact (its
    upstream), or the latest features of its scene set when the run does not name one."""
    fs_art = upstream.get(FEATURES_STAGE)
    scenes = upstream.get("scenes")
    if fs_art is not None:
        fs = FeatureSet(fs_art)
    elif not _names_for(store, scenes):
        fs = None  # imported SAVN offline data: each scene's own resnet18_featuremap.hdf5
    else:
        fs = load_features(store, scenes=scenes)
    from kgtool.vision.observe import VisualObservationBuilder

    return VisualObservationBuilder.wrap(builder, fs)
