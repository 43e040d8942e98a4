"""The feature-extraction stage (``kgtool features build``) and the encoder it runs.

* ``build_features`` -> ``features/<name>/vN/FloorPlan<N>/resnet18_featuremap.hdf5``: SAVN's layout, one
  float32 (512, 7, 7) ResNet-18 conv map per state key; frames are rendered and encoded batch by batch and
  never stored. Beside them ``class_head.npz`` (the encoder's classification head, for Scene Priors) and
  ``encoder.json`` (which encoder: a user checkpoint, or the stand-in pretrained one).

Reading the artifact is :mod:`kgtool.vision.feature_set`; the frames stage is :mod:`kgtool.vision.frames`; what
the trainer and the evaluator call is :mod:`kgtool.vision.visual_inputs`.

Pipeline per batch of states: render at ``resolution`` (the simulator's camera), resize to ``input_size``
(bilinear, antialiased; SAVN resized AI2-THOR's 300 x 300 frames to 224), ImageNet-normalise, ResNet-18 up
to ``layer4``, and adaptive average pooling to 7 x 7 when the input is not 224 (a 112 input gives a 4 x 4 map).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from kgtool.artifacts import Artifact, ArtifactStore, sha256_file
from kgtool.errors import KgtoolError
from kgtool.scenes.store import STAGE as SCENES_STAGE
from kgtool.scenes.store import load_scene_set
from kgtool.sim.world import SimConfig
from kgtool.vision.feature_set import CLASS_HEAD_FILE, ENCODER_INFO_FILE, FEATURES_STAGE
from kgtool.vision.pretrain import ENCODER_STAGE, PretrainConfig, load_encoder, pretrain_encoder
from kgtool.vision.progress import Progress
from kgtool.vision.render import Renderer
from kgtool.vision.resnet import MIN_INPUT_SIZE, ResNet18, load_resnet18_state_dict, normalise
from kgtool.vision.savn_io import FEATURE_SHAPE, FEATURES_FILE, SavnWriter
from kgtool.vocab import floorplan_id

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


@dataclass
class StageResult:
    """What a vision stage built (or reused) and its statistics."""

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
    scenes = store.resolve(scenes_ref, SCENES_STAGE)
    fingerprint = scenes.manifest.get("fingerprint")
    found = [a for a in store.list(ENCODER_STAGE)
             if any(u.get("stage") == SCENES_STAGE and u.get("fingerprint") == fingerprint
                    for u in a.manifest.get("upstream", []))]
    return max(found, key=lambda a: (a.manifest.get("created", ""), a.version)) if found else None


def encode_frames(model, frames: np.ndarray, input_size: int, device: str = "cpu") -> np.ndarray:
    """uint8 (B, R, R, 3) frames -> float32 (B, 512, 7, 7) conv maps (see the module docstring)."""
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
def pick_floorplans(scene_set, wanted: Sequence[int]) -> list[int]:
    """The floorplans ``wanted`` (all of the scene set's when empty), each checked to be in it."""
    have = list(scene_set.floorplans())
    if not wanted:
        return have
    missing = [f for f in wanted if f not in have]
    if missing:
        raise KgtoolError(f"scene set {scene_set.artifact.ref} has no floorplan {missing[0]} "
                          f"(it has {len(have)}: {have[0]}..{have[-1]})")
    return list(dict.fromkeys(int(f) for f in wanted))


def sim_config(horizons: Sequence[int]):
    """The simulator configuration whose states have these camera pitches (KgtoolError when invalid)."""
    try:
        return SimConfig(horizons=tuple(int(h) for h in horizons))
    except (ValueError, TypeError) as exc:
        raise KgtoolError(f"horizons {tuple(horizons)}: {exc}") from None


def per_second(n: int, seconds: float) -> float:
    """``n / seconds`` to two decimals (NaN for no time)."""
    return round(n / seconds, 2) if seconds > 0 else float("nan")


# ------------------------------------------------------------------------------------- features stage
def _extract_floorplan(scene_set, fp: int, cfg: FeaturesConfig, rt: RuntimeConfig, encoder_model, out_dir: Path,
                       tick=None) -> dict[str, Any]:
    """Render and encode every state of one floorplan into ``out_dir/FloorPlan<fp>/resnet18_featuremap.hdf5``."""
    world = scene_set.world(fp, sim_config(cfg.horizons))
    renderer = Renderer.for_world(world, cfg.resolution)
    render_s = encode_s = 0.0
    path = out_dir / floorplan_id(fp) / FEATURES_FILE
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
    torch.set_num_threads(threads)


def _worker_run(args) -> dict[str, Any]:
    store_root, scenes_ref, fp, cfg, rt, state_path, out_dir = args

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
    torch.set_num_threads(runtime.threads)
    scene_set = load_scene_set(store, scenes_ref)
    assert scene_set.artifact is not None  # loaded from the store
    fps = pick_floorplans(scene_set, cfg.floorplans)
    sim_config(cfg.horizons)  # validate before any work
    encoder = resolve_encoder(store, resnet_weights, encoder_ref, scenes_ref, pretrain_cfg, runtime.threads,
                              show_progress)
    upstream = [scene_set.artifact] + ([encoder.artifact] if encoder.artifact is not None else [])
    params = {**asdict(cfg), "floorplans": fps, "encoder": encoder.info.get("artifact") or encoder.info["sha256"]}
    build = store.begin(FEATURES_STAGE, name or scene_set.artifact.name, params=params,
                        inputs={"resnet_weights": resnet_weights}, upstream=upstream)
    if build.existing is not None and not force:
        return StageResult(build.existing, True, build.existing.manifest.get("stats", {}))
    encoder.model.to(runtime.device)

    per_fp: list[dict[str, Any]] = []
    t_start = time.perf_counter()
    with build as work:
        total = sum(scene_set.world(fp, sim_config(cfg.horizons)).n_states for fp in fps)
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
                 "states_per_second": per_second(n, wall), "render_frames_per_second": per_second(n, render_s),
                 "encode_frames_per_second": per_second(n, encode_s), "runtime": asdict(runtime)}
        head = encoder.class_head()
        # mypy matches the ** arrays against savez's bool allow_pickle keyword; they are the head's arrays
        np.savez(work / CLASS_HEAD_FILE, **head)  # type: ignore[arg-type]
        (work / ENCODER_INFO_FILE).write_text(json.dumps(encoder.info, indent=2) + "\n", encoding="utf-8")
        build.extra["stats"] = stats
        build.extra["encoder"] = encoder.info
        build.extra["horizons"] = list(cfg.horizons)
    assert build.artifact is not None
    return StageResult(build.artifact, False, stats)


