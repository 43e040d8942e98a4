"""`kgtool artifacts verify` / `gc` and the build folders that killed builds leave (real killed processes)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from kgtool.artifacts import ArtifactStore
from kgtool.builds import OWNER, build_folders, build_prefix, classify, process_identity, remove_stale
from kgtool.cli import app

REPO = Path(__file__).resolve().parent.parent
runner = CliRunner()

_HOLD = textwrap.dedent("""
    import sys, time
    from kgtool.artifacts import ArtifactStore
    b = ArtifactStore(sys.argv[1]).begin("graph", "default", params={"p": sys.argv[2]})
    with b as w:
        (w / "adjacency.npy").write_bytes(b"x" * 1000)
        print(w, flush=True)
        time.sleep(600)
""")


def _holder(out: Path, tag: str, processes: list) -> tuple[subprocess.Popen, Path]:
    """A process in the middle of a build (its folder written, the version not yet made); returns it and the folder."""
    proc = subprocess.Popen([sys.executable, "-c", _HOLD, str(out), tag], stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(REPO)})
    processes.append(proc)  # killed when the test ends, passed or failed
    line = proc.stdout.readline().strip()
    assert line, "the holder process did not start its build"
    return proc, Path(line)


def _version(store: ArtifactStore, stage="graph", name="default", **files) -> Path:
    b = store.begin(stage, name, params={"files": sorted(files), "n": len(store.versions(stage, name))})
    with b as w:
        for rel, text in files.items():
            (w / rel).parent.mkdir(parents=True, exist_ok=True)
            (w / rel).write_text(text)
    assert not (b.artifact.path / OWNER).exists()  # the writer's record is not part of the version
    return b.artifact.path


def test_killed_build_folder_is_stale_live_one_is_kept(tmp_path, processes):
    out = tmp_path / "out"
    store = ArtifactStore(out)
    _version(store, **{"objects.txt": "Mug\n"})
    dead, dead_dir = _holder(out, "dead", processes)
    live, live_dir = _holder(out, "live", processes)
    try:
        dead.send_signal(signal.SIGKILL)
        dead.wait()
        states = {b.path: b.state for b in build_folders(out)}
        assert states == {dead_dir: "stale", live_dir: "live"}
        assert f"process {dead.pid} on {socket.gethostname()} is gone" == classify(dead_dir).reason
        res = runner.invoke(app, ["artifacts", "verify", "--out", str(out)])
        assert res.exit_code == 0, res.output  # build folders belong to no version: reported, not a mismatch
        lines = res.output.splitlines()
        assert lines[0] == "ok          graph/default/v1  (1 files)"
        assert f"stale build {dead_dir}  (process {dead.pid} on {socket.gethostname()} is gone; kgtool artifacts gc " \
               "removes it)" in lines
        assert any(line.startswith(f"building    {live_dir}  (process {live.pid} ") for line in lines)
        assert lines[-1] == "1 versions checked, 0 with mismatches; 1 stale build folder"
        res = runner.invoke(app, ["artifacts", "gc", "--dry-run", "--out", str(out)])
        assert res.exit_code == 0 and dead_dir.is_dir() and f"would remove {dead_dir}  (0.0 MB;" in res.output
        res = runner.invoke(app, ["artifacts", "gc", "--out", str(out)])
        assert res.exit_code == 0, res.output
        assert not dead_dir.exists() and live_dir.is_dir() and (live_dir / "adjacency.npy").is_file()
        assert res.output.splitlines()[-1] == "removed 1 stale build folder (0.0 MB)"
        assert f"kept {live_dir}  (process {live.pid}" in res.output
    finally:
        live.kill()
        live.wait()
    # the next build of the stage removes what the killed process left, and the version count goes on
    assert classify(live_dir).state == "stale"
    _version(store, **{"objects.txt": "Sink\n"})
    assert not live_dir.exists() and [v.version for v in store.versions("graph", "default")] == [1, 2]
    assert build_folders(out) == []


def test_owner_records_that_cannot_be_trusted(tmp_path):
    parent = tmp_path / "out" / "demo" / "x"
    parent.mkdir(parents=True)

    def folder(name: str, owner: dict | None, age_s: float = 0.0) -> Path:
        p = parent / name
        p.mkdir()
        (p / "data.bin").write_bytes(b"1")
        if owner is not None:
            (p / OWNER).write_text(json.dumps(owner))
        t = time.time() - age_s
        for f in [*p.iterdir(), p]:
            os.utime(f, (t, t))
        return p

    me = process_identity()
    reused = folder(".building-reused", {**me, "pid": os.getppid(), "start_ticks": 1})  # pid now of another process
    other_host = folder(".building-other", {**me, "host": "elsewhere.example"})
    rebooted = folder(".building-boot", {**me, "boot_id": "00000000-old-boot"})
    fresh_orphan = folder(".building-fresh", None)
    old_orphan = folder(".building-old", None, age_s=2 * 3600)
    half_removed = folder(".stale-abc", None)
    mine = folder(".building-mine", me)
    got = {b.path: (b.state, b.reason) for b in build_folders(tmp_path / "out")}
    assert got[reused][0] == got[rebooted][0] == got[old_orphan][0] == got[half_removed][0] == "stale"
    assert got[other_host] == ("unknown", f"process {os.getpid()} on elsewhere.example (another host: cannot check "
                                          "from here)")
    assert got[fresh_orphan][0] == "unknown" and got[mine][0] == "live"
    assert got[old_orphan][1] == "no owner record, untouched for 2.0 h"
    removed = {b.path for b in remove_stale(tmp_path / "out")}
    assert removed == {reused, rebooted, old_orphan, half_removed}
    assert sorted(p.name for p in parent.iterdir()) == [".building-fresh", ".building-mine", ".building-other"]


_MKDIR_THEN_DIE = textwrap.dedent("""
    import os, sys, tempfile
    from kgtool.builds import build_prefix
    print(tempfile.mkdtemp(prefix=build_prefix(), dir=sys.argv[1]), flush=True)
    os._exit(9)  # killed after mkdir, before the owner record: what a SIGKILL there leaves
