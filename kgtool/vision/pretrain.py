"""The stand-in for ImageNet pretraining: ResNet-18 trained to say which object types a rendered frame shows.

No checkpoint can be downloaded here, so when the user gives none (``--resnet-weights``), kgtool trains the
encoder on the scene set's own frames: states sampled from the training floorplans, rendered with
:mod:`kgtool.vision.render`, labelled with the object types the simulator reports visible from them
(multi-label, one binary cross-entropy per vocabulary type). The result is an ``encoders`` artifact
(``encoder.pt`` in torchvision's layout, ``encoder.json``, the loss curve), and every features artifact and
report built on it names it.

What it is and is not: a ResNet-18 whose conv map carries the objects of these scenes (the information the
paper's models need from their features), trained for minutes on CPU; it is not an ImageNet encoder, and
figures obtained with it are not the paper's ResNet figures. The held-out mean average precision on frames of
floorplans it never saw is recorded so its quality is visible.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.figures import pyplot
from kgtool.jsonio import load_json
from kgtool.scenes.store import load_scene_set
from kgtool.sim.world import SimConfig
from kgtool.vision.progress import Progress
from kgtool.vision.render import Renderer
from kgtool.vision.resnet import MIN_INPUT_SIZE, ResNet18, check_resnet18_state_dict, normalise
from kgtool.vocab import load_vocabulary

ENCODER_STAGE = "encoders"
DEFAULT_ENCODER_NAME = "builtin-multilabel"


@dataclass(frozen=True)
class PretrainConfig:
    """Parameters of the multi-label stand-in pretraining."""

    steps: int = 300  # optimiser steps (batches)
    batch_size: int = 32  # frames per step
    lr: float = 1e-3  # Adam learning rate
    input_size: int = 96  # frames are rendered at this side length (pixels) for pretraining
    frames: int = 4096  # training frames, sampled uniformly over the training floorplans' states
    val_frames: int = 512  # held-out frames, from the validation floorplans (or held-out states if none)
    split: str = "rl-train"  # floorplans that train it (the rooms' split names); never the test floorplans
    val_split: str = "val"  # floorplans it is evaluated on
    horizons: tuple[int, ...] = (0, 30)  # camera pitches of the sampled states
    seed: int = 0  # sampling and initialisation seed

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size", "frames"):
            if getattr(self, name) <= 0:
                raise KgtoolError(f"pretraining {name} must be > 0 (got {getattr(self, name)})")
        if self.input_size < MIN_INPUT_SIZE:
            raise KgtoolError(f"pretraining input size {self.input_size} is below the encoder's minimum of "
                              f"{MIN_INPUT_SIZE} px (ResNet-18's total stride)")
        if not self.lr > 0:
            raise KgtoolError(f"pretraining learning rate must be > 0 (got {self.lr})")


@dataclass
class PretrainResult:
    artifact: Artifact
    reused: bool
    stats: dict[str, Any] = field(default_factory=dict)


def _labels(world, states: np.ndarray, type_index: dict[str, int]) -> np.ndarray:
    """float32 (k, V) multi-hot of the types visible from each state (the simulator's visibility)."""
    obj_type = np.array([type_index.get(o.type, -1) for o in world.objects], dtype=np.int64)
    out = np.zeros((len(states), len(type_index)), dtype=np.float32)
    ptr, vis = world.visible_ptr, world.visible_obj
    for i, s in enumerate(states.tolist()):
        t = obj_type[vis[ptr[s]:ptr[s + 1]]]
        out[i, t[t >= 0]] = 1.0
    return out


def sample_frames(scene_set, floorplans: Sequence[int], n: int, input_size: int, sim_config, types: Sequence[str],
                  rng: np.random.Generator, progress=None) -> tuple[np.ndarray, np.ndarray]:
    """Render ``n`` frames of random states spread evenly over ``floorplans``: (uint8 frames, float labels)."""
    type_index = {t: i for i, t in enumerate(types)}
    per = [n // len(floorplans) + (1 if i < n % len(floorplans) else 0) for i in range(len(floorplans))]
    frames = np.empty((n, input_size, input_size, 3), dtype=np.uint8)
    labels = np.empty((n, len(types)), dtype=np.float32)
    at = 0
    for fp, k in zip(floorplans, per):
        if k == 0:
            continue
        world = scene_set.world(fp, sim_config)
        states = rng.choice(world.n_states, size=k, replace=k > world.n_states)
        renderer = Renderer.for_world(world, input_size)
        frames[at:at + k] = renderer.render_world_states(world, states)
        labels[at:at + k] = _labels(world, states, type_index)
        at += k
        if progress is not None:
            progress(k)
    return frames, labels


def average_precision(scores: np.ndarray, labels: np.ndarray) -> tuple[float, int]:
    """Mean over classes with at least one positive of the average precision; (mAP, classes counted)."""
    aps = []
    for c in range(labels.shape[1]):
        y = labels[:, c] > 0.5
        if not y.any():
            continue
        order = np.argsort(-scores[:, c], kind="stable")
        hits = y[order]
        precision = np.cumsum(hits) / np.arange(1, len(hits) + 1)
        aps.append(float((precision * hits).sum() / hits.sum()))
    return (float(np.mean(aps)) if aps else float("nan")), len(aps)


def pretrain_encoder(store: ArtifactStore, cfg: PretrainConfig = PretrainConfig(), scenes_ref: str | None = None,
                     name: str = DEFAULT_ENCODER_NAME, vocab_path: Path | None = None, force: bool = False,
                     threads: int = 1, show_progress: bool = True) -> PretrainResult:
    """Train (or reuse) the stand-in encoder on the scene set's own frames; an ``encoders/<name>`` artifact."""
    torch.set_num_threads(max(1, int(threads)))
    vocab = load_vocabulary(vocab_path)
    types = list(vocab.types)
    scene_set = load_scene_set(store, scenes_ref)
    assert scene_set.artifact is not None  # loaded from the store
    train_fps = list(scene_set.floorplans(split=cfg.split))
    val_fps = [f for f in scene_set.floorplans(split=cfg.val_split) if f not in train_fps]
    if not train_fps:
        raise KgtoolError(f"scene set {scene_set.artifact.ref} has no floorplans in split {cfg.split!r} to "
                          "pretrain the encoder on")
    sim_config = SimConfig(horizons=tuple(cfg.horizons))
    params = {**asdict(cfg), "types": types}
    build = store.begin(ENCODER_STAGE, name, params=params, inputs={"vocab": vocab_path},
                        upstream=[scene_set.artifact])
    if build.existing is not None and not force:
        return PretrainResult(build.existing, True, build.existing.manifest.get("stats", {}))

    rng = np.random.default_rng(cfg.seed)
    torch.manual_seed(cfg.seed)
    t0 = time.perf_counter()
    with Progress(show_progress) as prog:
        fs = _frame_sets(scene_set, cfg, train_fps, val_fps, sim_config, types, rng, prog)
        render_s = time.perf_counter() - t0
        model, losses, train_s = _train(fs.frames, fs.labels, cfg, len(types), rng, prog)
        model.eval()
        stats: dict[str, Any] = {"train_frames": int(len(fs.frames)), "train_floorplans": train_fps,
                                 "positive_rate": float(fs.labels.mean()), "final_loss": float(np.mean(losses[-10:])),
                                 "render_seconds": round(render_s, 2), "train_seconds": round(train_s, 2),
                                 "steps_per_second": round(cfg.steps / max(train_s, 1e-9), 3)}
        if fs.val_frames is not None:
            stats.update(_validation_stats(model, fs))
    encoder_info = {
        "kind": "pretrained-builtin", "architecture": "resnet18", "classes": types, "activation": "sigmoid",
        "input_size": cfg.input_size, "scenes": scene_set.artifact.ref, "note":
        "multi-label visible-type stand-in for ImageNet pretraining (kgtool.vision.pretrain)", **stats,
    }
    with build as work:
        torch.save(model.state_dict(), work / "encoder.pt")
        (work / "encoder.json").write_text(json.dumps(encoder_info, indent=2) + "\n", encoding="utf-8")
        with open(work / "loss.csv", "w", encoding="utf-8") as fh:
            fh.write("step,loss\n")
            for i, value in enumerate(losses, 1):
                fh.write(f"{i},{value:.6f}\n")
        _loss_plot(losses, work / "loss.png", stats)
        build.extra["stats"] = stats
        build.extra["encoder"] = {k: v for k, v in encoder_info.items() if k != "classes"}
    assert build.artifact is not None
    return PretrainResult(build.artifact, False, stats)


@dataclass
class _FrameSets:
    """The rendered training frames and their visible-type labels, and the validation ones (None without)."""

    frames: np.ndarray
    labels: np.ndarray
    val_frames: np.ndarray | None = None
    val_labels: np.ndarray | None = None
    val_source: str = ""


def _frame_sets(scene_set, cfg: PretrainConfig, train_fps: list[int], val_fps: list[int], sim_config: SimConfig,
                types: list[str], rng: np.random.Generator, prog: Progress) -> _FrameSets:
    """Render the training frames, then the validation frames from the validation floorplans, or, when the set
    has none, hold out the last training frames."""
    n_val = cfg.val_frames if cfg.val_frames > 0 else 0
    task = prog.task("rendering pretraining frames", cfg.frames + n_val)
    frames, labels = sample_frames(scene_set, train_fps, cfg.frames, cfg.input_size, sim_config, types, rng,
                                   lambda k: prog.advance(task, k))
    if n_val and val_fps:
        val_frames, val_labels = sample_frames(scene_set, val_fps, n_val, cfg.input_size, sim_config, types,
                                               rng, lambda k: prog.advance(task, k))
        return _FrameSets(frames, labels, val_frames, val_labels, f"floorplans {val_fps}")
    if n_val:  # no validation floorplans in this set: hold out part of the training frames
        n_val = min(n_val, max(1, len(frames) // 5))
        held_out = _FrameSets(frames[:-n_val], labels[:-n_val], frames[-n_val:], labels[-n_val:],
                              "held-out frames of the training floorplans (the set has no validation floorplans)")
        prog.advance(task, n_val)
        return held_out
    return _FrameSets(frames, labels)


def _train(frames: np.ndarray, labels: np.ndarray, cfg: PretrainConfig, n_types: int, rng: np.random.Generator,
           prog: Progress) -> tuple[ResNet18, list[float], float]:
    """Adam on the multi-label loss over random batches of the frames; (model, batch losses, seconds)."""
    model = ResNet18(num_classes=n_types)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    model.train()
    losses = []
    t1 = time.perf_counter()
    task = prog.task("pretraining the encoder", cfg.steps)
    x_all = torch.from_numpy(frames)
    y_all = torch.from_numpy(labels)
    for _step in range(cfg.steps):
        idx = torch.from_numpy(rng.integers(0, len(frames), size=cfg.batch_size))
        logits = model(normalise(x_all[idx]))
        loss = F.binary_cross_entropy_with_logits(logits, y_all[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
        prog.advance(task, 1, description=f"pretraining the encoder (loss {losses[-1]:.4f})")
    return model, losses, time.perf_counter() - t1


def _validation_stats(model: ResNet18, fs: _FrameSets) -> dict[str, Any]:
    """The encoder's mean average precision and micro F1 on the validation frames, beside the class-frequency
    prior's mean average precision."""
    assert fs.val_frames is not None and fs.val_labels is not None
    val_frames, val_labels = fs.val_frames, fs.val_labels
    with torch.no_grad():
        scores = torch.cat([model(normalise(torch.from_numpy(val_frames[i:i + 64]))).sigmoid()
                            for i in range(0, len(val_frames), 64)]).numpy()
    m_ap, n_cls = average_precision(scores, val_labels)
    prior_ap, _ = average_precision(np.broadcast_to(fs.labels.mean(axis=0), val_labels.shape).copy(), val_labels)
    pred = scores > 0.5
    tp = float((pred & (val_labels > 0.5)).sum())
    f1 = 2 * tp / max(float(pred.sum() + (val_labels > 0.5).sum()), 1.0)
    return {"val_frames": int(len(val_frames)), "val_source": fs.val_source,
            "val_mean_average_precision": round(m_ap, 4), "val_classes": n_cls,
            "val_map_of_class_frequency_prior": round(prior_ap, 4), "val_micro_f1": round(f1, 4)}


def _loss_plot(losses: list[float], path: Path, stats: dict[str, Any]) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=110)
    steps = np.arange(1, len(losses) + 1)
    ax.plot(steps, losses, lw=0.8, alpha=0.5, label="batch loss")
    w = max(1, len(losses) // 20)
    if len(losses) >= w:
        smooth = np.convolve(losses, np.ones(w) / w, mode="valid")
        ax.plot(steps[w - 1:], smooth, lw=1.6, label=f"mean of {w}")
    ax.set_xlabel("step")
    ax.set_ylabel("multi-label BCE")
    title = "stand-in encoder pretraining"
    if "val_mean_average_precision" in stats:
        title += f" (held-out mAP {stats['val_mean_average_precision']:.3f})"
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def load_encoder(artifact: Artifact):
    """(ResNet18 in eval mode, encoder.json dict) of an ``encoders`` artifact."""
    info = load_json(artifact.file("encoder.json"))
    path = artifact.file("encoder.pt")
    state = check_resnet18_state_dict(torch.load(path, map_location="cpu", weights_only=True), str(path))
    model = ResNet18(num_classes=int(state["fc.weight"].shape[0]))
    model.load_state_dict(state, strict=False)
    return model.eval(), info
