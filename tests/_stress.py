"""Real processes racing and killed at random moments, shared by tests/test_kills_and_races.py (a few rounds in
CI) and benchmarks/stress_kills.py (50 rounds in a row).

Every scenario checks the store afterwards with :func:`kgtool.verify.verify_store`: every version matches its
manifest (so no version is partial or corrupt), no build folder of a live process is left, and the build
folders the killed processes left are judged stale (and are gone after the next build of the stage).
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import dataclass
from pathlib import Path

from kgtool.artifacts import ArtifactStore
from kgtool.train.checkpoints import list_checkpoints
from kgtool.verify import verify_store

REPO = Path(__file__).resolve().parent.parent
TIMEOUT_S = float(os.environ.get("KGTOOL_STRESS_TIMEOUT_S", 600))  # a busy machine (nice 19) needs longer


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}


def kgtool(*args: str) -> list[str]:
    return [sys.executable, "-m", "kgtool", *args]


def end_all(procs: list[subprocess.Popen]) -> None:
    """SIGKILL each process still running (with its group when it leads one) and reap it: a scenario that fails
    leaves no process behind."""
    for p in procs:
        if p.poll() is None:
            try:
                if os.getpgid(p.pid) == p.pid:
                    os.killpg(p.pid, signal.SIGKILL)
                else:
                    p.kill()
            except ProcessLookupError:
                pass
        try:
            p.communicate(timeout=60)
        except (subprocess.TimeoutExpired, ValueError, OSError):
            pass


def run_ok(cmd: list[str]) -> float:
    """Run a command to the end (it must succeed); its wall time."""
    t0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT_S, env=_env(), cwd=REPO)
    assert proc.returncode == 0, f"{' '.join(cmd[2:])} -> {proc.returncode}: {proc.stderr.strip()[-800:]}"
    return time.monotonic() - t0


def check_store(out: Path, stage: str | None = None, allow_stale: bool = True):
    """The store verifies and no build folder of a live process is left; returns the report."""
    rep = verify_store(ArtifactStore(out))
    assert rep.ok, [f"{f.kind} {f.ref} {f.file} {f.detail}" for f in rep.findings]
    live = [b for b in rep.builds if b.state != "stale"]
    assert not live, [(str(b.path), b.state, b.reason) for b in live]
    if not allow_stale:
        assert not [b for b in rep.builds if stage is None or b.path.parent.parent.name == stage], rep.builds
    return rep


@dataclass(frozen=True)
class Stage:
    """A cheap stage to race and kill: its command (without --out / --force) and where its versions go."""

    name: str
    args: tuple[str, ...]
    stage: str
    artifact: str
    needs: tuple[tuple[str, ...], ...] = ()  # commands that build its inputs first


STAGES = {
    "build-graph": Stage("build-graph", ("build-graph", "--quiet"), "graph", "default"),
    "export-glove": Stage("export-glove", ("export-glove",), "embeddings", "offline"),
    "scenes": Stage("scenes", ("scenes", "generate", "--floorplans", "1,201"), "scenes", "builtin-subset"),
    "build-m": Stage("build-m", ("build-m", "--room", "kitchen", "--scenes", "builtin-subset"), "m", "kitchen",
                     (("scenes", "generate", "--floorplans", "1,2"),)),
    "eval": Stage("eval", ("eval", "--random", "--episodes", "default", "--seeds", "1", "--bootstrap", "10",
                           "--workers", "1"), "eval", "default",
                  (("scenes", "generate", "--floorplans", "21"),  # a kitchen test floorplan
                   ("episodes", "--per-room", "3", "--rooms", "kitchen", "--scenes", "builtin-subset"))),
    # 32-pixel frames of one floorplan with a stand-in encoder of three steps: a features build of seconds
    "features": Stage("features", ("features", "build", "--floorplan", "1", "--resolution", "32", "--input-size", "32",
                                   "--dtype", "float16", "--quiet"), "features", "builtin-subset",
                      (("scenes", "generate", "--floorplans", "1,17"),  # a training and a validation floorplan
                       ("features", "pretrain", "--steps", "3", "--batch-size", "4", "--input-size", "32",
                        "--frames", "16", "--val-frames", "8", "--quiet"))),
    # every stage in one process (the killed moment may fall in any of them, training's workers included)
    "pipeline": Stage("pipeline", ("pipeline", "--budget", "tiny", "--models", "mjolnir-o", "--no-random",
                                   "--workers", "1"), "eval", "pipeline"),
}


def prepare(out: Path, st: Stage) -> float:
    """Inputs, then one complete build (v1); returns that build's wall time (the span kills are drawn in)."""
    for cmd in st.needs:
        run_ok(kgtool(*cmd, "--out", str(out)))
    return run_ok(kgtool(*st.args, "--out", str(out)))


