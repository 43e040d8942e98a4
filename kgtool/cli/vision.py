"""CLI of the visual stream: `kgtool render` (also `kgtool scenes render`) and `kgtool features ...`.

Commands only parse options, call the stage functions in kgtool.vision and print; torch is imported inside.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from kgtool.cli.common import (
    DEFAULT_OUT,
    ForceOption,
    OutOption,
    echo,
    echo_reused,
    handle_errors,
    parse_floorplan_options,
    parse_horizons,
)
from kgtool.errors import KgtoolError
from kgtool.vocab import floorplan_id

features_app = typer.Typer(help="ResNet-18 feature maps per state (SAVN's resnet18_featuremap.hdf5).",
                           no_args_is_help=True)

ScenesOption = Annotated[Optional[str], typer.Option("--scenes", help="Scene set (artifact ref); default: the latest.")]
FloorplanOption = Annotated[Optional[list[str]], typer.Option(
    "--floorplan", "-f", help="Floorplan (12 or FloorPlan12; repeat, or comma-separate); default: all.")]
HorizonsOption = Annotated[str, typer.Option("--horizons", help="Camera pitches, comma-separated (degrees).")]
ResolutionOption = Annotated[int, typer.Option("--resolution", help="Rendered frame side in pixels.")]
NameOption = Annotated[Optional[str], typer.Option("--name", help="Artifact name; default: the scene set's name.")]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="No progress display.")]


def _store(out: Path):
    from kgtool.artifacts import ArtifactStore  # lazy: CLI start-up

    return ArtifactStore(out)


def _render(out: Path, scenes: str | None, floorplan: list[str] | None, resolution: int, horizons: str,
            view: str | None, png: Path | None, name: str | None, force: bool, quiet: bool) -> None:
    from kgtool.vision.frames import RenderConfig, render_scenes, render_view  # lazy: torch

    fps = parse_floorplan_options(floorplan)
    hz = parse_horizons(horizons)
    if view is not None or png is not None:
        if view is None or png is None or len(fps) != 1:
            raise KgtoolError("--view STATE and --png FILE go together, with exactly one --floorplan")
        RenderConfig(resolution=resolution, horizons=hz)  # validates the resolution
        path = render_view(_store(out), fps[0], view, png, resolution, scenes, hz)
        echo(f"wrote {path} ({floorplan_id(fps[0])}, state {view}, {resolution}x{resolution})")
        return
    cfg = RenderConfig(resolution=resolution, horizons=hz, floorplans=fps)
    res = render_scenes(_store(out), cfg, scenes, name, force, show_progress=not quiet)
    if res.reused:
        echo_reused(res.artifact.ref)
    else:
        s = res.stats
        echo(f"wrote {res.artifact.ref}: {s['frames']} frames of {s['floorplans']} floorplan(s) at "
             f"{resolution}x{resolution}, {s['frames_per_second']} frames/s ({res.artifact.path})")


@handle_errors
def render_cmd(
    floorplan: FloorplanOption = None,
    resolution: ResolutionOption = 300,
    horizons: HorizonsOption = "0,30",
    view: Annotated[Optional[str], typer.Option(
        "--view", help="One state key x|z|rotation|horizon (with --png).")] = None,
    png: Annotated[Optional[Path], typer.Option(
        "--png", help="Write that state's frame to this PNG.", dir_okay=False)] = None,
    scenes: ScenesOption = None,
    name: NameOption = None,
    out: OutOption = DEFAULT_OUT,
    force: ForceOption = False,
    quiet: QuietOption = False,
) -> None:
    """Render egocentric RGB frames (SAVN images.hdf5 per floorplan), or one state's frame to a PNG."""
    _render(out, scenes, floorplan, resolution, horizons, view, png, name, force, quiet)


def register(app: typer.Typer) -> None:
    """Add `render` and the `features` group to the main app (and `render` to `scenes` when it exists)."""
    app.command("render")(render_cmd)
    for group in getattr(app, "registered_groups", []):
        if group.name == "scenes" and group.typer_instance is not None:
            group.typer_instance.command("render")(render_cmd)
    app.add_typer(features_app, name="features")


