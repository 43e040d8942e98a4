"""Shared plumbing of the CLI: one-line errors, exit codes, the output-root option."""

from __future__ import annotations

import functools
import os
import sys
import traceback
from pathlib import Path
from typing import Annotated, Callable, TypeVar

import typer

from kgtool.errors import KgtoolError

F = TypeVar("F", bound=Callable)

OutOption = Annotated[
    Path, typer.Option("--out", help="Root folder of the artifact store.", envvar="KGTOOL_OUT")
]
ForceOption = Annotated[bool, typer.Option("--force", help="Rebuild even when an identical version exists.")]
DEFAULT_OUT = Path("outputs")


def fail(message: str, code: int = 2) -> None:
    """Print ``error: message`` on stderr and exit with ``code``."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def handle_errors(func: F) -> F:
    """Turn a stage's KgtoolError into one line on stderr and exit 2; Ctrl-C into exit 130.

    Any other exception is a bug in kgtool: one line too, with the traceback only when KGTOOL_DEBUG=1.
    """

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except KgtoolError as exc:
            fail(str(exc), exc.exit_code)
        except KeyboardInterrupt:
            fail("interrupted; no partial artifact was kept", 130)
        except typer.Exit:
            raise
        except Exception as exc:  # noqa: BLE001 - last line of defence against tracebacks
            if os.environ.get("KGTOOL_DEBUG"):
                traceback.print_exc(file=sys.stderr)
            fail(f"internal error: {type(exc).__name__}: {exc} (set KGTOOL_DEBUG=1 for the traceback)", 1)

    return wrapper  # type: ignore[return-value]


def echo(message: str = "") -> None:
    typer.echo(message)
