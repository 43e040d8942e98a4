"""`kgtool train --train-sr-episodes N`: the SR on a fixed list of training-floorplan episodes at every
validation, beside the validation SR in validation.csv (the paper's convergence figure)."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

import _train_world as tw
from kgtool.artifacts import ArtifactStore
from kgtool.cli import app
from kgtool.errors import KgtoolError
from kgtool.train import validation
from kgtool.train.config import PRESETS, TrainConfig, preset_config
from kgtool.train.curve import convergence_points, read_run_curves
from kgtool.train.run_folder import VAL_FIELDS
from kgtool.train.validation import draw_validation_episodes, train_sr_seed

REPO = Path(__file__).resolve().parents[2]

torch.set_num_threads(1)


_cfg = tw.tiny_config


def _rows(path):
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture
def calls(monkeypatch):
    """Every evaluate_policy call of the validations: (floorplans of the env's worlds, the episodes' floorplans,
    the episode list, the seed, the summary)."""
    seen = []
    real = validation.evaluate_policy

    def spy(model, env, episodes, seed=0, batch=32):
        res = real(model, env, episodes, seed=seed, batch=batch)
        seen.append(({w.floorplan for w in env.worlds}, {env.worlds[e.world].floorplan for e in episodes},
                     list(episodes), seed, res))
        return res

    monkeypatch.setattr(validation, "evaluate_policy", spy)
    return seen


def test_each_validation_also_plays_the_fixed_training_floorplan_list(tmp_path, calls):
    from kgtool.train.runs import train

    inputs = tw.tiny_inputs()
    r = train(ArtifactStore(tmp_path / "out"), _cfg(train_sr_episodes_per_room=5, name="conv"), inputs=inputs,
              progress=False)
    rows = _rows(r.artifact.path / "validation.csv")
    assert list(rows[0]) == VAL_FIELDS and len(rows) == 2  # after 24-odd and 48 episodes
    assert len(calls) == 2 * len(rows)  # per validation: the validation list, then the training-floorplan list
    val_calls, train_calls = calls[0::2], calls[1::2]
    trained = {w.floorplan for w in inputs.train_worlds}
    assert trained == {1, 2}
    for worlds, used, episodes, seed, _ in train_calls:
        assert worlds == trained and used <= trained and len(episodes) == 5  # one room (kitchen) x 5
        assert episodes == train_calls[0][2] and seed == train_sr_seed(0) != 0
    assert train_calls[0][2] == draw_validation_episodes(inputs.train_worlds, ["kitchen"], 5, train_sr_seed(0), 10)
    for worlds, used, episodes, seed, _ in val_calls:
        assert worlds == used == {17} and len(episodes) == 4 and seed == 0
    for row, (_, _, _, _, res) in zip(rows, train_calls):
        assert row["train_episodes"] == "5" and row["train_sr"] == f"{res['sr']:.4f}"
        assert 0.0 <= float(row["train_sr"]) <= 1.0 and 0.0 <= float(row["sr"]) <= 1.0
    assert r.artifact.manifest["validation"]["train_floorplans"]["episodes"] == 5
    assert json.loads((r.artifact.path / "config.json").read_text())["train_sr_episodes_per_room"] == 5
    # the curve reader: both SRs in %, against episodes and against CPU-seconds
    points = convergence_points(r.artifact.path)
    assert [p["episode"] for p in points] == [float(row["episode"]) for row in rows]
    assert [p["train_episodes"] for p in points] == [5.0, 5.0] and [p["episodes"] for p in points] == [4.0, 4.0]
    curves = read_run_curves(r.artifact.path)
    assert curves["train_floorplans"][1] == [100 * float(row["train_sr"]) for row in rows]
    assert curves["train_floorplans_cpu"][0] == [float(row["cpu_s"]) for row in rows]


def test_off_by_default_the_columns_are_empty_and_one_list_is_played(tmp_path, calls):
    from kgtool.train.runs import train

    assert TrainConfig().train_sr_episodes_per_room == 0
    assert preset_config("paper").train_sr_episodes_per_room == 0 and "train_sr_episodes_per_room" not in PRESETS["paper"]
    r = train(ArtifactStore(tmp_path / "out"), _cfg(name="plain"), inputs=tw.tiny_inputs(), progress=False)
    rows = _rows(r.artifact.path / "validation.csv")
    assert len(calls) == len(rows) == 2 and all(c[0] == {17} for c in calls)
    assert [(row["train_sr"], row["train_episodes"]) for row in rows] == [("", ""), ("", "")]
    assert convergence_points(r.artifact.path) == []
    assert "train_floorplans" not in read_run_curves(r.artifact.path)
    assert "train_floorplans" not in r.artifact.manifest["validation"]
    # left at 0 the field is not in the run's parameters, so earlier runs keep their fingerprint
    assert "train_sr_episodes_per_room" not in _cfg().to_dict()


def test_an_old_run_config_and_validation_log_still_read(tmp_path):
    old = _cfg().to_dict()
    assert "train_sr_episodes_per_room" not in old
    assert TrainConfig.from_dict(old).train_sr_episodes_per_room == 0
    (tmp_path / "validation.csv").write_text("episode,sr,spl,length,reward,episodes,checkpoint,best,frames,wall_s,"
                                             "cpu_s\n10,0.2500,0,0,0,8,c.pt,1,5,1.0,2.0\n")
    assert convergence_points(tmp_path) == []
    curves = read_run_curves(tmp_path)
    assert curves["val"] == ([10.0], [25.0]) and curves["val_cpu"] == ([2.0], [25.0])
    assert "train_floorplans" not in curves


def test_resume_turns_it_on_and_the_old_rows_stay_empty(tmp_path):
    from kgtool.train.runs import train

    store = ArtifactStore(tmp_path / "out")
    train(store, _cfg(episodes=24, name="r"), inputs=tw.tiny_inputs(), progress=False)
    again = train(store, TrainConfig(), resume="r", inputs=tw.tiny_inputs(), progress=False,
                  overrides={"episodes": 48, "train_sr_episodes_per_room": 3})
    rows = _rows(again.artifact.path / "validation.csv")
    assert rows[0]["train_episodes"] == "" and rows[-1]["train_episodes"] == "3"
    assert json.loads((again.artifact.path / "config.json").read_text())["train_sr_episodes_per_room"] == 3


def test_the_seed_of_the_training_floorplan_list_is_never_the_validation_seed():
    assert all(train_sr_seed(s) != s for s in range(50))
    assert train_sr_seed(3) == train_sr_seed(3) != train_sr_seed(4)


@pytest.mark.parametrize("value", [-1, 1.5, "1.5", "2", "abc", True, None])
def test_bad_values_are_one_error(value):
    with pytest.raises(KgtoolError) as info:
        _cfg(train_sr_episodes_per_room=value)
    assert str(info.value) == f"--train-sr-episodes must be a whole number >= 0 (got {value!r})"
    assert _cfg(train_sr_episodes_per_room=7).train_sr_episodes_per_room == 7


def test_cli_a_negative_count_is_one_line_exit_2_nothing_written(tmp_path):
    out = tmp_path / "out"
    tw.tiny_store(out)
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    res = CliRunner().invoke(app, ["train", "--train-sr-episodes", "-1", "--episodes", "8", "--quiet",
                                   "--out", str(out)])
    assert res.exit_code == 2
    assert res.output.splitlines() == ["error: --train-sr-episodes must be a whole number >= 0 (got -1)"]
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before and not (out / "runs").exists()


@pytest.mark.parametrize("value", ["1.5", "abc", "2e3", ""])
def test_cli_a_count_that_does_not_parse_is_one_line_exit_2(tmp_path, value):
    """Through the console script, as a user types it (typer's own int check, made one line by kgtool.cli.main)."""
    code = "import sys; sys.argv[0] = 'kgtool'; from kgtool.cli import main; main()"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    res = subprocess.run([sys.executable, "-c", code, "train", "--train-sr-episodes", value, "--episodes", "8"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and res.stdout == "" and list(tmp_path.iterdir()) == []
    assert res.stderr.splitlines() == ["error: Invalid value for '--train-sr-episodes': Input should be a valid "
                                       "integer, unable to parse string as an integer (see `kgtool train --help`)"]
