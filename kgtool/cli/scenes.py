"""CLI commands of the scenes stage (registered by `register`): `kgtool scenes generate|import|export|stats|show`."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Iterator, Optional

import typer

from kgtool.cli.common import DEFAULT_OUT, ForceOption, OutOption, echo, handle_errors

scenes_app = typer.Typer(help="Scenes: the built-in floorplans, importers, SAVN export, statistics, maps.",
                         no_args_is_help=True)


@contextmanager
def _progress(total: int, label: str) -> Iterator:
    """A rich progress bar on stderr; yields an ``advance(n)`` callable."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    console = Console(stderr=True)
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=console, transient=True, disable=not console.is_terminal) as bar:
        task = bar.add_task(label, total=total)
        yield lambda n=1: bar.advance(task, n)


def _store(out: Path):
    from kgtool.artifacts import ArtifactStore

    return ArtifactStore(out)


def _report(result, what: str) -> None:
    a = result.artifact
    if result.reused:
        echo(f"reusing {a.ref} (inputs and parameters unchanged; --force rebuilds)")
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
    seed: Annotated[int, typer.Option(help="Seed of the generator (each floorplan draws from (seed, floorplan)).")] = 0,
    precompute: Annotated[bool, typer.Option("--precompute/--no-precompute",
                                             help="Store the simulator arrays (states, visibility) in the artifact.")] = True,
    floorplans: Annotated[Optional[str], typer.Option(
        help="Only these floorplans, e.g. '1-5,201' (default: all 120); the set is then named builtin-subset.")] = None,
    out: OutOption = DEFAULT_OUT,
    force: ForceOption = False,
) -> None:
    """Generate the built-in 120 iTHOR-style floorplans (scenes/builtin)."""
    from kgtool.scenes.store import generate_builtin, parse_floorplan_list

    plans = parse_floorplan_list(floorplans) if floorplans else ()
    with _progress(len(plans) or 120, "generating floorplans") as advance:
        result = generate_builtin(_store(out), seed=seed, force=force, precompute=precompute, progress=advance,
                                  name="builtin-subset" if plans else "builtin", floorplans=plans)
    _report(result, f"built-in, seed {seed}")


def register(app: typer.Typer) -> None:
    """Add this stage's commands to the main app."""
    app.add_typer(scenes_app, name="scenes")
