"""CLI commands on training runs (registered by `register`): `kgtool runs import`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from kgtool.cli.common import DEFAULT_OUT, ForceOption, OutOption, echo, echo_reused, handle_errors

runs_app = typer.Typer(help="Training runs from elsewhere: the released MJOLNIR and SAVN checkpoints.",
                       no_args_is_help=True)


@runs_app.command("import")
@handle_errors
def import_cmd(
    checkpoint: Annotated[Path, typer.Argument(
        help="The released file, e.g. pretrained_models/mjolnir_o_pretrain.dat.")],
    format_: Annotated[str, typer.Option(
        "--format", help="mjolnir-o, mjolnir-r, savn (SAVN, adapting at test time) or nonadaptive-a3c "
                         "(SAVN's nonadaptivea3c_pretrained.dat).")],
    glove: Annotated[Optional[Path], typer.Option(
        help="Per-type word vectors: the release's thor_glove/glove_map300d.hdf5 or 'Type v1 ... v300' text. "
             "Required for the SAVN formats; for MJOLNIR it is checked against the checkpoint's own table.",
             dir_okay=False)] = None,
    objects: Annotated[Optional[Path], typer.Option(
        help="Node order, one type per line (the release's data/gcn/objects.txt; default: kgtool's vocabulary, "
             "which is MJOLNIR's 101 types in its order).", dir_okay=False)] = None,
    graph: Annotated[Optional[Path], typer.Option(
        help="The release's adjacency (data/gcn/adjmat.dat or .npy), recorded and compared with the checkpoint's A.",
        dir_okay=False)] = None,
    name: Annotated[Optional[str], typer.Option(help="Run name (default: the format).")] = None,
    episodes: Annotated[int, typer.Option(help="Training episodes behind the checkpoint, when known.")] = 0,
    inner_lr: Annotated[Optional[float], typer.Option(
        help="savn: the test-time SGD step size on the learned loss (default: the release's 1e-4).")] = None,
    gradient_limit: Annotated[Optional[int], typer.Option(
        help="savn: inner steps per episode, one every k = 6 actions (default: the release's 4; 0: never "
             "adapt).")] = None,
    box_rule: Annotated[Optional[str], typer.Option(
        help="mjolnir-o/-r: several visible instances of a type as the release sums them up ('release': mean of "
             "the box centres, area of the enclosing box; the default) or as kgtool's models do ('largest').")] = None,
    out: OutOption = DEFAULT_OUT,
    force: ForceOption = False,
) -> None:
    """Import a released MJOLNIR-o / MJOLNIR-r / SAVN checkpoint as runs/<name>, evaluated with
    `kgtool eval --run <name>` through the release's forward pass (read with weights_only: no code runs).
    An imported SAVN runs its learned loss and test-time SGD steps as the release's evaluation does."""
    from kgtool.artifacts import ArtifactStore  # lazy: CLI start-up
    from kgtool.train.release_import import ImportConfig, import_release  # lazy: CLI start-up

    cfg = ImportConfig(format=format_, name=name, episodes=episodes, inner_lr=inner_lr, gradient_limit=gradient_limit,
                       box_rule=box_rule)
    res = import_release(ArtifactStore(out), cfg, checkpoint, glove=glove, objects=objects, graph=graph, force=force)
    if res.reused:
        echo_reused(res.artifact.ref)
    else:
        echo(f"wrote {res.artifact.ref}: {format_} checkpoint {checkpoint} as model {res.model_name} -> "
             f"{res.artifact.path}")
    for note in res.notes:
        echo(f"  note: {note}")
    echo(f"  evaluate it: kgtool eval --run {res.artifact.name}")


def register(app: typer.Typer) -> None:
    """Add this stage's commands to the main app."""
    app.add_typer(runs_app, name="runs")
