"""One writer per training run (kgtool.train.writer): a second `kgtool train` of a run that a live process
writes is refused in one line naming the writer and touches nothing; a dead writer's run resumes; two resumes (or
a resume and a fresh --force) started together give one trained run and one refusal; `kgtool artifacts verify`
catches a run whose episodes were counted twice."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from typer.testing import CliRunner

import _train_world as tw
import kgtool.train.runs as runs_mod
from kgtool.artifacts import ArtifactStore
from kgtool.cli import app
from kgtool.errors import KgtoolError
from kgtool.train.config import TrainConfig
from kgtool.train.writer import LOCK_NAME, RunWriter
from kgtool.verify import verify_store

REPO = Path(__file__).resolve().parents[2]
ENV_NAME = "conc"


class _Killed(Exception):
    """Stands for a kill just before the run becomes a version."""


def _unfinished(store: ArtifactStore, monkeypatch, episodes: int = 16, force: bool = False) -> Path:
    """A run of 16 episodes left unfinished, as a killed writer leaves it (status running, checkpoint at 16)."""
    def killed(*a, **k):
        raise _Killed

    with monkeypatch.context() as m:
        m.setattr(runs_mod, "_finalize", killed)
        with pytest.raises(_Killed):
            runs_mod.train(store, TrainConfig(name=ENV_NAME, episodes=episodes, workers=1, hidden_size=16,
                                              envs_per_worker=4, checkpoint_every=8, val_episodes_per_room=2,
                                              val_max_steps=10), progress=False, force=force)
    folder = store.root / "runs" / ENV_NAME / ".inprogress"
    assert json.loads((folder / "state.json").read_text())["status"] == "running"
    return folder


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _kgtool(*args: str) -> list[str]:
    return [sys.executable, "-m", "kgtool", *args]


def _refusal(out: Path, pid: int, since: str) -> str:
    return (f"error: {out / 'runs' / ENV_NAME / '.inprogress'}: run 'conc' is being trained by process {pid} on "
            f"{socket.gethostname()} since {since}; wait for it to end (`tail --pid={pid} -f /dev/null`) or stop it "
            f"with `kill -INT {pid}` (it keeps a checkpoint), then `kgtool train --resume conc` continues the run")


_HOLD = textwrap.dedent("""
    import sys, time
    from kgtool.train.writer import RunWriter
    w = RunWriter(sys.argv[1], sys.argv[2])
    print(w.acquire()["since"], flush=True)
    time.sleep(600)
