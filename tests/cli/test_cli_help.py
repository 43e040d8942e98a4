"""Help that reads right: choices in full, flags without a value placeholder, one style for every command."""

from __future__ import annotations

import inspect
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from kgtool.cli import app

REPO = Path(__file__).resolve().parents[2]
COMMANDS = ["", "build-graph", "export-glove", "build-m", "train", "episodes", "eval", "pipeline", "render",
            "artifacts", "artifacts list", "artifacts show", "artifacts verify", "artifacts gc", "scenes",
            "scenes generate", "scenes import", "scenes scrape", "scenes export", "scenes stats", "scenes show",
            "scenes render", "features", "features build",
            "features pretrain", "features check", "runs", "runs import"]


def _help(command: str) -> str:
    res = CliRunner().invoke(app, [*command.split(), "--help"], env={"COLUMNS": "240", "TERMINAL_WIDTH": "240"})
    assert res.exit_code == 0, res.output
    return res.output


@pytest.mark.parametrize("command", COMMANDS)
def test_flags_show_no_value_placeholder(command):
    text = _help(command)
    assert "<bool>" not in text
    assert re.search(r"--help +Show this message and exit\.", text)


def test_value_options_keep_their_type():
    text = _help("build-graph")
    assert re.search(r"--force +Rebuild even when", text)
    assert re.search(r"--threshold +<int> ", text)


def test_train_help_lists_every_registered_model_and_room():
    from kgtool.agents.registry import model_names

    text = " ".join(_help("train").replace("│", " ").split())  # a wrapped help line: its frame removed
    names = model_names()
    assert {"mjolnir-o", "mjolnir-r", "baseline", "scene-priors", "savn", "random"} <= set(names)
    assert f"Registered model: {', '.join(names)} (default mjolnir-o)." in text
    assert "kitchen, living_room, bedroom, bathroom" in text
    assert ("Learning rate (default: the model's own, chosen on validation floorplans, else 0.003; the paper's "
            "1e-4 is --preset paper).") in text
    pipeline = " ".join(_help("pipeline").replace("│", " ").split())
    from kgtool.pipeline import BUDGETS

    assert {"tiny", "small", "paper"} <= set(BUDGETS)
    assert f"of {', '.join(names)}." in pipeline and f"one of {', '.join(BUDGETS)} (" in pipeline


def test_eval_help_lists_stops_and_reports():
    text = " ".join(_help("eval").split())
    assert "Stopping rule, one of sampled, sampled+env:" in text
    assert "Report format: md, html." in text


def test_every_command_is_a_module_level_function():
    import typer.main

    group = typer.main.get_command(app)
    seen = 0

    def walk(cmd):
        nonlocal seen
        for sub in getattr(cmd, "commands", {}).values():
            walk(sub)
        callback = getattr(cmd, "callback", None)
        if callback is not None and not hasattr(cmd, "commands"):
            fn = inspect.unwrap(callback)
            assert "<locals>" not in fn.__qualname__, fn.__qualname__
            assert getattr(sys.modules[fn.__module__], fn.__name__) is not None
            seen += 1

    walk(group)
    assert seen == len([c for c in COMMANDS if c not in ("", "artifacts", "scenes", "features", "runs")])


def test_help_does_not_import_torch():
    code = "import sys; from kgtool.cli import app; assert 'torch' not in sys.modules, 'torch imported'"
    subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True)


@pytest.mark.parametrize("args, first", [
    (["scenes", "generate", "--quiet"], "error: No such option: --quiet (Possible options: --out) "
                                        "(see `kgtool scenes generate --help`)"),
    (["train", "--lr", "abc"], "error: Invalid value for '--lr': Input should be a valid number"),
    (["nosuchcmd"], "error: No such command 'nosuchcmd'. (see `kgtool --help`)"),
    (["train", "--episodes"], "error: Option '--episodes' requires an argument."),
])
def test_a_usage_error_is_one_line_and_exit_2(tmp_path, args, first):
    """What the console script prints (click's usage box before): one line on stderr, nothing on stdout."""
    code = "import sys; sys.argv[0] = 'kgtool'; from kgtool.cli import main; main()"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    res = subprocess.run([sys.executable, "-c", code, *args], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 2 and res.stdout == ""
    assert len(res.stderr.splitlines()) == 1 and res.stderr.startswith(first), res.stderr
    assert list(tmp_path.iterdir()) == []  # no outputs/ folder begun