@features_app.command("build")
@handle_errors
def features_build(
    floorplan: FloorplanOption = None,
    resolution: ResolutionOption = 300,
    input_size: Annotated[int, typer.Option(
        "--input-size", help="Encoder input side (frames are resized); 224 gives a native 7x7 map.")] = 224,
    horizons: HorizonsOption = "0,30",
    resnet_weights: Annotated[Optional[Path], typer.Option(
        "--resnet-weights", help="torchvision-format ResNet-18 checkpoint (e.g. ImageNet) on disk.", exists=True,
        dir_okay=False, readable=True)] = None,
    encoder: Annotated[Optional[str], typer.Option(
        "--encoder", help="An encoders artifact ref (default: the stand-in, pretrained when absent).")] = None,
    dtype: Annotated[str, typer.Option("--dtype", help="float32 (SAVN) or float16 (half the disk).")] = "float32",
    batch_size: Annotated[int, typer.Option("--batch-size", help="Frames per encoder batch.")] = 32,
    threads: Annotated[int, typer.Option("--threads", help="torch threads per process.")] = 1,
    workers: Annotated[int, typer.Option("--workers", help="Processes (each takes whole floorplans).")] = 1,
    device: Annotated[str, typer.Option("--device", help="torch device for the encoder (cpu, cuda).")] = "cpu",
    pretrain_steps: Annotated[Optional[int], typer.Option(
        "--pretrain-steps",
        help="Pretrain a new stand-in encoder with this many steps (default: reuse the latest one trained on this "
             "scene set, or pretrain with the defaults).")] = None,
    scenes: ScenesOption = None,
    name: NameOption = None,
    out: OutOption = DEFAULT_OUT,
    force: ForceOption = False,
    quiet: QuietOption = False,
) -> None:
    """Render and encode every state: features/<name>/vN/FloorPlanN/resnet18_featuremap.hdf5."""
    from kgtool.vision.features import FeaturesConfig, RuntimeConfig, build_features  # lazy: torch
    from kgtool.vision.pretrain import PretrainConfig  # lazy: torch

    cfg = FeaturesConfig(resolution=resolution, input_size=input_size, horizons=parse_horizons(horizons),
                         floorplans=parse_floorplan_options(floorplan), dtype=dtype)
    rt = RuntimeConfig(batch_size=batch_size, threads=threads, workers=workers, device=device)
    if device.startswith("cuda"):
        import torch  # lazy: torch

        if not torch.cuda.is_available():
            raise KgtoolError(f"--device {device}: this torch has no CUDA device")
    res = build_features(_store(out), cfg, rt, scenes, resnet_weights, encoder, name, force,
                         show_progress=not quiet,
                         pretrain_cfg=None if pretrain_steps is None else PretrainConfig(steps=pretrain_steps))
    enc = res.artifact.manifest.get("encoder", {})
    what = enc.get("artifact") or enc.get("path")
    if res.reused:
        echo_reused(res.artifact.ref)
    else:
        s = res.stats
        echo(f"wrote {res.artifact.ref}: {s['states']} states of {s['floorplans']} floorplan(s) in "
             f"{s['wall_seconds']} s ({s['states_per_second']} states/s; render {s['render_frames_per_second']}, "
             f"encode {s['encode_frames_per_second']} frames/s)")
    echo(f"encoder: {enc.get('kind')} ({what})")


@features_app.command("pretrain")
@handle_errors
def features_pretrain(
    steps: Annotated[int, typer.Option("--steps", help="Optimiser steps.")] = 300,
    batch_size: Annotated[int, typer.Option("--batch-size", help="Frames per step.")] = 32,
    input_size: Annotated[int, typer.Option("--input-size", help="Frame side for pretraining (pixels).")] = 96,
    frames: Annotated[int, typer.Option(
        "--frames", help="Training frames sampled from the training floorplans.")] = 4096,
    val_frames: Annotated[int, typer.Option("--val-frames", help="Held-out frames (validation floorplans).")] = 512,
    lr: Annotated[float, typer.Option("--lr", help="Adam learning rate.")] = 1e-3,
    horizons: HorizonsOption = "0,30",
    seed: Annotated[int, typer.Option("--seed")] = 0,
    threads: Annotated[int, typer.Option("--threads", help="torch threads.")] = 1,
    vocab: Annotated[Optional[Path], typer.Option(
        "--vocab", help="Vocabulary file (class list); default MJOLNIR's 101 types.", exists=True,
        dir_okay=False)] = None,
    scenes: ScenesOption = None,
    name: Annotated[str, typer.Option("--name", help="Artifact name.")] = "builtin-multilabel",
    out: OutOption = DEFAULT_OUT,
    force: ForceOption = False,
    quiet: QuietOption = False,
) -> None:
    """Pretrain the stand-in encoder: ResNet-18 predicting the visible object types of rendered frames."""
    from kgtool.vision.pretrain import PretrainConfig, pretrain_encoder  # lazy: torch

    cfg = PretrainConfig(steps=steps, batch_size=batch_size, lr=lr, input_size=input_size, frames=frames,
                         val_frames=val_frames, horizons=parse_horizons(horizons), seed=seed)
    res = pretrain_encoder(_store(out), cfg, scenes, name, vocab, force, threads, show_progress=not quiet)
    if res.reused:
        echo_reused(res.artifact.ref)
        return
    s = res.stats
    line = f"wrote {res.artifact.ref}: {s['train_frames']} frames, final loss {s['final_loss']:.4f}"
    if "val_mean_average_precision" in s:
        line += (f", held-out mAP {s['val_mean_average_precision']:.3f} (class-frequency prior "
                 f"{s['val_map_of_class_frequency_prior']:.3f})")
    echo(line)


@features_app.command("check")
@handle_errors
def features_check(
    path: Annotated[Path, typer.Argument(
        help="A resnet18_featuremap.hdf5 (or its scene folder), e.g. SAVN's offline data.", exists=True)],
    floorplan: Annotated[str, typer.Option("--floorplan", "-f", help="The floorplan it belongs to.")],
    horizons: HorizonsOption = "0,30",
    scenes: ScenesOption = None,
    out: OutOption = DEFAULT_OUT,
) -> None:
    """Check that a SAVN-layout feature file has exactly the scene's states, each a 512x7x7 map."""
    from kgtool.scenes.store import load_scene_set  # lazy: CLI start-up
    from kgtool.vision.feature_set import open_savn_features  # lazy: CLI start-up
    from kgtool.vision.features import sim_config  # lazy: torch
    from kgtool.vocab import floorplan_number  # lazy: CLI start-up

    fp = floorplan_number(floorplan)
    scene_set = load_scene_set(_store(out), scenes)
    assert scene_set.artifact is not None  # loaded from the store
    if fp not in scene_set.floorplans():
        raise KgtoolError(f"scene set {scene_set.artifact.ref} has no floorplan {fp}")
    world = scene_set.world(fp, sim_config(parse_horizons(horizons)))
    wf = open_savn_features(path, world)
    sample = wf.numpy([0, len(wf) - 1])
    echo(f"ok: {len(wf)} states of {floorplan_id(fp)}, maps {tuple(sample.shape[1:])}, "
         f"values in [{float(sample.min()):.3g}, {float(sample.max()):.3g}]")