""")


@pytest.mark.slow
def test_a_live_writer_is_named_and_nothing_is_touched_and_its_death_frees_the_run(tmp_path, monkeypatch, processes):
    out = tmp_path / "out"
    store = tw.tiny_store(out)
    folder = _unfinished(store, monkeypatch)
    before = _snapshot(folder)
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(out / "runs"), ENV_NAME], stdout=subprocess.PIPE,
                              text=True, cwd=REPO)
    processes.append(holder)
    since = holder.stdout.readline().strip()
    assert since, "the holder did not take the lock"
    want = _refusal(out, holder.pid, since)
    # --resume, a fresh run of the name with and without --force: each refused in one line, exit 2
    for args in (["--resume", ENV_NAME], ["--name", ENV_NAME, "--episodes", "16", "--force"],
                 ["--name", ENV_NAME, "--episodes", "16"]):
        proc = subprocess.run(_kgtool("train", *args, "--quiet", "--out", str(out)), capture_output=True, text=True,
                              cwd=REPO, timeout=240)
        assert (proc.returncode, proc.stderr.splitlines(), proc.stdout) == (2, [want], ""), args
    res = CliRunner().invoke(app, ["train", "--resume", ENV_NAME, "--finish", "--out", str(out)])
    assert res.exit_code == 2 and res.output.splitlines() == [want]
    assert _snapshot(folder) == before and store.versions("runs", ENV_NAME) == []  # nothing touched
    assert sorted(p.name for p in folder.parent.iterdir()) == [".inprogress", LOCK_NAME]
    # the writer dies (SIGKILL: no chance to clean up): the kernel drops its lock, the run resumes as before
    holder.kill()
    holder.wait()
    r = runs_mod.train(store, TrainConfig(), resume=ENV_NAME, progress=False, overrides={"episodes": 24})
    assert r.status == "finished" and r.episodes == 24 and r.session_episodes == 8
    assert r.artifact.manifest["sessions"][1]["start_episode"] == 16
    state = json.loads((r.artifact.path / "state.json").read_text())
    assert state["writer"]["pid"] == state["pid"] and state["writer"]["host"] == socket.gethostname()
    assert verify_store(store).ok


def test_one_process_never_writes_a_run_twice(tmp_path):
    w = RunWriter(tmp_path / "runs", "x")
    w.acquire()
    try:
        with pytest.raises(KgtoolError, match=r"runs/x/.inprogress: run 'x' is already being trained by this process"):
            RunWriter(tmp_path / "runs", "x").acquire()
    finally:
        w.release()
    again = RunWriter(tmp_path / "runs", "x")
    assert again.acquire()["pid"] == w.record["pid"]
    again.release()


def _race(out: Path, *commands: list[str]) -> list[tuple[subprocess.Popen, str, str]]:
    procs = [subprocess.Popen(_kgtool(*c, "--quiet", "--out", str(out)), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, cwd=REPO) for c in commands]
    try:
        return [(p, *p.communicate(timeout=600)) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()


def _one_won(results, out: Path) -> subprocess.Popen:
    """Exactly one process trained (exit 0) and the other was refused in one line naming it."""
    codes = sorted(p.returncode for p, _, _ in results)
    assert codes == [0, 2], [(p.returncode, e[-600:]) for p, _, e in results]
    (winner,) = [p for p, _, _ in results if p.returncode == 0]
    (loser_err,) = [e for p, _, e in results if p.returncode == 2]
    lines = loser_err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        f"error: {out / 'runs' / ENV_NAME / '.inprogress'}: run 'conc' is being trained by process "
        f"{winner.pid} on "), lines
    return winner


def _consistent(store: ArtifactStore, episodes: int) -> None:
    v = store.versions("runs", ENV_NAME)[-1]
    rows = (v.path / "episodes.csv").read_text().splitlines()[1:]
    assert [int(x.split(",")[0]) for x in rows] == list(range(1, episodes + 1))
    assert v.manifest["episodes_trained"] == episodes
    rep = verify_store(store)
    assert rep.ok and rep.unfinished == [], [(f.kind, f.file, f.detail) for f in rep.findings]


@pytest.mark.slow
@pytest.mark.timeout(1800)  # three rounds of two trainings: over 900 s on a machine at load 10
def test_two_resumes_started_together_give_one_run_and_one_refusal(tmp_path, monkeypatch):
    out = tmp_path / "out"
    store = tw.tiny_store(out)
    for round_ in range(3):
        _unfinished(store, monkeypatch, force=round_ > 0)  # a fresh unfinished run of the name each round
        resume = ["train", "--resume", ENV_NAME, "--episodes", "300"]
        _one_won(_race(out, resume, resume), out)
        v = store.versions("runs", ENV_NAME)[-1]
        assert v.version == round_ + 1
        assert [(s["session"], s["start_episode"], s["end_episode"]) for s in v.manifest["sessions"]] == \
            [(0, 0, 16), (1, 16, 300)]
        _consistent(store, 300)


@pytest.mark.slow
def test_a_resume_racing_a_fresh_force_gives_one_run_and_one_refusal(tmp_path, monkeypatch):
    out = tmp_path / "out"
    store = tw.tiny_store(out)
    _unfinished(store, monkeypatch)
    fresh = ["train", "--name", ENV_NAME, "--episodes", "120", "--workers", "1", "--envs-per-worker", "4",
             "--val-episodes", "2", "--checkpoint-every", "60", "--force"]  # 512 hidden units: slower episodes
    winner = _one_won(_race(out, ["train", "--resume", ENV_NAME, "--episodes", "120"], fresh), out)
    sessions = store.versions("runs", ENV_NAME)[-1].manifest["sessions"]
    assert [s["start_episode"] for s in sessions] == ([0] if "--force" in winner.args else [0, 16])
    _consistent(store, 120)


def test_verify_catches_a_run_that_two_writers_corrupted(tmp_path, monkeypatch):
    """The hand-made state of the issue: episodes 9-16 logged twice, a validation after the last episode, the
    sessions' history lost; the files hash as the manifest says, so only the run's own consistency shows it."""
    out = tmp_path / "out"
    store = tw.tiny_store(out)
    folder = _unfinished(store, monkeypatch)
    lines = (folder / "episodes.csv").read_text().splitlines(keepends=True)
    (folder / "episodes.csv").write_text("".join(lines + lines[9:17]))
    res = CliRunner().invoke(app, ["train", "--resume", ENV_NAME, "--finish", "--quiet", "--out", str(out)])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(app, ["artifacts", "verify", "--out", str(out)])
    assert res.exit_code == 1, res.output
    assert res.output.splitlines()[:-1] == [
        *[line for line in res.output.splitlines() if line.startswith("ok ")],
        "INCONSISTENT runs/conc/v1  episodes.csv  (row 17 is episode 9, expected 17: every episode must appear once "
        "and in order)"]
    v = store.versions("runs", ENV_NAME)[0]
    with open(v.path / "validation.csv", "a") as fh:  # hashes now differ too: both are reported
        fh.write("99,0.5,0.5,3.0,1.0,2,checkpoint-ep000000099.pt,0,1,1.0,1.0\n")
    manifest = json.loads((v.path / "manifest.json").read_text())
    manifest["sessions"] = [{"session": 0, "start_episode": 8, "end_episode": 16}]  # its start lost
    (v.path / "manifest.json").write_text(json.dumps(manifest))
    kinds = {(f.kind, f.file, f.detail) for f in verify_store(store).findings}
    assert ("inconsistent", "validation.csv", "row 3 validates at episode 99, outside the run's episodes 0-16 or "
            "out of order") in kinds
    assert ("inconsistent", "manifest.json", "sessions[0] starts at episode 8, after the run's start (episode 0): "
            "the run's history is not contiguous") in kinds


def test_resume_of_a_version_folder_writes_that_runs_name(tmp_path):
    """`--resume /path/to/runs/x/v1` continues run x (it wrote its unfinished folder as runs/<first part of the
    path>, e.g. runs/tmp, and held nothing of run x)."""
    store = ArtifactStore(tmp_path / "out")
    cfg = TrainConfig(name="x", episodes=8, workers=1, hidden_size=16, envs_per_worker=4, checkpoint_every=8,
                      val_episodes_per_room=0)
    first = runs_mod.train(store, cfg, inputs=tw.tiny_inputs(), progress=False)
    r = runs_mod.train(store, TrainConfig(), resume=str(first.artifact.path), inputs=tw.tiny_inputs(), progress=False,
                       overrides={"episodes": 16})
    assert r.artifact.ref == "runs/x/v2" and r.episodes == 16 and r.artifact.manifest["resumed_from"] == "runs/x/v1"
    assert sorted(p.name for p in (tmp_path / "out" / "runs").iterdir()) == ["x"]
