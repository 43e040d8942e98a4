"""Training options declared once (kgtool.train.options): what a declaration gives the CLI, resume, the runs
recorded before it, the model's inputs and the docs' table."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from typer.testing import CliRunner

from kgtool.cli import app
from kgtool.train.config import ADDED_FIELDS, TrainConfig
from kgtool.train.options import (
    added_fields,
    flags,
    given_fields,
    model_options,
    option,
    options_table,
    resume_changeable,
)

REPO = Path(__file__).resolve().parents[2]
runner = CliRunner()


@dataclass(frozen=True)
class Toy:
    steps: int = option(10, help="Steps (default {default}).", doc="steps per update", resume=True)
    rooms: tuple[str, ...] = option(("a", "b"), kind="list", help="Rooms.", doc="rooms")
    fast: bool = option(False, kind="on", help="Go fast.", doc="go fast", model_input=True)
    shaped: bool = option(True, kind="off", flag="--no-shaping", help="No shaping.", doc="plain reward")
    refill: bool = option(True, kind="toggle", help="Refill.", doc="refill rows", before=False)
    unit: str = option("relu", help="Unit.", doc="the unit", before="relu", model_input=True, metavar="U")
    hidden: int = 4  # no option


def test_a_declaration_gives_flags_resume_rules_and_earlier_runs_values():
    assert flags(Toy) == {"steps": "--steps", "rooms": "--rooms", "fast": "--fast", "shaped": "--no-shaping",
                          "refill": "--refill", "unit": "--unit"}
    assert resume_changeable(Toy) == {"steps"}
    assert added_fields(Toy) == {"refill": False, "unit": "relu"}


def test_command_line_values_become_fields():
    values = {"steps": None, "rooms": " a, c ,", "fast": True, "no_shaping": True, "refill": False, "unit": None}
    assert given_fields(Toy, values) == {"rooms": ("a", "c"), "fast": True, "shaped": False, "refill": False}
    assert given_fields(Toy, {"fast": False, "no_shaping": False}) == {}  # switches not given: left out


def test_model_inputs_leave_out_the_earlier_runs_value():
    assert model_options(Toy()) == {"fast": False}
    assert model_options(Toy(fast=True, unit="leaky")) == {"fast": True, "unit": "leaky"}


def test_the_table_rows_say_the_resume_rule_and_the_earlier_value():
    assert options_table(Toy) == [
        "| option | default | meaning |", "|---|---|---|",
        "| `--steps` | `10` | steps per update. May change on `--resume` |",
        "| `--rooms` | `a,b` | rooms. Defines the run (refused with `--resume`) |",
        "| `--fast` | off | go fast. Defines the run (refused with `--resume`) |",
        "| `--no-shaping` | off | plain reward. Defines the run (refused with `--resume`) |",
        "| `--refill/--no-refill` | on | refill rows. Defines the run (refused with `--resume`); runs recorded "
        "before it read as `false`, their fingerprints unchanged |",
        "| `--unit U` | `relu` | the unit. Defines the run (refused with `--resume`); runs recorded before it read "
        "as `relu`, their fingerprints unchanged |",
    ]


def test_an_unknown_kind_is_refused():
    with pytest.raises(ValueError, match="option kind"):
        option(1, help="x", doc="x", kind="number")


def test_the_added_fields_of_the_declarations_are_the_recorded_ones():
    # the values runs recorded before each option behave as: changing one would change earlier fingerprints
    recorded = {"lr_schedule": "constant", "refill": False, "holdout_targets": (), "train_sr_episodes_per_room": 0,
                "vectors": "raw", "graph_unit": "relu", "graph_init": "default", "graph_control": None,
                "graph_control_seed": 0, "node_size": 64, "node_input": "words",
                "attention_query": "target", "target_row": False}
    assert {k: ADDED_FIELDS.get(k, "absent") for k in recorded} == recorded  # later options only add entries


def test_every_option_is_a_train_flag_with_its_help():
    res = runner.invoke(app, ["train", "--help"], env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    for flag in flags(TrainConfig).values():
        assert flag in res.output
    assert "--no-refill" in res.output and "Seed of the rewiring (default 0)." in res.output


def test_the_docs_table_is_the_declarations():
    proc = subprocess.run([sys.executable, "tools/options_table.py", "--check"], cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