""")


def test_build_killed_before_its_owner_record_is_judged_by_its_name(tmp_path):
    """Found by benchmarks/stress_kills.py: a kill between mkdir and the owner record left a folder judged
    "unknown" for an hour, which made every later check of the store fail."""
    parent = tmp_path / "out" / "graph" / "default"
    parent.mkdir(parents=True)
    proc = subprocess.run([sys.executable, "-c", _MKDIR_THEN_DIE, str(parent)], capture_output=True, text=True,
                          cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=120)
    assert proc.returncode == 9, proc.stderr[-800:]
    dead = Path(proc.stdout.strip())
    assert dead.is_dir() and not (dead / OWNER).exists()
    b = classify(dead)
    assert (b.state, b.owner["pid"]) == ("stale", int(dead.name.split("-")[2]))
    assert b.reason.endswith("named by the folder, is gone (killed before it wrote its owner record)")
    mine = Path(tempfile.mkdtemp(prefix=build_prefix(), dir=parent))  # a writer that runs: this process
    assert classify(mine).state == "live"
    elsewhere = parent / ".building-00000000-1-1-abc"  # a tag no host here has
    elsewhere.mkdir()
    assert classify(elsewhere).state == "unknown" and "another host" in classify(elsewhere).reason
    assert [b.path for b in remove_stale(tmp_path / "out")] == [dead]
    assert sorted(p.name for p in parent.iterdir()) == sorted([mine.name, elsewhere.name])


def test_recording_the_git_commit_never_writes_the_checkout(tmp_path):
    """Found by benchmarks/stress_kills.py: the commit check ran a plain `git status`, which rewrites a stale
    index under .git/index.lock. A kgtool killed meanwhile left that lock, and git refused to work in the
    checkout until it was removed by hand."""
    import shutil

    from kgtool.artifacts import _git_commit

    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    repo = tmp_path / "repo"
    repo.mkdir()
    git = ["git", "-c", "user.email=t@example.org", "-c", "user.name=t"]
    subprocess.run([*git, "init", "-q"], cwd=repo, check=True)
    (repo / "f.txt").write_text("a\n")
    subprocess.run([*git, "add", "f.txt"], cwd=repo, check=True)
    subprocess.run([*git, "commit", "-qm", "x"], cwd=repo, check=True)
    later = time.time() + 5
    os.utime(repo / "f.txt", (later, later))  # the index's stat data is now stale: a plain status would rewrite it
    before = (repo / ".git" / "index").read_bytes()
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True).stdout.strip()
    assert _git_commit(repo) == head  # same content: not dirty
    assert (repo / ".git" / "index").read_bytes() == before
    (repo / "f.txt").write_text("b\n")
    assert _git_commit(repo) == head + "-dirty"
    assert (repo / ".git" / "index").read_bytes() == before


def test_verify_reports_missing_changed_unexpected_and_corrupt(tmp_path):
    out = tmp_path / "out"
    store = ArtifactStore(out)
    v1 = _version(store, **{"a.txt": "alpha", "sub/b.txt": "beta"})
    v2 = _version(store, **{"a.txt": "alpha2", "c.txt": "gamma"})
    v3 = _version(store, "m", "kitchen", **{"M.csv": "x"})
    res = runner.invoke(app, ["artifacts", "verify", "--out", str(out)])
    assert res.exit_code == 0 and res.output.splitlines() == [
        "ok          graph/default/v1  (2 files)", "ok          graph/default/v2  (2 files)",
        "ok          m/kitchen/v1  (1 files)", "3 versions checked, 0 with mismatches"]
    (v1 / "sub" / "b.txt").write_text("BETA")  # same size, other bytes
    (v1 / "a.txt").write_text("alpha, longer")
    (v2 / "c.txt").unlink()
    (v2 / "notes.txt").write_text("hand-edited")
    (v3 / "manifest.json").write_text("{not json")
    (out / "m" / "kitchen" / "v2").mkdir()
    res = runner.invoke(app, ["artifacts", "verify", "--out", str(out)])
    assert res.exit_code == 1
    assert res.output.splitlines() == [
        "CORRUPT     m/kitchen/v2  (" + str(out / "m" / "kitchen" / "v2") + " has no manifest.json)",
        "CHANGED     graph/default/v1  a.txt  (size 13 bytes, manifest says 5)",
        "CHANGED     graph/default/v1  sub/b.txt  (sha256 differs from the manifest)",
        "MISSING     graph/default/v2  c.txt",
        "UNEXPECTED  graph/default/v2  notes.txt",
        "CORRUPT     m/kitchen/v1  manifest.json  (unreadable (JSONDecodeError))",
        "3 versions checked, 3 with mismatches; 1 version folder without a manifest",
    ], res.output
    # one version: only that one is re-hashed
    res = runner.invoke(app, ["artifacts", "verify", "graph/default/v2", "--out", str(out)])
    assert res.exit_code == 1 and res.output.splitlines()[-1] == "1 versions checked, 1 with mismatches"
    res = runner.invoke(app, ["artifacts", "verify", str(v3.parent / "v9"), "--out", str(out)])
    assert res.exit_code == 2 and "cannot read artifact reference" in res.output
    # a manifest that points outside its version is a mismatch, and nothing outside is read as its output
    v4 = _version(store, "eval", "x", **{"r.md": "r"})
    m = json.loads((v4 / "manifest.json").read_text())
    m["outputs"]["../../../../etc/passwd"] = {"size": 1, "sha256": "0"}
    (v4 / "manifest.json").write_text(json.dumps(m))
    res = runner.invoke(app, ["artifacts", "verify", "eval/x", "--out", str(out)])
    assert res.exit_code == 1 and res.output.splitlines()[0] == (
        "CORRUPT     eval/x/v1  manifest.json  "
        "(output entry '../../../../etc/passwd' is not a file inside the version)")


def test_verify_lists_unfinished_runs_and_subprocess_exit_code(tmp_path):
    out = tmp_path / "out"
    store = ArtifactStore(out)
    v = _version(store, **{"a.txt": "alpha"})
    inprog = out / "runs" / "mjolnir-o" / ".inprogress"
    inprog.mkdir(parents=True)
    (inprog / "state.json").write_text(json.dumps({"status": "interrupted"}))
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    cmd = [sys.executable, "-m", "kgtool", "artifacts", "verify", "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60, env=env)
    assert proc.returncode == 0, proc.stderr
    assert f"unfinished  {inprog}  (training run, status interrupted; kgtool train --resume mjolnir-o)" in proc.stdout
    (v / "a.txt").unlink()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60, env=env)
    assert proc.returncode == 1 and "MISSING     graph/default/v1  a.txt" in proc.stdout
