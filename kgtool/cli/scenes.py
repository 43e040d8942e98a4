"""CLI commands of the scenes stage (registered by `register`): `kgtool scenes generate|import|export|stats|show`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from kgtool.cli.common import (
    DEFAULT_OUT,
    ForceOption,
    OutOption,
    echo,
    echo_reused,
    handle_errors,
    parse_horizons,
)
from kgtool.scenes.config import FORMATS, GenerateConfig, ImportConfig

scenes_app = typer.Typer(help="Scenes: the built-in floorplans, importers, SAVN export, statistics, maps.",
                         no_args_is_help=True)


def _progress(total: int, label: str):
    """The progress bar of the scene commands (on a terminal only); yields an ``advance(n)`` callable."""
    import sys  # lazy: CLI start-up

    from kgtool.console import progress_bar  # lazy: CLI start-up

    return progress_bar(sys.stderr.isatty(), label, total)


def _store(out: Path):
    from kgtool.artifacts import ArtifactStore  # lazy: CLI start-up

    return ArtifactStore(out)


def _report(result, what: str) -> None:
    a = result.artifact
    if result.reused:
        echo_reused(a.ref)
    else:
        echo(f"wrote {a.ref}: {result.n_scenes} floorplans ({what}) -> {a.path}")
    for room, s in (result.stats or {}).items():
        rc, tp = s.get("reachable_cells", {}), s.get("types_per_scene", {})
        if rc.get("n"):
            echo(f"  {room:12s} {s.get('floorplans', 0):3d} floorplans, reachable cells median {rc['median']:.0f} "
                 f"({rc['min']:.0f}-{rc['max']:.0f}), object types median {tp['median']:.0f}")
    if getattr(result, "unmapped", None):
        items = ", ".join(f"{t} ({n})" for t, n in sorted(result.unmapped.items()))
        echo(f"  not mapped to the vocabulary (dropped): {items}")
    for w in getattr(result, "warnings", []) or []:
        echo(f"  warning: {w}")


@scenes_app.command("generate")
@handle_errors
def generate_cmd(
    seed: Annotated[int, typer.Option(
        help="Seed of the generator (each floorplan draws from (seed, floorplan)).")] = GenerateConfig.seed,
    precompute: Annotated[bool, typer.Option(
        "--precompute/--no-precompute",
        help="Store the simulator arrays (states, visibility) in the artifact.")] = GenerateConfig.precompute,
    floorplans: Annotated[Optional[str], typer.Option(
        help="Only these floorplans, e.g. '1-5,201' (default: all 120); the set is then named builtin-subset.")] = None,
    out: OutOption = DEFAULT_OUT,
    force: ForceOption = False,
) -> None:
    """Generate the built-in 120 iTHOR-style floorplans (scenes/builtin)."""
    from kgtool.scenes.store import generate_builtin, parse_floorplan_list  # lazy: CLI start-up

    cfg = GenerateConfig(seed=seed, floorplans=parse_floorplan_list(floorplans) if floorplans else (),
                         precompute=precompute)
    with _progress(len(cfg.floorplans) or 120, "generating floorplans") as advance:
        result = generate_builtin(_store(out), cfg, force=force, progress=advance)
    _report(result, f"built-in, seed {seed}")


@scenes_app.command("import")
@handle_errors
def import_cmd(
    path: Annotated[Path, typer.Argument(help="The source: ALFRED folder, metadata JSON file or SAVN offline folder.")],
    from_: Annotated[str, typer.Option("--from", help=f"Source format: {', '.join(FORMATS)}.")],
    name: Annotated[Optional[str], typer.Option(help="Artifact name (default: the format).")] = ImportConfig.name,
    floorplans: Annotated[Optional[str], typer.Option(help="Only these floorplans, e.g. '1-5,201'.")] = None,
    floorplan: Annotated[Optional[int], typer.Option(
        help="thor-metadata: the floorplan of a single-scene dump.")] = ImportConfig.floorplan,
    layouts: Annotated[Optional[Path], typer.Option(
        help="thor-metadata: an ALFRED layouts folder giving the reachable grids.", exists=True,
        file_okay=False)] = None,
    type_map: Annotated[Optional[Path], typer.Option(
        help="JSON {SourceType: VocabType or null} overriding the type-name table.", exists=True,
        dir_okay=False)] = None,
    sizes: Annotated[Optional[Path], typer.Option(
        help="JSON {Type: \\[x, y, z]} overriding the default object sizes.", exists=True, dir_okay=False)] = None,
    precompute: Annotated[bool, typer.Option(
        "--precompute/--no-precompute", help="Store the simulator arrays in the artifact.")] = ImportConfig.precompute,
    out: OutOption = DEFAULT_OUT,
    force: ForceOption = False,
) -> None:
    """Import real scenes (ALFRED, AI2-THOR metadata dumps, SAVN/MJOLNIR offline data) as scenes/<name>."""
    from kgtool.scenes.store import import_scenes, parse_floorplan_list  # lazy: CLI start-up

    plans = parse_floorplan_list(floorplans) if floorplans else ()
    cfg = ImportConfig(format=from_, name=name, floorplans=plans, floorplan=floorplan, precompute=precompute)
    with _progress(len(plans) or 120, f"importing {from_}") as advance:
        result = import_scenes(_store(out), cfg, path, type_map=type_map, sizes=sizes, layouts=layouts,
                               force=force, progress=advance)
    _report(result, f"imported from {from_} {path}")


def _rendered_frames():
    """The double's frames drawn by kgtool's renderer (one renderer per world, with the world's camera)."""
    renderers: dict[int, Any] = {}  # kgtool.vision.render.Renderer, imported when a frame is drawn

    def frame(world, state: int):
        from kgtool.vision.render import Renderer  # lazy: CLI start-up

        r = renderers.get(id(world))
        if r is None:
            r = renderers[id(world)] = Renderer.for_world(world, world.config.image_size)
        return r.render(r.pose_of_state(world, state))

    return frame


def _scrape_source(store: Any, double: str | None, platform: str, x_display: str | None, frames: bool) -> Any:
    """What scrape records from: the simulator double over a scenes artifact (rendering frames when they are
    written or encoded), else a live AI2-THOR."""
    from kgtool.thor.controller import AI2ThorSource, DoubleSource  # lazy: CLI start-up

    if double is not None:
        from kgtool.scenes.store import load_scene_set  # lazy: CLI start-up

        return DoubleSource(load_scene_set(store, double), frame_fn=_rendered_frames() if frames else None)
    return AI2ThorSource(platform, x_display)


@scenes_app.command("scrape")
@handle_errors
def scrape_cmd(
    floorplans: Annotated[str, typer.Option(
        help="Floorplans to record, e.g. '1-30,201-230,301-330,401-430' (all of iTHOR's rooms) or '21-30'.")],
    name: Annotated[str, typer.Option(help="Name of the two artifacts, savn/<name> and scenes/<name>.")] = "thor",
    grid_size: Annotated[float, typer.Option(help="AI2-THOR gridSize, metres between positions.")] = 0.25,
    fov: Annotated[float, typer.Option(help="Field of view, degrees (MJOLNIR: 100; AI2-THOR's default: 90).")] = 100.0,
    visibility_distance: Annotated[float, typer.Option(
        help="AI2-THOR visibilityDistance, metres (the paper's 1.5).")] = 1.5,
    rotation_step: Annotated[int, typer.Option(help="Degrees between recorded headings: 45 (MJOLNIR) or 90.")] = 45,
    horizons: Annotated[str, typer.Option(help="Camera pitches recorded, degrees, positive looks down.")] = "0,30",
    image_size: Annotated[int, typer.Option(help="Square frame side in pixels (boxes are given in it).")] = 300,
    state_metadata: Annotated[bool, typer.Option(
        "--state-metadata/--no-state-metadata",
        help="Write SAVN's raw per-state event.metadata (state_metadata.json, tens of kB per state).")] = True,
    images: Annotated[bool, typer.Option(
        "--images/--no-images", help="Write images.hdf5, one frame per state.")] = False,
    resnet_weights: Annotated[Optional[Path], typer.Option(
        help="A torchvision-format ResNet-18 checkpoint (ImageNet: resnet18-f37072fd.pth): encode every frame into "
             "resnet18_featuremap.hdf5, the maps the released SAVN / MJOLNIR-r checkpoints read.",
        exists=True, dir_okay=False)] = None,
    input_size: Annotated[int, typer.Option(
        help="With --resnet-weights: encoder input side (frames are resized; 224 gives a native 7x7 map).")] = 224,
    platform: Annotated[str, typer.Option(
        help="x11 (an X server: $DISPLAY or --x-display) or cloud (AI2-THOR's headless CloudRendering).")] = "x11",
    x_display: Annotated[Optional[str], typer.Option(help="X display for --platform x11, e.g. ':0'.")] = None,
    double: Annotated[Optional[str], typer.Option(
        help="Drive kgtool's simulator double over this scenes artifact instead of AI2-THOR (dry runs, "
             "tests).")] = None,
    type_map: Annotated[Optional[Path], typer.Option(
        help="JSON {SourceType: VocabType or null} overriding the type-name table.", exists=True,
        dir_okay=False)] = None,
    precompute: Annotated[bool, typer.Option("--precompute/--no-precompute",
                                             help="Store the simulator arrays in the scenes artifact.")] = True,
    out: OutOption = DEFAULT_OUT,
    force: ForceOption = False,
) -> None:
    r"""Record floorplans from a live AI2-THOR controller (pip install 'kgtool\[thor]') as SAVN/MJOLNIR offline
    data (savn/<name>: grid.json, graph.json, visible_object_map.json, objects_bb.json, per-state metadata,
    optionally images.hdf5) and as a kgtool scene set (scenes/<name>) for every other stage.

    Every reachable position x rotation x horizon is visited with TeleportFull (MJOLNIR's defaults below).
    Resumable: after a crash, rerun the same command; it continues at the first unfinished floorplan.
    Headless machines: --platform cloud, or an X server such as Xvfb (docs/scenes.md).

    Examples: on a desktop, MJOLNIR's test floorplans: kgtool scenes scrape --floorplans 21-30,221-230,321-330,421-430.
    Headless with a GPU (Vulkan): kgtool scenes scrape --floorplans 1-30,201-230,301-330,401-430 --platform cloud
    --images. Without a GPU: Xvfb :99 & then kgtool scenes scrape --floorplans 21-30 --x-display :99.
    For the released visual checkpoints add --resnet-weights resnet18-f37072fd.pth (ImageNet ResNet-18 maps).
    A dry run without AI2-THOR: kgtool scenes generate --floorplans 401,402, then
    kgtool scenes scrape --floorplans 401,402 --double builtin-subset.

    Then: kgtool episodes --scenes thor, kgtool train --scenes thor, kgtool eval; or SAVN's / MJOLNIR's own
    code with offline_data_dir = outputs/savn/thor/v1."""
    from kgtool.scenes.store import parse_floorplan_list  # lazy: CLI start-up
    from kgtool.thor.scrape import ScrapeConfig, scrape_scenes  # lazy: CLI start-up

    hs = parse_horizons(horizons)
    cfg = ScrapeConfig(floorplans=parse_floorplan_list(floorplans), name=name, grid_size=grid_size, fov=fov,
                       visibility_distance=visibility_distance, rotation_step=rotation_step, horizons=hs,
                       image_size=image_size, state_metadata=state_metadata, images=images, precompute=precompute,
                       features=resnet_weights is not None, input_size=input_size)
    store = _store(out)
    source = _scrape_source(store, double, platform, x_display, frames=images or resnet_weights is not None)
    with _progress(len(cfg.floorplans), "scraping floorplans") as advance:
        result = scrape_scenes(store, cfg, source, type_map=type_map, force=force, log=echo, progress=advance,
                               resnet_weights=resnet_weights)
    if result.reused:
        echo_reused(result.savn.ref)
    else:
        echo(f"wrote {result.savn.ref}: {len(cfg.floorplans)} floorplans in SAVN offline format -> {result.savn.path}"
             + (f" ({len(result.resumed)} recorded by an earlier, interrupted run)" if result.resumed else ""))
    _report(result.scenes, f"scraped from {'the simulator double' if double else 'AI2-THOR'}")


@scenes_app.command("export")
@handle_errors
def export_cmd(
    format_: Annotated[str, typer.Option(
        "--format", help="Export format: savn (the offline scene folders) or mjolnir "
                         "(the released MJOLNIR's whole data/ and test_val_split/).")] = "savn",
    scenes: Annotated[Optional[str], typer.Option(help="Scenes artifact (default: the latest).")] = None,
    floorplans: Annotated[Optional[str], typer.Option(help="Only these floorplans, e.g. '1-5,201'.")] = None,
    graph: Annotated[Optional[str], typer.Option(
        help="mjolnir: graph artifact (gcn/adjmat.dat, objects.txt; default: the latest).")] = None,
    embeddings: Annotated[Optional[str], typer.Option(
        help="mjolnir: embeddings artifact (thor_glove/glove_thorv1_300.hdf5; the release needs 300-d; default: the "
             "latest).")] = None,
    features: Annotated[Optional[str], typer.Option(
        help="mjolnir: features artifact for resnet18_featuremap.hdf5 (default: the scene set's latest, if "
             "any).")] = None,
    episodes: Annotated[Optional[str], typer.Option(
        help="mjolnir: episode list written as test_val_split/<room>_test.pkl (default: episodes/default).")] = None,
    val_episodes: Annotated[Optional[str], typer.Option(
        "--val-episodes",
        help="mjolnir: episode list written as test_val_split/<room>_val.pkl (default: none).")] = None,
    name: Annotated[Optional[str], typer.Option(help="Name of the export artifact (default: the scene set's).")] = None,
    out: OutOption = DEFAULT_OUT,
    force: ForceOption = False,
) -> None:
    """Export a scene set with its precomputed states in SAVN/MJOLNIR's offline format (artifact savn/<name>),
    or, with --format mjolnir, everything the released MJOLNIR code reads (artifact mjolnir/<name>)."""
    from kgtool.errors import KgtoolError  # lazy: CLI start-up
    from kgtool.scenes.savn import export_savn  # lazy: CLI start-up
    from kgtool.scenes.store import load_scene_set, parse_floorplan_list  # lazy: CLI start-up

    if format_ not in ("savn", "mjolnir"):
        raise KgtoolError(f"unknown export format {format_!r}; use savn or mjolnir")
    if format_ == "savn" and any(v is not None for v in (graph, embeddings, features, episodes, val_episodes)):
        raise KgtoolError("--graph, --embeddings, --features, --episodes and --val-episodes belong to --format mjolnir")
    store = _store(out)
    plans = parse_floorplan_list(floorplans) if floorplans else ()
    if format_ == "mjolnir":
        from kgtool.evaluate.release_export import MjolnirExportConfig, export_mjolnir  # lazy: CLI start-up

        cfg = MjolnirExportConfig(scenes=scenes, floorplans=tuple(plans), graph=graph, embeddings=embeddings,
                                  features=features, episodes=episodes, val_episodes=val_episodes, name=name)
        res = export_mjolnir(store, cfg, force=force)
        a = res.artifact
        if res.reused:
            echo_reused(a.ref)
        else:
            echo(f"wrote {a.ref}: {len(a.manifest.get('params', {}).get('floorplans', []))} floorplans in the released "
                 f"MJOLNIR's layout -> {a.path}")
        for note in res.notes:
            echo(f"  note: {note}")
        echo(f"  in the release's checkout: ln -s {a.path / 'data'} data && rm -rf test_val_split && "
             f"ln -s {a.path / 'test_val_split'} test_val_split")
        return
    ss = load_scene_set(store, scenes)
    with _progress(len(plans) or len(ss.scenes), "exporting") as advance:
        art, reused = export_savn(store, ss, floorplans=plans, name=name, force=force, progress=advance)
    if reused:
        echo_reused(art.ref)
    else:
        echo(f"wrote {art.ref}: {len(art.manifest.get('scenes', {}))} floorplans in SAVN offline format -> {art.path}")
    echo(f"  use it as SAVN/MJOLNIR's offline_data_dir: {art.path}")


@scenes_app.command("stats")
@handle_errors
def stats_cmd(
    scenes: Annotated[Optional[list[str]], typer.Option(
        "--scenes", help="Scene sets to compare (repeat; default: every scenes artifact's latest version).")] = None,
    json_out: Annotated[Optional[Path], typer.Option("--json", help="Also write the statistics as JSON here.",
                                                     dir_okay=False)] = None,
    distances: Annotated[bool, typer.Option("--distances/--no-distances",
                                            help="Include the target-parent distance table.")] = True,
    visibility: Annotated[bool, typer.Option("--visibility/--no-visibility",
                                             help="Include the target visibility (share of states seeing each "
                                                  "target; loads every World).")] = True,
    room: Annotated[Optional[str], typer.Option(
        help="Only this room type (kitchen, living_room, bedroom, bathroom).")] = None,
    out: OutOption = DEFAULT_OUT,
) -> None:
    """Per room type, side by side: reachable cells, object types, presence of targets and parents, the share
    of states from which each target is visible, and the distance between each target and its parents."""
    import json  # lazy: CLI start-up

    from kgtool.errors import KgtoolError  # lazy: CLI start-up
    from kgtool.scenes.stats import format_stats_table, scene_set_stats  # lazy: CLI start-up
    from kgtool.scenes.store import load_scene_set  # lazy: CLI start-up
    from kgtool.vocab import DEFAULT_ROOMS, room_by_name  # lazy: CLI start-up

    rooms = {room_by_name(room).name: room_by_name(room)} if room else DEFAULT_ROOMS
    store = _store(out)
    refs = list(scenes or []) or store.names("scenes")
    if not refs:
        raise KgtoolError(f"no scenes artifact under {out}; run `kgtool scenes generate` or `kgtool scenes import` "
                          "first")
    named = {}
    for ref in refs:
        ss = load_scene_set(store, ref)
        named[ss.artifact.ref if ss.artifact else str(ref)] = scene_set_stats(ss, rooms, visibility=visibility)
    echo(format_stats_table(named, rooms, distances=distances))
    if json_out is not None:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(json.dumps(named, indent=1) + "\n", encoding="utf-8")
        echo(f"wrote {json_out}")


@scenes_app.command("show")
@handle_errors
def show_cmd(
    floorplan: Annotated[str, typer.Argument(help="FloorPlanN (or N).")],
    png: Annotated[Path, typer.Option("--png", help="Where to write the map.", dir_okay=False)],
    pose: Annotated[Optional[str], typer.Option(
        help="An agent state key x|z|rotation|horizon to draw, or 'random'.")] = None,
    scenes: Annotated[Optional[str], typer.Option(help="Scenes artifact (default: the latest).")] = None,
    out: OutOption = DEFAULT_OUT,
) -> None:
    """Draw a top-down map: reachable grid, walls, objects by type; optionally an agent pose and what it sees."""
    from kgtool.errors import KgtoolError  # lazy: CLI start-up
    from kgtool.scenes.mapview import draw_map  # lazy: CLI start-up
    from kgtool.scenes.store import load_scene_set  # lazy: CLI start-up
    from kgtool.sim.world import format_state_key, parse_state_key  # lazy: CLI start-up

    ss = load_scene_set(_store(out), scenes)
    scene = ss.scene(floorplan)
    world, state = None, None
    if pose is not None:
        world = ss.world(scene.floorplan)
        if pose == "random":
            state = world.random_state(0)
        else:
            key = format_state_key(*parse_state_key(pose))
            if key not in world.state_index:
                raise KgtoolError(f"state {pose!r} is not a state of {scene.scene_id} (not reachable, or its "
                                  f"rotation/horizon is not on the lattice)")
            state = world.state_index[key]
    draw_map(scene, png, world, state)
    echo(f"wrote {png}")
    if world is not None and state is not None:
        seen = world.visible(state)
        echo(f"  {world.states[state]}: {len(seen)} visible: " + ", ".join(
            f"{o.type} [{b[0]:.0f},{b[1]:.0f},{b[2]:.0f},{b[3]:.0f}]" for o, b in seen))


def register(app: typer.Typer) -> None:
    """Add this stage's commands to the main app."""
    app.add_typer(scenes_app, name="scenes")
