"""Shared plumbing of the CLI: one-line errors, exit codes, the output-root option, help that reads right.

Every command is a module-level function wrapped in ``handle_errors``; each ``kgtool.cli.<stage>`` module adds
its commands in ``register(app)``. Option help may name choices known only to the stages (``{models}``,
``{rooms}``, ``{stops}``, ``{budgets}``, ``{reports}``): a command registered with ``cls=ChoicesHelp`` fills
them in when its help is shown, so ``kgtool --help`` does not import torch to list the models.
"""

from __future__ import annotations

import functools
import os
import sys
import traceback
from pathlib import Path
from typing import Annotated, Any, Callable, TypeVar

import typer
import typer.core

from kgtool.console import reusing_message
from kgtool.errors import KgtoolError, one_line

F = TypeVar("F", bound=Callable)

OutOption = Annotated[
    Path, typer.Option("--out", help="Root folder of the artifact store.", envvar="KGTOOL_OUT")
]
ForceOption = Annotated[bool, typer.Option("--force", help="Rebuild even when an identical version exists.")]
DEFAULT_OUT = Path("outputs")


def parse_horizons(text: str) -> tuple[int, ...]:
    """``--horizons "0,30"`` -> (0, 30), camera pitches in degrees; one error line for anything else."""
    try:
        values = tuple(int(h) for h in text.split(",") if h.strip())
    except ValueError:
        raise KgtoolError(f"--horizons {text!r}: expected integers like 0,30") from None
    if not values:
        raise KgtoolError("--horizons: give at least one camera pitch")
    return values


def parse_floorplan_options(values: list[str] | None, label: str = "--floorplan") -> tuple[int, ...]:
    """A repeatable floorplan option, each value a list like ``1-5,FloorPlan21`` -> the numbers, in order,
    without repeats (``kgtool.vocab.parse_floorplan_list``); () when the option is not given."""
    from kgtool.vocab import parse_floorplan_list  # lazy: CLI start-up

    if not values:
        return ()
    return parse_floorplan_list(",".join(values), label, known_only=False)


def fail(message: str, code: int = 2) -> None:
    """Print ``error: message`` on stderr and exit with ``code``."""
    typer.echo(f"error: {one_line(message)}", err=True)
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
        except Exception as exc:  # last line of defence against tracebacks
            if os.environ.get("KGTOOL_DEBUG"):
                traceback.print_exc(file=sys.stderr)
            fail(f"internal error: {type(exc).__name__}: {exc} (set KGTOOL_DEBUG=1 for the traceback)", 1)

    return wrapper  # type: ignore[return-value]


def echo(message: str = "") -> None:
    typer.echo(message)


def echo_reused(ref: str, redo: str = "rebuilds") -> None:
    """``reusing <ref> (inputs and parameters unchanged; --force rebuilds)``."""
    echo(reusing_message(ref, redo))


def _model_names() -> str:
    from kgtool.agents.registry import model_names  # lazy: torch, only when a help page lists the models

    return ", ".join(model_names())


def _room_names() -> str:
    from kgtool.vocab import DEFAULT_ROOMS  # lazy: CLI start-up

    return ", ".join(DEFAULT_ROOMS)


def _stop_rules() -> str:
    from kgtool.evaluate.config import STOP_RULES  # lazy: CLI start-up

    return ", ".join(STOP_RULES)


def _budget_names() -> str:
    from kgtool.pipeline import BUDGETS  # lazy: CLI start-up

    return ", ".join(BUDGETS)


def _report_formats() -> str:
    from kgtool.evaluate.config import REPORT_FORMATS  # lazy: CLI start-up

    return ", ".join(REPORT_FORMATS)


HELP_CHOICES: dict[str, Callable[[], str]] = {
    "{models}": _model_names, "{rooms}": _room_names, "{stops}": _stop_rules, "{budgets}": _budget_names,
    "{reports}": _report_formats,
}


class ChoicesHelp(typer.core.TyperCommand):
    """A command whose option help names choices (``HELP_CHOICES``) filled in when the help is shown."""

    def format_help(self, ctx, formatter) -> None:  # type: ignore[no-untyped-def]
        param: Any  # typer's options and arguments carry help; click's Parameter does not declare it
        for param in self.params:
            text = getattr(param, "help", None)
            if text and "{" in text:
                for key, names in HELP_CHOICES.items():
                    if key in text:
                        text = text.replace(key, names())
                param.help = text
        super().format_help(ctx, formatter)


def _flags_take_no_value() -> None:
    """Show flags as ``--force``, not ``--force <bool>``: newer Typer versions print a type for every option."""
    original = getattr(typer.core.TyperOption, "display_type_rich", None)
    if original is None or getattr(original, "_kgtool_flags", False):
        return

    def display_type_rich(self, ctx):  # type: ignore[no-untyped-def]
        return None if self.is_flag else original(self, ctx)

    display_type_rich._kgtool_flags = True  # type: ignore[attr-defined]
    typer.core.TyperOption.display_type_rich = display_type_rich  # type: ignore[method-assign]


_flags_take_no_value()
