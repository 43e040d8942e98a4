"""CLI commands of the rewards stage (registered by `register`): `kgtool build-m`."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from kgtool.cli.common import DEFAULT_OUT, ChoicesHelp, ForceOption, OutOption, echo, echo_reused, handle_errors
from kgtool.rewards.config import COUNT_UNITS, DISTANCES, MConfig
from kgtool.vocab import parse_name_list

# the choices of MConfig's fields (mypy reads Enum members only from a literal, hence the ignores: these are
# built from the config's tuples so that the two never differ)
Distance = Enum("Distance", {v: v for v in DISTANCES}, type=str)  # type: ignore[misc]
CountUnit = Enum("CountUnit", {v: v for v in COUNT_UNITS}, type=str)  # type: ignore[misc]
# kgtool.scenes.sources.SCENE_FORMATS (a test keeps the two equal; importing it here would load numpy)
SceneFormat = Enum(  # type: ignore[misc]
    "SceneFormat", {v: v for v in ("auto", "artifact", "alfred", "thor-metadata", "savn")}, type=str)


def parse_floorplans(text: str) -> tuple[int, ...]:
    """``"1-20"``, ``"1,3,5-7"``, ``"FloorPlan3"`` -> floorplan numbers (any number: user rooms too)."""
    from kgtool.vocab import parse_floorplan_list  # lazy: CLI start-up

    return parse_floorplan_list(text, "--floorplans", known_only=False)


def _names(text: str | None) -> tuple[str, ...] | None:
    return parse_name_list(text)


def _matrix_text(m) -> str:
    width = max(len(t) for t in m.targets)
    cols = [max(5, len(p)) for p in m.parents]
    lines = [" " * width + "  " + "  ".join(p.rjust(c) for p, c in zip(m.parents, cols))]
    for t, row in zip(m.targets, m.values):
        cells = ["-".rjust(c) if v == 0 else f"{v:.2f}".rjust(c) for v, c in zip(row, cols)]
        lines.append(t.ljust(width) + "  " + "  ".join(cells))
    return "\n".join(lines)


@handle_errors
def build_m(
    room: Annotated[str, typer.Option(
        "--room", help="kitchen, living-room, bedroom, bathroom, or 'all' (one artifact per room).")] = MConfig.room,
    scenes: Annotated[Optional[str], typer.Option(
        "--scenes", help="Scene source: a scene artifact (e.g. builtin, alfred/v2, a version folder) or a "
                         "path to real data (ALFRED folder, AI2-THOR metadata JSON, SAVN offline folder), "
                         "imported on the fly. Default: the built-in scene set.")] = None,
    scenes_format: Annotated[SceneFormat, typer.Option(
        "--scenes-format", help="How to read --scenes when it is a path (auto detects).")] = SceneFormat("auto"),
    radius: Annotated[float, typer.Option(
        "--radius", help="Near = object centres at most this many metres apart.")] = MConfig.radius,
    distance: Annotated[Distance, typer.Option(
        "--distance", help="3d: between object centres; floor: on the x-z floor plane.")] = Distance(MConfig.distance),
    count: Annotated[CountUnit, typer.Option(
        "--count", help="targets: target instances with an instance of the parent type near (default); "
                        "pairs: target-parent instance pairs.")] = CountUnit(MConfig.count),
    targets: Annotated[Optional[str], typer.Option(
        "--targets", help="Comma-separated target types (rows). Default: the paper's list.")] = None,
    parents: Annotated[Optional[str], typer.Option(
        "--parents", help="Comma-separated parent types (columns). Default: the paper's list.")] = None,
    floorplans: Annotated[Optional[str], typer.Option(
        "--floorplans", help="Floorplans to count over, e.g. 1-20 or 1,3,5-7. Default: the training "
                             "floorplans of the room (the first 20).")] = None,
    split: Annotated[str, typer.Option(
        "--split", help="Split giving the default floorplans: train, val, test, rl-train, all.")] = MConfig.split,
    reference: Annotated[Optional[str], typer.Option(
        "--reference", help="Compare with a reference: a c2p_prob.json-layout file, a labelled CSV, or "
                            "'paper' (the paper's printed tables).")] = None,
    vocab: Annotated[Optional[Path], typer.Option(
        "--vocab", exists=True, dir_okay=False, readable=True,
        help="Vocabulary file (.txt or .json). Default: MJOLNIR's 101 types.")] = None,
    rooms_file: Annotated[Optional[Path], typer.Option(
        "--rooms", exists=True, dir_okay=False, readable=True,
        help="Room definitions (.json / .toml). Default: the paper's four rooms.")] = None,
    out: OutOption = DEFAULT_OUT,
    force: ForceOption = False,
) -> None:
    """Partial reward matrices M = Pr(target | parent) from object positions (paper, Appendix B)."""
    from kgtool.artifacts import ArtifactStore  # lazy: CLI start-up
    from kgtool.rewards.compare import comparison_text  # lazy: CLI start-up
    from kgtool.rewards.stage import build_partial_reward_matrices, plan_rooms  # lazy: CLI start-up
    from kgtool.scenes.sources import load_scene_source  # lazy: CLI start-up
    from kgtool.vocab import load_rooms, load_vocabulary  # lazy: CLI start-up

    vocabulary = load_vocabulary(vocab)
    room_defs = load_rooms(rooms_file)
    cfg = MConfig(room, radius, distance.value, count.value, _names(targets), _names(parents),
                  parse_floorplans(floorplans) if floorplans else None, split)
    # every check that needs no scene first: loading the source may generate or import scenes
    names = plan_rooms(cfg, room, vocab=vocabulary, rooms=room_defs, reference=reference)
    store = ArtifactStore(out)
    source = load_scene_source(store, scenes, scenes_format.value)
    results = build_partial_reward_matrices(
        store, names, cfg, source, reference=reference, force=force, vocab=vocabulary, rooms=room_defs,
        show_progress=True,
    )
    if source.warnings:
        typer.echo(f"warning: the {source.importer} importer reported {len(source.warnings)} note(s), e.g. "
                   f"{source.warnings[0]} (all in the manifest, importer_warnings)", err=True)
    if len(results) > 1:
        echo(f"--room all: one artifact per room ({', '.join(r.artifact.name for r in results)})")
    for res in results:
        a = res.artifact
        if res.reused:
            echo_reused(a.ref)
        else:
            n_fp = len(a.manifest["params"]["floorplans"])
            echo(f"built {a.ref}: {len(res.matrix.targets)} targets x {len(res.matrix.parents)} parents "
                 f"from {source.label}, {n_fp} floorplans -> {a.path}")
        for w in res.warnings:
            typer.echo(f"warning: {w}", err=True)
        echo(_matrix_text(res.matrix))
        if res.comparison is not None:
            echo(comparison_text(res.comparison))
            if not res.reused:
                echo(f"comparison written to {a.path / 'reference.md'} and reference.json")


def register(app: typer.Typer) -> None:
    """Add this stage's commands to the main app."""
    app.command("build-m", cls=ChoicesHelp)(build_m)
