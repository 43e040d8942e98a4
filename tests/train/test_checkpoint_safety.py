"""Checkpoints never run code: a malicious pickle is refused by load_checkpoint, `kgtool eval` and `--resume`."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from kgtool.artifacts import ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.train.checkpoints import FORMAT, load_checkpoint, save_checkpoint
from kgtool.train.config import TrainConfig

REPO = Path(__file__).resolve().parents[2]


class _Payload:
    """Unpickling this runs `touch <marker>` (what a hostile checkpoint would do, more quietly)."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _evil_torch(path: Path, marker: Path) -> Path:
    torch.save({"format": FORMAT, "model_name": "random", "model_state": {}, "episodes": 10, "model_inputs": {},
                "x": _Payload(marker)}, path)
    return path


def _evil_plain_pickle(path: Path, marker: Path) -> Path:
    path.write_bytes(pickle.dumps({"format": FORMAT, "x": _Payload(marker)}, protocol=2))
    return path


def _config(name: str) -> dict:
    return TrainConfig(model="random", name=name, episodes=48, workers=1, val_episodes_per_room=0).to_dict()


def test_load_checkpoint_refuses_code_and_runs_none(tmp_path):
    marker = tmp_path / "pwned"
    with pytest.raises(KgtoolError,
                       match=r"refused: the checkpoint calls or builds posix\.system.*nothing of it was run"):
        load_checkpoint(_evil_torch(tmp_path / "a.pt", marker))
    with pytest.raises(KgtoolError, match="refused"):
        load_checkpoint(_evil_plain_pickle(tmp_path / "b.pt", marker))
    (tmp_path / "c.pt").write_bytes(pickle.dumps(_Payload(marker), protocol=4))
    with pytest.raises(KgtoolError, match="corrupt checkpoint .*nothing of it was run"):
        load_checkpoint(tmp_path / "c.pt")
    assert not marker.exists()
    # torch's own unpickler, unrestricted, would have run it: the test payload is real
    torch.load(tmp_path / "a.pt", weights_only=False)
    assert marker.exists()


def test_kgtool_checkpoints_still_load(tmp_path):
    """What kgtool's own save code writes (numpy arrays, numpy scalars, strings, tuples, None) loads safely."""
    payload = {"episodes": 7, "model_name": "random", "model_state": {"w": torch.ones(2, 3)},
               "optimizer_state": {"state": {0: {"step": torch.tensor(3.0), "exp_avg": torch.zeros(2)}},
                                   "param_groups": [{"lr": 1e-4, "betas": (0.9, 0.999), "amsgrad": True}]},
               "config": {"rooms": ("kitchen",), "minutes": None},
               "model_inputs": {"types": ("Mug", "Sink"), "adjacency": np.eye(2, dtype=np.int64),
                                "word_vectors": np.ones((2, 3), np.float32), "hidden_size": 16,
                                "class_head": {"weight": np.zeros((2, 4), np.float32), "activation": "softmax",
                                               "flag": np.array([True, False])}},
               "observation": {"types": ["Mug", "Sink"], "word_vectors": np.ones((2, 3), np.float64)},
               "validation": {"sr": np.float64(0.25), "episodes": np.int64(8)}}
    path = save_checkpoint(tmp_path, payload)
    data = load_checkpoint(path)
    assert data["episodes"] == 7 and data["config"]["rooms"] == ("kitchen",)
    assert data["model_inputs"]["adjacency"].dtype == np.int64 and data["model_inputs"]["adjacency"][1, 1] == 1
    assert data["validation"]["sr"] == 0.25 and data["model_inputs"]["class_head"]["flag"].tolist() == [True, False]
    assert torch.equal(data["model_state"]["w"], torch.ones(2, 3))
    # a checkpoint written by torch's older (non-zip) format loads the same way
    old = tmp_path / "checkpoint-ep000000008.pt"
    torch.save({"format": FORMAT, **payload, "episodes": 8}, old, _use_new_zipfile_serialization=False)
    assert load_checkpoint(old)["observation"]["word_vectors"].dtype == np.float64


def _evil_run(tmp_path: Path) -> tuple[Path, Path, Path]:
    """(store root, the malicious checkpoint of a finished run `evil`, the marker its payload would create)."""
    out = tmp_path / "out"
    marker = tmp_path / "pwned"
    b = ArtifactStore(out).begin("runs", "evil", params={"x": 1})
    with b as w:
        (w / "config.json").write_text(json.dumps(_config("evil")))
        (w / "checkpoints").mkdir()
        _evil_torch(w / "checkpoints" / "checkpoint-ep000000010.pt", marker)
    return out, b.artifact.path / "checkpoints" / "checkpoint-ep000000010.pt", marker


def test_eval_and_resume_refuse_a_malicious_checkpoint(tmp_path):
    from kgtool.cli import app

    out, ckpt, marker = _evil_run(tmp_path)
    runner = CliRunner()
    for args in (["eval", "--run", "evil", "--checkpoint", str(ckpt)],
                 ["eval", "--run", "evil", "--checkpoint", "last"],
                 ["train", "--resume", "evil"]):
        res = runner.invoke(app, [*args, "--out", str(out)])
        assert res.exit_code == 2, (args, res.output)
        lines = res.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"error: {ckpt}: refused"), (args, res.output)
        assert not marker.exists()
    # an unfinished run (the .inprogress folder) resumes through the same loader
    inprog = out / "runs" / "evil2" / ".inprogress"
    (inprog / "checkpoints").mkdir(parents=True)
    (inprog / "config.json").write_text(json.dumps(_config("evil2")))
    bad = _evil_plain_pickle(inprog / "checkpoints" / "checkpoint-ep000000020.pt", marker)
    res = runner.invoke(app, ["train", "--resume", "evil2", "--out", str(out)])
    assert res.exit_code == 2 and res.output.startswith(f"error: {bad}: refused"), res.output
    assert not marker.exists()


def test_eval_subprocess_refuses_a_malicious_checkpoint(tmp_path):
    out, ckpt, marker = _evil_run(tmp_path)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, "-m", "kgtool", "eval", "--run", "evil", "--checkpoint", str(ckpt), "--out",
                           str(out)], cwd=tmp_path, capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"error: {ckpt}: refused: the checkpoint calls or builds posix.system, which a kgtool checkpoint never does; "
        "nothing of it was run"]
    assert not marker.exists()