def kill_once(out: Path, st: Stage, span_s: float, rng: random.Random) -> float:
    """Start a --force build, SIGKILL it (and its children) at a random moment; check the store. The moment."""
    at = rng.uniform(0.0, span_s)
    before = {a.version for a in ArtifactStore(out).versions(st.stage, st.artifact)}
    proc = subprocess.Popen(kgtool(*st.args, "--force", "--out", str(out)), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=_env(), cwd=REPO, start_new_session=True)
    try:
        time.sleep(at)
    finally:
        _kill_and_check(proc, out, st.stage, st.artifact, before)
    return at


def _kill_and_check(proc: subprocess.Popen, out: Path, stage: str, name: str, before: set[int]) -> set[int]:
    """SIGKILL ``proc`` and its children; the store verifies and holds at most one new version of stage/name
    (the one that finished in time). Returns the versions after the kill."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=60)
    time.sleep(0.05)
    check_store(out)
    after = {a.version for a in ArtifactStore(out).versions(stage, name)}
    assert before <= after and len(after - before) <= 1, (before, after)
    return after


def finish_after_kills(out: Path, st: Stage) -> None:
    """The next build of the stage removes what the killed builds left; the store verifies without them."""
    run_ok(kgtool(*st.args, "--force", "--out", str(out)))
    check_store(out, st.stage, allow_stale=False)


_RACER = textwrap.dedent("""
    import os, sys, time
    from pathlib import Path
    from kgtool.artifacts import ArtifactStore
    out, gate = sys.argv[1], Path(sys.argv[2])
    b = ArtifactStore(out).begin("race", "default", params={"same": True})
    with b as w:
        for i in range(20):
            (w / f"part{i}.txt").write_text(f"{i}" * 1000)
        while not gate.exists():  # every racer finishes its files, then all rename at once
            time.sleep(0.001)
    print(b.artifact.version)
