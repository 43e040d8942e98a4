"""The declaration of a training option: one dataclass field of TrainConfig with an :class:`Option` beside it.

A field declared with :func:`option` is a ``kgtool train`` option. Its :class:`Option` says everything the
rest of kgtool needs, so that adding an option is one field (docs/add-an-option.md):

* its flag, its help line and how the command line gives it (a value, a comma-separated list, a switch);
* its check of a value, where the type alone does not say what is valid;
* whether ``--resume`` may change it (:func:`resume_changeable`), else it defines the run and is refused;
* for an option added after runs were first recorded, the value that behaves as before it existed
  (:func:`added_fields`): a run's parameters leave the option out at that value, so the fingerprints of
  earlier runs stay the same and they resume;
* whether the model's factory receives it (:func:`model_options`);
* its row of the option table in docs/train.md (:func:`options_table`; a test compares the two).

The ``train`` command's options are generated from these (kgtool.cli.train), and so is the pipeline's
mapping of its budgets onto them (kgtool.pipeline).
"""

from __future__ import annotations

import dataclasses
from dataclasses import MISSING, dataclass
from typing import Any, Callable, Iterator

from kgtool.vocab import parse_name_list

KINDS = ("value", "list", "on", "off", "toggle")
"""How the command line gives an option: ``--flag VALUE``; ``--flag A,B`` (a tuple); ``--flag`` setting True;
``--no-thing`` setting False; ``--thing/--no-thing``."""
NOT_ADDED = object()


@dataclass(frozen=True)
class Option:
    """What makes a TrainConfig field a ``kgtool train`` option (see the module's note)."""

    help: str
    """The command-line help; ``{default}`` is replaced by the field's default."""
    doc: str
    """The meaning column of docs/train.md's option table (the resume rule and the value of earlier runs are
    added to it from ``resume`` and ``before``)."""
    flag: str = ""
    """The flag; "" is ``--`` + the field name with dashes."""
    kind: str = "value"
    """One of :data:`KINDS`."""
    metavar: str = ""
    """The value's name in the docs' table (``--episodes N``)."""
    doc_default: str = ""
    """The default column of the table; "" is the field's default in backticks."""
    resume: bool = False
    """Whether ``--resume`` may change it."""
    before: Any = NOT_ADDED
    """For an option added after runs were first recorded: the value that behaves as before it existed."""
    check: Callable[[Any], Any] | None = None
    """Validates a value: returns it (normalised) or raises one KgtoolError line naming the flag; run by
    TrainConfig on every value (:func:`run_checks`)."""
    model_input: bool = False
    """The model's factory receives it as a keyword (kgtool.agents.registry), left out where it is None or
    its ``before`` value, so that the checkpoints of earlier runs keep their inputs."""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"option kind must be one of {KINDS}, not {self.kind!r}")


def option(default: Any = MISSING, *, default_factory: Any = MISSING, **spec: Any) -> Any:
    """A dataclass field that is a ``kgtool train`` option; ``spec`` are :class:`Option`'s fields."""
    meta = {"option": Option(**spec)}
    if default_factory is not MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def options(cls: type) -> Iterator[tuple[dataclasses.Field, Option]]:
    """(field, Option) of every option of the dataclass ``cls``, in declaration order."""
    for f in dataclasses.fields(cls):
        spec = f.metadata.get("option")
        if spec is not None:
            yield f, spec


def flag_of(f: dataclasses.Field, spec: Option) -> str:
    """The option's flag (for a ``toggle``, its positive half)."""
    return spec.flag or "--" + f.name.replace("_", "-")


def param_name(f: dataclasses.Field, spec: Option) -> str:
    """The Python name of the option's parameter in the generated command (its flag with underscores)."""
    return flag_of(f, spec).lstrip("-").replace("-", "_")


def run_checks(cfg: Any) -> None:
    """Every declared ``check`` of the frozen dataclass ``cfg``, its value replaced by the check's result."""
    for f, spec in options(type(cfg)):
        if spec.check is not None:
            object.__setattr__(cfg, f.name, spec.check(getattr(cfg, f.name)))


def resume_changeable(cls: type) -> frozenset[str]:
    """The fields ``--resume`` may change."""
    return frozenset(f.name for f, spec in options(cls) if spec.resume)


def added_fields(cls: type) -> dict[str, Any]:
    """Fields added after runs were first recorded, with the value that behaves as before they existed."""
    return {f.name: spec.before for f, spec in options(cls) if spec.before is not NOT_ADDED}


def model_options(cfg: Any) -> dict[str, Any]:
    """The options of the config ``cfg`` that its model's factory receives (``model_input``), each left out
    where it is None or the value of runs from before it."""
    out = {}
    for f, spec in options(type(cfg)):
        value = getattr(cfg, f.name)
        if spec.model_input and value is not None and (spec.before is NOT_ADDED or value != spec.before):
            out[f.name] = value
    return out


def flags(cls: type) -> dict[str, str]:
    """Field name -> flag, for every option."""
    return {f.name: flag_of(f, spec) for f, spec in options(cls)}


def default_of(f: dataclasses.Field) -> Any:
    """The field's default (None where it is computed: a default factory)."""
    return None if f.default is MISSING else f.default


def given_fields(cls: type, values: dict[str, Any]) -> dict[str, Any]:
    """The fields the command line gave, from the generated command's parameters ``values`` (by
    :func:`param_name`): a list split at commas, a switch given set, a value given as it is; not given: left out."""
    out: dict[str, Any] = {}
    for f, spec in options(cls):
        value = values.get(param_name(f, spec))
        if spec.kind == "list":
            if value is not None:
                out[f.name] = parse_name_list(str(value))
        elif spec.kind == "on":
            if value:
                out[f.name] = True
        elif spec.kind == "off":
            if value:
                out[f.name] = False
        elif value is not None:
            out[f.name] = value
    return out


def help_text(f: dataclasses.Field, spec: Option) -> str:
    """The option's help with its default filled in."""
    default = default_of(f)
    shown = f"{default:g}" if isinstance(default, float) else str(default)
    return spec.help.replace("{default}", shown)


def _doc_default(f: dataclasses.Field, spec: Option) -> str:
    if spec.doc_default:
        return spec.doc_default
    default = default_of(f)
    if spec.kind in ("on", "off"):
        return "off"
    if spec.kind == "toggle":
        return "on" if default else "off"
    if default is None or default == ():
        return "none"
    return f"`{','.join(default) if isinstance(default, tuple) else default}`"


def options_table(cls: type) -> list[str]:
    """docs/train.md's table of the training options: flag, default, meaning, with the resume rule and the
    value of runs from before the option."""
    lines = ["| option | default | meaning |", "|---|---|---|"]
    for f, spec in options(cls):
        flag = flag_of(f, spec)
        value = f" {spec.metavar}" if spec.metavar else ""
        shown = f"`{flag}/--no-{flag[2:]}`" if spec.kind == "toggle" else f"`{flag}{value}`"
        rule = "may change on `--resume`" if spec.resume else "defines the run (refused with `--resume`)"
        meaning = f"{spec.doc}. {rule[0].upper()}{rule[1:]}"
        if spec.before is not NOT_ADDED:
            before = spec.before
            text = str(before).lower() if isinstance(before, bool) else str(before)
            text = "none" if before in (None, ()) else text
            meaning += f"; runs recorded before it read as `{text}`, their fingerprints unchanged"
        lines.append(f"| {shown} | {_doc_default(f, spec)} | {meaning.replace('|', chr(92) + '|')} |")
    return lines
