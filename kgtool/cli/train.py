"""CLI commands of the train stage (registered by `register`).

Every TrainConfig field declared as an option (kgtool.train.options) becomes an option of ``kgtool train``:
its flag, help and kind come from the declaration, so a new training option needs no line here. The options
below are the stage's own (artifacts to read, resume, the backend, the display).
"""

from __future__ import annotations

import inspect
import typing
from typing import Annotated, Any, Optional

import typer

from kgtool.cli.common import DEFAULT_OUT, ChoicesHelp, ForceOption, OutOption, echo, handle_errors
from kgtool.train.config import TrainConfig, preset_config
from kgtool.train.options import flag_of, given_fields, help_text, options, param_name


def _stage_options(
    features: Annotated[Optional[str], typer.Option(
        "--features", help="Visual models: the features artifact to read (default: the latest of the scene "
                           "set).")] = None,
    resume: Annotated[Optional[str], typer.Option("--resume", help="Continue a run: NAME (its unfinished "
                                                  "folder, else its latest version) or NAME/vN; only budgets, "
                                                  "workers, --lr, checkpoint and validation options may be "
                                                  "given with it.")] = None,
    backend: Annotated[str, typer.Option("--backend", help="local (worker processes on this machine) or ray "
                                         "(a Ray cluster; pip install 'kgtool\\[ray]', docs/ray.md).")] = "local",
    address: Annotated[Optional[str], typer.Option("--address", help="--backend ray: auto or HOST:PORT of a "
                                                   "running cluster (default: a private local instance).")] = None,
    max_staleness: Annotated[Optional[int], typer.Option("--max-staleness", help="--backend ray: drop gradients "
                                                         "computed on weights more than K versions old "
                                                         "(default 2 x workers).")] = None,
    preset: Annotated[Optional[str], typer.Option("--preset", help="Settings to start from: kgtool (the "
                                                  "defaults, chosen for CPU-hour budgets) or paper (the paper's "
                                                  "hyper-parameters and the release's forward pass); options "
                                                  "given beside it win.")] = None,
    finish: Annotated[bool, typer.Option("--finish", help="With --resume NAME of an unfinished (interrupted) "
                                         "run: train nothing, make it the version runs/NAME/vN as it is.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="No live progress display.")] = False,
    out: OutOption = DEFAULT_OUT,
    force: ForceOption = False,
) -> None:
    """The train stage's own options (the template of :func:`train_cmd`'s signature)."""


def _value_type(name: str) -> Any:
    """The command-line type of a TrainConfig field: its type without None; a list option's is str."""
    hint = typing.get_type_hints(TrainConfig)[name]
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    base = args[0] if args else hint
    return str if typing.get_origin(base) is tuple or base is tuple else base


def option_parameters() -> list[inspect.Parameter]:
    """The ``kgtool train`` parameters generated from TrainConfig's option declarations, in their order."""
    params = []
    for f, spec in options(TrainConfig):
        flag, text = flag_of(f, spec), help_text(f, spec)
        if spec.kind in ("on", "off"):
            annotation, default = Annotated[bool, typer.Option(flag, help=text)], False
        elif spec.kind == "toggle":
            annotation, default = Annotated[Optional[bool], typer.Option(f"{flag}/--no-{flag[2:]}", help=text)], None
        else:
            annotation, default = Annotated[Optional[_value_type(f.name)], typer.Option(flag, help=text)], None
        params.append(inspect.Parameter(param_name(f, spec), inspect.Parameter.KEYWORD_ONLY, default=default,
                                        annotation=annotation))
    return params


def train_cmd(**values):  # the signature is generated: see below and option_parameters
    """Train an A3C agent (MJOLNIR-o by default) on the scene set; writes outputs/runs/<name>/vN."""
    from kgtool.artifacts import ArtifactStore  # lazy: CLI start-up
    from kgtool.errors import KgtoolError  # lazy: CLI start-up
    from kgtool.train.ray_connect import backend_options  # lazy: CLI start-up
    from kgtool.train.runs import train  # lazy: CLI start-up

    features, resume, backend, address = (values[k] for k in ("features", "resume", "backend", "address"))
    preset, finish, quiet, out, force = (values[k] for k in ("preset", "finish", "quiet", "out", "force"))
    ray_options = backend_options(backend, address, values["max_staleness"])
    given = given_fields(TrainConfig, values)
    store = ArtifactStore(out)
    if resume is not None:  # every option given is applied or refused (train.config.RESUME_CHANGEABLE)
        if preset is not None:
            raise KgtoolError(f"{resume}: --preset cannot be given with --resume (a resumed run keeps its own)")
        overrides = dict(given)
        result = train(store, TrainConfig(), resume=resume, force=force, progress=not quiet,
                       overrides=overrides, log=echo, backend=backend, ray_options=ray_options,
                       features=features, finish=finish)
    else:
        if finish:
            raise KgtoolError("--finish needs --resume NAME of an unfinished run")
        cfg = preset_config(preset or "kgtool", **given)
        result = train(store, cfg, force=force, progress=not quiet, log=echo, backend=backend,
                       ray_options=ray_options, features=features)
    if result.reused:
        return
    for m in result.messages:
        echo(m)
    if result.best:
        echo(f"best checkpoint (validation floorplans): {result.best['checkpoint']}  "
             f"SR {100 * result.best['sr']:.1f}%  SPL {100 * result.best['spl']:.1f}%")
    if result.artifact is None:  # interrupted: nothing became a version
        name = result.run_dir.parent.name
        echo(f"interrupted; continue with: kgtool train --resume {name} (or keep it as a version as it is: "
             f"kgtool train --resume {name} --finish)")
        raise typer.Exit(130)
    echo(f"wrote {result.artifact.path}")


train_cmd.__signature__ = inspect.Signature(  # type: ignore[attr-defined]
    option_parameters() + [p.replace(kind=inspect.Parameter.KEYWORD_ONLY)
                           for p in inspect.signature(_stage_options, eval_str=True).parameters.values()])
train_cmd = handle_errors(train_cmd)


def register(app: typer.Typer) -> None:
    """Add this stage's commands to the main app."""
    app.command("train", cls=ChoicesHelp)(train_cmd)
