"""The kgtool command line: thin Typer commands over the stage functions.

Each stage registers its commands from its own module here; no module parses arguments at import time, and
heavy libraries (torch, matplotlib) are imported inside the commands that need them.
"""

from __future__ import annotations

import sys
from typing import Any

import typer

from kgtool import __version__
from kgtool.cli import artifacts, embeddings, evaluate, graph, rewards, runs, scenes, train, vision
from kgtool.cli import pipeline as pipeline_cli
from kgtool.errors import one_line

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


def _click_error(name: str) -> type[Any]:
    """click's ``ClickException`` or ``UsageError``, as typer raises them (its own copy of click in recent
    versions, click itself in older ones): found through the public ``typer.BadParameter``."""
    return next(k for k in typer.BadParameter.__mro__ if k.__name__ == name)


def main() -> None:
    """Console-script entry point: a usage error (an unknown option, a value that does not parse, a missing
    argument) is one line, ``error: <what>``, exit 2, instead of click's usage box."""
    click_exception, usage_error = _click_error("ClickException"), _click_error("UsageError")
    try:
        code = app(standalone_mode=False)
    except click_exception as exc:
        ctx = getattr(exc, "ctx", None)
        hint = f" (see `{ctx.command_path} --help`)" if isinstance(exc, usage_error) and ctx else ""
        typer.echo(f"error: {one_line(exc.format_message())}{hint}", err=True)
        sys.exit(exc.exit_code)
    except typer.Abort:  # end of input at a prompt
        typer.echo("error: aborted", err=True)
        sys.exit(1)
    sys.exit(code if isinstance(code, int) else 0)
