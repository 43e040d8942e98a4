"""Real processes: two building one stage into one store at once, SIGKILL at random moments of cheap stages,
and a full disk while writing (benchmarks/stress_kills.py runs the same scenarios 50 times in a row)."""

from __future__ import annotations

import errno
import random
import subprocess
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import _stress as ss
from kgtool.artifacts import ArtifactStore
from kgtool.cli import app


def test_four_processes_finishing_one_build_at_once_get_distinct_versions(tmp_path):
    assert sorted(ss.race_store(tmp_path / "out", 4)) == [1, 2, 3, 4]


def test_two_build_graph_processes_at_once(tmp_path):
    versions = ss.race_stage(tmp_path / "out", ss.STAGES["build-graph"], 2)
    assert versions in ([1], [1, 2])
    # a third run reuses what they wrote
    proc = subprocess.run(ss.kgtool("build-graph", "--quiet", "--out", str(tmp_path / "out")), capture_output=True,
                          text=True, env=ss._env(), timeout=ss.TIMEOUT_S)
    assert proc.returncode == 0 and "reusing graph/default/v" in proc.stdout


@pytest.mark.slow
@pytest.mark.parametrize("stage, kills", [("build-graph", 2), ("scenes", 1), ("export-glove", 1), ("build-m", 1),
                                          ("eval", 1), ("features", 1), ("pipeline", 1)])
def test_sigkill_at_a_random_moment_leaves_a_store_that_verifies(tmp_path, stage, kills):
    st = ss.STAGES[stage]
    out = tmp_path / "out"
    span = ss.prepare(out, st)
    rng = random.Random(f"{stage}-{kills}")
    for _ in range(kills):
        ss.kill_once(out, st, span, rng)
    ss.finish_after_kills(out, st)
    assert ArtifactStore(out).versions(st.stage, st.artifact)[-1].manifest["stage"] == st.stage


@pytest.mark.slow
def test_train_killed_while_training_resumes_losing_at_most_one_interval(tmp_path):
    """Real processes: `kgtool train` SIGKILLed at a random moment of its training, then `--resume`."""
    out = tmp_path / "out"
    span = ss.prepare_train(out)
    at, lost = ss.kill_and_resume_train(out, span, random.Random("train"))
    assert lost is None or 0 <= lost <= ss.TRAIN_INTERVAL + ss.TRAIN_BATCH


@pytest.mark.slow
def test_two_trainings_of_one_unfinished_run_at_once_give_one_run_and_one_refusal(tmp_path):
    """Real processes: an unfinished run of a killed writer, then two `--resume` started together, then a `--resume`
    and a fresh `--force` (benchmarks/stress_kills.py --stages train-race runs it 50 rounds)."""
    out = tmp_path / "out"
    span = ss.prepare_train(out)
    rng = random.Random("train-race")
    for with_force in (False, True):
        note = ss.race_train(out, span, rng, with_force)
        assert "trained, the other refused" in note or "no race" in note, note


# ----------------------------------------------------------------------------------------------- disk full
def _no_build_left(out: Path) -> None:
    assert not list(out.rglob(".building-*")) and not list(out.rglob(".stale-*"))
    assert not [p for p in out.rglob("v[0-9]*") if p.is_dir()]


def test_disk_full_while_writing_is_one_line_and_leaves_nothing(tmp_path, monkeypatch):
    """Fault injection: the third file a build-graph writes hits ENOSPC."""
    out = tmp_path / "out"
    calls = {"n": 0}
    real_save = np.save

    def full_save(file, arr, *a, **kw):
        calls["n"] += 1
        if calls["n"] >= 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_save(file, arr, *a, **kw)

    monkeypatch.setattr(np, "save", full_save)
    res = CliRunner().invoke(app, ["build-graph", "--quiet", "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert res.output.strip().splitlines() == [
        f"error: {out / 'graph' / 'default'}: no space left on the device (errno ENOSPC) while writing graph/default; "
        "the build was discarded, nothing was kept"]
    _no_build_left(out)


def test_disk_full_on_a_real_small_file_system(tmp_path):
    """A 160 KiB tmpfs as the store: build-graph's outputs (~440 KB) do not fit."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=160k", "tmpfs", str(mnt)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {mounted.stderr.decode().strip()[:120]}")
    try:
        proc = subprocess.run(ss.kgtool("build-graph", "--quiet", "--out", str(mnt / "out")), capture_output=True,
                              text=True, env=ss._env(), timeout=ss.TIMEOUT_S)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "no space left on the device (errno ENOSPC)" in lines[0], proc.stderr
        _no_build_left(mnt / "out")
    finally:
        subprocess.run(["umount", str(mnt)], check=False)