""")


def race_store(out: Path, n: int = 4) -> list[int]:
    """n processes finish the same build at the same instant: n distinct, consistent versions."""
    gate = out.parent / f"{out.name}.gate"
    procs = [subprocess.Popen([sys.executable, "-c", _RACER, str(out), str(gate)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=_env()) for _ in range(n)]
    try:
        deadline = time.monotonic() + TIMEOUT_S
        folder = out / "race" / "default"
        while time.monotonic() < deadline:  # all of them inside their build
            if folder.is_dir() and len(list(folder.glob(".building-*"))) == n:
                break
            assert all(p.poll() is None for p in procs), \
                [p.communicate()[1][-800:] for p in procs if p.poll() is not None]
            time.sleep(0.01)
        time.sleep(0.2)
        gate.write_text("go")
        got = []
        for p in procs:
            so, se = p.communicate(timeout=TIMEOUT_S)
            assert p.returncode == 0, se[-800:]
            got.append(int(so.strip()))
    finally:
        end_all(procs)
    assert sorted(got) == list(range(1, n + 1)), got
    check_store(out, "race", allow_stale=False)
    return got


def race_stage(out: Path, st: Stage, n: int = 2) -> list[int]:
    """n real processes run the same stage into one store at once: distinct versions or a reused one."""
    for cmd in st.needs:
        run_ok(kgtool(*cmd, "--out", str(out)))
    procs = [subprocess.Popen(kgtool(*st.args, "--out", str(out)), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=_env(), cwd=REPO) for _ in range(n)]
    try:
        for p in procs:
            _, se = p.communicate(timeout=TIMEOUT_S)
            assert p.returncode == 0, se[-800:]
    finally:
        end_all(procs)
    store = ArtifactStore(out)
    versions = store.versions(st.stage, st.artifact)
    assert 1 <= len(versions) <= n and [a.version for a in versions] == list(range(1, len(versions) + 1))
    assert len({a.manifest["fingerprint"] for a in versions}) == 1
    check_store(out, st.stage, allow_stale=False)
    return [a.version for a in versions]


# ----------------------------------------------------------------------------------------------- train: kill, resume
#: A training run of seconds: kitchens only, one worker, a checkpoint every 32 episodes (8 per batch).
TRAIN_EPISODES, TRAIN_INTERVAL, TRAIN_BATCH = 256, 32, 8
TRAIN_IN_FLIGHT = TRAIN_BATCH * 10  # one rollout's ended episodes: rows x the default 10 steps (refilled rows)
TRAIN_ARGS = ("train", "--model", "mjolnir-o", "--rooms", "kitchen", "--scenes", "builtin-subset",
              "--episodes", str(TRAIN_EPISODES), "--workers", "1", "--envs-per-worker", str(TRAIN_BATCH),
              "--checkpoint-every", str(TRAIN_INTERVAL), "--val-episodes", "2", "--name", "killme", "--quiet")
TRAIN_NEEDS = (("build-graph", "--quiet"), ("export-glove",),
               ("scenes", "generate", "--floorplans", "1,17"),  # a training and a validation kitchen
               ("build-m", "--room", "kitchen", "--scenes", "builtin-subset"))


def _inprogress(out: Path) -> Path:
    return out / "runs" / "killme" / ".inprogress"


def _start_train(out: Path, *extra: str) -> tuple[subprocess.Popen, float]:
    """Start the training run; returns the process and the moment its unfinished run folder appeared."""
    proc = subprocess.Popen(kgtool(*TRAIN_ARGS, *extra, "--out", str(out)), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, env=_env(), cwd=REPO, start_new_session=True)
    deadline = time.monotonic() + TIMEOUT_S
    try:
        while not (_inprogress(out) / "config.json").is_file():
            assert proc.poll() is None, f"train exited {proc.returncode} before training: {proc.stderr.read()[-800:]}"
            assert time.monotonic() < deadline, "no training run folder within the timeout"
            time.sleep(0.01)
    except BaseException:
        end_all([proc])
        raise
    return proc, time.monotonic()


def prepare_train(out: Path) -> float:
    """The training run's inputs, then one complete run (v1); returns how long it trained, from its run folder's
    appearance to its end (the span kills are drawn in: start-up kills are the other stages' scenarios)."""
    for cmd in TRAIN_NEEDS:
        run_ok(kgtool(*cmd, "--out", str(out)))
    proc, started = _start_train(out)
    try:
        _, err = proc.communicate(timeout=TIMEOUT_S)
    finally:
        end_all([proc])
    assert proc.returncode == 0, err[-800:]
    return time.monotonic() - started


def _episode_numbers(csv_path: Path) -> list[int]:
    return [int(line.split(",", 1)[0]) for line in csv_path.read_text().splitlines()[1:]]


def kill_and_resume_train(out: Path, span_s: float, rng: random.Random) -> tuple[float, int | None]:
    """SIGKILL a --force training run (and its workers) at a random moment of its training; the store verifies; the
    unfinished run lost at most one checkpoint interval (+ one rollout's episodes in flight); ``--resume`` finishes it
    with every episode counted once. Returns (the moment, the episodes lost; None when the kill left no unfinished
    run)."""
    at = rng.uniform(0.0, span_s)
    store = ArtifactStore(out)
    before = {a.version for a in store.versions("runs", "killme")}
    proc, started = _start_train(out, "--force")
    try:
        time.sleep(max(0.0, started + at - time.monotonic()))
    except BaseException:
        end_all([proc])
        raise
    after = _kill_and_check(proc, out, "runs", "killme", before)
    folder = _inprogress(out)
    if not folder.is_dir() or after - before:  # killed before the run started, or after it became a version
        return at, None  # (a leftover folder of a made version is --resume's and the next --force's to remove)
    played = _episode_numbers(folder / "episodes.csv") if (folder / "episodes.csv").is_file() else []
    saved = max((e for e, _ in list_checkpoints(folder / "checkpoints")), default=0)
    assert played == list(range(1, len(played) + 1)), "episodes.csv is not 1..N"
    lost = len(played) - saved
    assert 0 <= lost <= TRAIN_INTERVAL + TRAIN_IN_FLIGHT, (saved, len(played))
    run_ok(kgtool("train", "--resume", "killme", "--quiet", "--out", str(out)))
    assert not folder.exists()
    newest = store.versions("runs", "killme")[-1]
    assert newest.version not in after and newest.manifest["episodes_trained"] == TRAIN_EPISODES
    assert _episode_numbers(newest.path / "episodes.csv") == list(range(1, TRAIN_EPISODES + 1))
    check_store(out)
    return at, lost


def race_train(out: Path, span_s: float, rng: random.Random, with_force: bool) -> str:
    """Two `kgtool train` of one run at once: a --force training is SIGKILLed at a random moment of its training
    (an unfinished run of a dead writer), then two ``--resume`` (or, ``with_force``, a ``--resume`` and a fresh
    ``--force``) start together. Exactly one trains the run into a version, the other is refused in one line naming
    the winner (exit 2); the store verifies, the run's consistency included, and episodes.csv is 1..N. What
    happened, in words."""
    at = rng.uniform(0.1, 0.6) * span_s
    store = ArtifactStore(out)
    before = {a.version for a in store.versions("runs", "killme")}
    proc, started = _start_train(out, "--force")
    try:
        time.sleep(max(0.0, started + at - time.monotonic()))
    except BaseException:
        end_all([proc])
        raise
    after = _kill_and_check(proc, out, "runs", "killme", before)
    folder = _inprogress(out)
    if not folder.is_dir() or after - before:
        return f"killed at {at:.1f} s, nothing unfinished: no race"
    second = kgtool(*TRAIN_ARGS, "--force", "--out", str(out)) if with_force else \
        kgtool("train", "--resume", "killme", "--quiet", "--out", str(out))
    cmds = [kgtool("train", "--resume", "killme", "--quiet", "--out", str(out)), second]
    procs = [subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(), cwd=REPO,
                              start_new_session=True) for c in cmds]
    try:
        outs = [p.communicate(timeout=TIMEOUT_S) for p in procs]
    finally:
        end_all(procs)
    codes = sorted(p.returncode for p in procs)
    assert codes == [0, 2], [(p.returncode, e[-800:]) for p, (_, e) in zip(procs, outs)]
    winner = next(p for p in procs if p.returncode == 0)
    refused = next(e for p, (_, e) in zip(procs, outs) if p.returncode == 2).splitlines()
    assert len(refused) == 1 and refused[0].startswith(
        f"error: {folder}: run 'killme' is being trained by process {winner.pid} on "), refused
    assert not folder.exists()
    newest = store.versions("runs", "killme")[-1]
    assert newest.version not in after and newest.manifest["episodes_trained"] == TRAIN_EPISODES
    assert _episode_numbers(newest.path / "episodes.csv") == list(range(1, TRAIN_EPISODES + 1))
    check_store(out)
    won = "the fresh --force" if winner is procs[1] and with_force else "a --resume"
    return (f"killed at {at:.1f} s; {'resume vs --force' if with_force else 'resume vs resume'}: {won} trained, "
            "the other refused")
