"""The training loop's seams without training: the worker messages cross a process queue whole, both pools are
WorkerPools, and the Recorder writes the logs' rows in their exact form."""

from __future__ import annotations

import pickle
import typing

import pytest

from kgtool.train.pool import Diverged, Episodes, Exit, Fatal, Log, Message, Scalars, Skipped, WorkerError, WorkerPool
from kgtool.train.recorder import Recorder
from kgtool.train.run_folder import EPISODE_FIELDS, VAL_FIELDS

RECORD = {"room": "kitchen", "floorplan": 3, "target": 1, "start": "0.25,1.50,90,0", "success": True, "length": 7,
          "optimal_length": 5, "spl": 5 / 7, "reward": 4.123456}


@pytest.mark.parametrize("msg", [Episodes(2, [RECORD], 40, 0.5), Skipped(0, "non-finite gradient in actor.weight"),
                                 Diverged(1, "training diverged"), WorkerError(1, "ValueError: bad"),
                                 Fatal(0, "worker 0 died (exit code -9)"), Log(-1, "ray: a line"),
                                 Scalars(-1, {"ray/pull_ms": 1.5}), Exit(3)])
def test_every_message_crosses_a_process_queue_unchanged(msg):
    assert pickle.loads(pickle.dumps(msg)) == msg


def test_the_message_union_names_every_kind():
    assert set(typing.get_args(Message)) == {Episodes, Skipped, Diverged, WorkerError, Fatal, Log, Scalars, Exit}


@pytest.mark.parametrize("module, name", [("kgtool.train.local_pool", "LocalWorkers"),
                                          ("kgtool.train.ray_backend", "RayWorkers")])
def test_both_pools_have_every_member_of_the_protocol(module, name):
    import importlib

    pool = getattr(importlib.import_module(module), name)
    members = {m for m in vars(WorkerPool) if not m.startswith("_")}
    assert members == {"start", "running", "stopping", "stop", "poll", "set_lr", "sync", "close", "pids", "summary"}
    assert [m for m in sorted(members) if not hasattr(pool, m)] == []


def test_episode_rows_in_their_exact_form(tmp_path):
    rec = Recorder(tmp_path, ["Mug", "Toaster"])
    rec.open(0)
    rec.episode(2, RECORD, 11, 93, 12.3456)
    rec.close()
    lines = (tmp_path / "episodes.csv").read_text(encoding="utf-8").splitlines()
    assert lines == [",".join(EPISODE_FIELDS), "11,2,kitchen,3,Toaster,\"0.25,1.50,90,0\",1,7,5,0.7143,4.1235,93,12.35"]
    again = Recorder(tmp_path, ["Mug", "Toaster"])  # a resumed session appends, without a second header
    again.open(11)
    again.episode(0, {**RECORD, "target": 0, "success": False}, 12, 100, 13.0)
    again.close()
    lines = (tmp_path / "episodes.csv").read_text(encoding="utf-8").splitlines()
    assert len(lines) == 3 and lines[2] == "12,0,kitchen,3,Mug,\"0.25,1.50,90,0\",0,7,5,0.7143,4.1235,100,13.00"


def test_validation_rows_in_their_exact_form_and_an_old_header_rewritten(tmp_path):
    val = {"sr": 0.5, "spl": 0.25, "length": 12.3456, "reward": -1.5, "episodes": 8,
           "train_floorplans": {"episodes": 4, "sr": 0.75, "spl": 0.5}}
    path = tmp_path / "validation.csv"
    old = ["episode", "sr", "spl", "length", "reward", "episodes", "checkpoint", "best"]
    path.write_text(",".join(old) + "\n8,0.1000,0.0500,20.00,-3.0000,8,checkpoint-ep000000008.pt,1\n",
                    encoding="utf-8")
    Recorder(tmp_path, []).validation(val, episode=16, checkpoint="checkpoint-ep000000016.pt", best=True, frames=200,
                                      wall_s=61.26, cpu_s=None)
    lines = path.read_text(encoding="utf-8").splitlines()
    assert lines[0] == ",".join(VAL_FIELDS)
    assert lines[1] == "8,0.1000,0.0500,20.00,-3.0000,8,checkpoint-ep000000008.pt,1" + "," * (len(VAL_FIELDS) - 8)
    assert lines[2] == ("16,0.5000,0.2500,12.35,-1.5000,8,checkpoint-ep000000016.pt,1,200,61.3,,0.7500,4"
                        + "," * 5)
