"""The kgtool command line: thin Typer commands over the stage functions.

Each stage registers its commands from its own module here; no module parses arguments at import time, and
heavy libraries (torch, matplotlib) are imported inside the commands that need them.
"""

from __future__ import annotations

import typer

from kgtool import __version__
from kgtool.cli import artifacts, embeddings, evaluate, graph, rewards, runs, scenes, train, vision
from kgtool.cli import pipeline as pipeline_cli

app = typer.Typer(
    name="kgtool",
    help="Knowledge graphs, partial-reward matrices and A3C object-goal navigation agents (MJOLNIR rebuilt).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"kgtool {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version_callback, is_eager=True,
                                 help="Print the version and exit."),
) -> None:
    """kgtool: build-graph -> export-glove -> scenes -> build-m -> train -> eval (or `kgtool pipeline`)."""


for module in (artifacts, graph, embeddings, scenes, rewards, train, runs, evaluate, pipeline_cli, vision):
    module.register(app)  # the order of `kgtool --help`; vision after scenes (it adds `scenes render`)


def main() -> None:
    """Console-script entry point."""
    app()
