"""The train stage: A3C loss, shared Adam, batched env, checkpoints, runs, resume, bad input."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

import _train_world as tw
from _procs import sigint_default
from kgtool.artifacts import ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.train.a3c import LossConfig, SharedAdam, a3c_loss
from kgtool.train.checkpoints import (
    list_checkpoints,
    load_checkpoint,
    load_trained_agent,
    prune_checkpoints,
    save_checkpoint,
)
from kgtool.train.config import TrainConfig

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[2]
TESTS = Path(__file__).resolve().parents[1]
KILL_DELAY_S = 0.9  # where in the checkpoint interval the kill lands: fixed, so that a failure replays


# ----------------------------------------------------------------------------------------------- the loss
def test_a3c_loss_hand_computed():
    cfg = LossConfig(gamma=0.9, tau=1.0, entropy_coef=0.01, value_loss_coef=0.5)
    # env 0: two steps, ended (bootstrap 0); env 1: one step then ended
    values = torch.tensor([[1.0, 2.0], [0.5, 0.0]])
    logp = torch.tensor([[-1.0, -0.5], [-2.0, 0.0]])
    ent = torch.tensor([[0.5, 1.0], [0.25, 0.0]])
    rew = torch.tensor([[0.0, 1.0], [5.0, 0.0]])
    valid = torch.tensor([[True, True], [True, False]])
    total, parts = a3c_loss(values, logp, ent, rew, valid, torch.zeros(2), cfg)
    # env 0: t=1: R=5, adv=4.5, VL=10.125, gae=4.5, PL=9-0.0025; t=0: R=4.5, adv=3.5, VL+=6.125,
    #        delta=0.45-1=-0.55, gae=4.05-0.55=3.5, PL+=3.5-0.005  -> 12.4925 + 0.5*16.25 = 20.6175
    # env 1: t=0: R=1, adv=-1, VL=0.5, gae=-1, PL=-(0.5+0.01)=-0.51 -> -0.51 + 0.25 = -0.26
    assert total.item() == pytest.approx((20.6175 - 0.26) / 2, abs=1e-5)
    assert parts["value_loss"] == pytest.approx((16.25 + 0.5) / 2, abs=1e-5)
    # a truncated rollout bootstraps from V(s_T) = 1.0
    total, _ = a3c_loss(torch.tensor([[1.0], [0.5]]), torch.tensor([[-1.0], [-1.0]]), torch.zeros(2, 1),
                        torch.zeros(2, 1), torch.ones(2, 1, dtype=torch.bool), torch.tensor([1.0]), cfg)
    # t=1: R=0.9, adv=0.4, VL=0.08, gae=0.4, PL=0.4; t=0: R=0.81, adv=-0.19, VL+=0.01805, gae=-0.19, PL=0.21
    assert total.item() == pytest.approx(0.21 + 0.5 * 0.09805, abs=1e-6)


def test_shared_adam_matches_torch_amsgrad():
    torch.manual_seed(0)
    p1 = torch.nn.Parameter(torch.randn(4, 3))
    p2 = torch.nn.Parameter(p1.detach().clone())
    ours = SharedAdam([p1], lr=1e-2, amsgrad=True).share_memory()
    ref = torch.optim.Adam([p2], lr=1e-2, amsgrad=True)
    for step in range(5):
        g = torch.randn(4, 3) * (step + 1)
        p1.grad, p2.grad = g.clone(), g.clone()
        ours.step()
        ref.step()
    torch.testing.assert_close(p1, p2, rtol=1e-5, atol=1e-6)
    assert ours.state[p1]["exp_avg"].is_shared()


# ----------------------------------------------------------------------------------------------- the env
def test_batched_env_rewards_exact():
    from kgtool.agents.observation import cosine_matrix
    from kgtool.rewards.shaping import RewardConfig
    from kgtool.train.envs import BatchedEnv, EpisodeSpec

    inp = tw.tiny_inputs(targets=("Mug",))
    w = inp.train_worlds[0]
    mug, counter, sink = (tw.TYPES.index(t) for t in ("Mug", "CounterTop", "Sink"))
    vis = w.visible
    both = int(np.flatnonzero(~vis[:, mug] & vis[:, counter] & vis[:, sink] & (np.arange(w.n_states) % 2 == 0))[0])
    seen_mug = int(np.flatnonzero(vis[:, mug] & vis[:, counter] & ~vis[:, sink])[0])
    env = BatchedEnv([w], cosine_matrix(inp.word_vectors), RewardConfig(), inp.prob_tables)
    env.reset([EpisodeSpec(0, mug, both, 30), EpisodeSpec(0, mug, seen_mug, 30), EpisodeSpec(0, mug, both, 2)])
    obs = env.observe(np.arange(3))
    assert obs.context.shape == (3, len(tw.TYPES), 5) and obs.prev_action.tolist() == [6, 6, 6]
    assert obs.context[1, mug, 0] == 1 and obs.context[0, mug, 0] == 0 and obs.context[0, mug, 4] == 1
    # LookUp at horizon 0 stays put: CounterTop pays 0.6*5*0.1, then Sink 0.4*5*0.1, then only the penalty
    r, ended = env.step(np.array([0, 1, 2]), np.array([3, 5, 3]))
    np.testing.assert_allclose(r, [0.3, 5.0 + 0.3, 0.3])
    assert ended.tolist() == [False, True, False] and env.success.tolist() == [False, True, False]
    r, ended = env.step(np.array([0, 2]), np.array([3, 3]))
    np.testing.assert_allclose(r, [0.2, 0.2])
    assert ended.tolist() == [False, True]  # the step limit of episode 2
    r, ended = env.step(np.array([0]), np.array([3]))
    np.testing.assert_allclose(r, [-0.01])
    r, ended = env.step(np.array([0]), np.array([5]))  # Done without the target: penalty, failure
    np.testing.assert_allclose(r, [-0.01])
    assert not env.active.any()
    recs = env.results()
    assert [x["length"] for x in recs] == [4, 1, 2] and [x["success"] for x in recs] == [False, True, False]
    assert recs[1]["spl"] == 1.0 and recs[1]["optimal_length"] == 1
    assert recs[0]["reward"] == pytest.approx(0.3 + 0.2 - 0.02)
    assert env.observe(np.array([0])).prev_action.tolist() == [5]


# ----------------------------------------------------------------------------------------------- checkpoints
def test_checkpoints_atomic_prune_corrupt(tmp_path):
    folder = tmp_path / "ck"
    for ep in (0, 10, 20, 30):
        save_checkpoint(folder, {"episodes": ep, "model_name": "random", "model_state": {}, "model_inputs": {}})
    assert [e for e, _ in list_checkpoints(folder)] == [0, 10, 20, 30]
    assert (folder / "checkpoint-ep000000020.pt").is_file()
    assert not list(folder.glob(".*tmp"))
    prune_checkpoints(folder, 2, protect={folder / "checkpoint-ep000000000.pt"})
    assert [e for e, _ in list_checkpoints(folder)] == [0, 20, 30]
    assert load_checkpoint(folder / "checkpoint-ep000000030.pt")["episodes"] == 30
    bad = folder / "checkpoint-ep000000040.pt"
    bad.write_bytes(b"\x00not a checkpoint")
    with pytest.raises(KgtoolError, match="corrupt checkpoint"):
        load_checkpoint(bad)
    trunc = folder / "checkpoint-ep000000050.pt"
    trunc.write_bytes((folder / "checkpoint-ep000000030.pt").read_bytes()[:50])
    with pytest.raises(KgtoolError, match="corrupt checkpoint"):
        load_checkpoint(trunc)
    with pytest.raises(KgtoolError, match="not found"):
        load_checkpoint(folder / "nope.pt")


# ----------------------------------------------------------------------------------------------- runs
_cfg = tw.tiny_config


def test_train_run_artifact_reuse_and_load(tmp_path):
    from kgtool.train.runs import train

    store = ArtifactStore(tmp_path / "out")
    inputs = tw.tiny_inputs()
    r = train(store, _cfg(), inputs=inputs, progress=False)
    assert r.status == "finished" and r.episodes == 48 and r.artifact.ref == "runs/mjolnir-o/v1"
    files = {p.name for p in r.artifact.path.iterdir()}
    assert {"config.json", "manifest.json", "episodes.csv", "validation.csv", "best.json", "learning_curve.png",
            "checkpoints", "tensorboard", "state.json"} <= files
    assert not (store.root / "runs" / "mjolnir-o" / ".inprogress").exists()
    ck = [e for e, _ in list_checkpoints(r.artifact.path / "checkpoints")]
    assert 48 in ck and len(ck) <= 3
    lines = (r.artifact.path / "episodes.csv").read_text().splitlines()
    assert len(lines) == 49 and lines[0].startswith("episode,worker,room")
    assert [int(x.split(",")[0]) for x in lines[1:]] == list(range(1, 49))
    m = r.artifact.manifest
    assert m["status"] == "finished" and m["episodes_trained"] == 48 and m["selection_split"] == "val"
    assert len(m["sessions"][0]["seeds"]) == 1 and m["best"]["split"] == "val"
    assert list(r.artifact.path.joinpath("tensorboard").iterdir())
    # identical inputs and parameters: reused
    again = train(store, _cfg(), inputs=inputs, progress=False)
    assert again.reused and again.artifact.version == 1
    # the trained agent loads for evaluation and acts
    agent = load_trained_agent(store, "mjolnir-o", "best")
    assert agent.model_name == "mjolnir-o" and agent.types == tw.TYPES and not agent.model.training
    assert agent.episodes_trained in ck and agent.run.ref == "runs/mjolnir-o/v1"
    world = tw.tiny_world(1)
    obs = agent.observation_builder.build(world, [0, 5], ["Mug", "Toaster"], [6, 6])
    logits, value, state = agent.model(obs, agent.model.initial_state(2))
    assert logits.shape == (2, 6)
    last = load_trained_agent(store, "runs/mjolnir-o/v1", "last")
    assert last.episodes_trained == 48
    with pytest.raises(KgtoolError):
        load_trained_agent(store, "mjolnir-o", "checkpoint-ep000000999.pt")


def test_unfinished_run_guard_and_bad_budgets(tmp_path):
    from kgtool.train.runs import train

    store = ArtifactStore(tmp_path / "out")
    (store.root / "runs" / "mjolnir-o" / ".inprogress").mkdir(parents=True)
    with pytest.raises(KgtoolError, match="unfinished run"):
        train(store, _cfg(), inputs=tw.tiny_inputs(), progress=False)
    with pytest.raises(KgtoolError, match="episodes must be > 0"):
        _cfg(episodes=0)
    with pytest.raises(KgtoolError, match="minutes must be > 0"):
        _cfg(minutes=-1)
    with pytest.raises(KgtoolError, match="workers must be > 0"):
        _cfg(workers=0)
    with pytest.raises(KgtoolError, match="unknown model"):
        train(store, _cfg(model="nope", name="x"), inputs=tw.tiny_inputs(), progress=False)


def test_random_run_two_workers(tmp_path):
    from kgtool.train.runs import train

    store = ArtifactStore(tmp_path / "out")
    r = train(store, _cfg(model="random", episodes=16, workers=2), inputs=tw.tiny_inputs(),
              progress=False)
    assert r.status == "finished" and r.episodes == 16
    seeds = r.artifact.manifest["sessions"][0]["seeds"]
    assert len(seeds) == 2 and seeds[0] != seeds[1]


def test_one_worker_run_is_reproducible_from_its_seed(tmp_path):
    from kgtool.train.runs import train

    store = ArtifactStore(tmp_path / "out")
    finals = []
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        r = train(store, _cfg(episodes=16, name=name, seed=seed, val_episodes_per_room=0), inputs=tw.tiny_inputs(),
                  progress=False)
        finals.append(load_checkpoint(r.artifact.path / "checkpoints" / "checkpoint-ep000000016.pt")["model_state"])
    assert torch.equal(finals[0]["lstm.weight_ih"], finals[1]["lstm.weight_ih"])
    assert not torch.equal(finals[0]["lstm.weight_ih"], finals[2]["lstm.weight_ih"])
    # whole batches (the paper's way) are reproducible too, and train differently from refilled rows
    whole = train(store, _cfg(episodes=16, name="whole", seed=3, val_episodes_per_room=0, refill=False),
                  inputs=tw.tiny_inputs(), progress=False)
    assert "refill" not in whole.artifact.manifest["params"]  # recorded as the runs from before the field
    assert store.resolve("a", "runs").manifest["params"]["refill"] is True
    w = load_checkpoint(whole.artifact.path / "checkpoints" / "checkpoint-ep000000016.pt")["model_state"]
    assert not torch.equal(w["lstm.weight_ih"], finals[0]["lstm.weight_ih"])


def test_spawn_workers_update_the_shared_model(tmp_path):
    from kgtool.train.runs import train

    store = ArtifactStore(tmp_path / "out")
    r = train(store, _cfg(episodes=16, start_method="spawn", workers=1, val_episodes_per_room=0), inputs=tw.tiny_inputs(),
              progress=False)
    first = load_checkpoint(r.artifact.path / "checkpoints" / "checkpoint-ep000000000.pt")["model_state"]
    last = load_checkpoint(r.artifact.path / "checkpoints" / "checkpoint-ep000000016.pt")["model_state"]
    assert not torch.equal(first["actor.weight"], last["actor.weight"])
    assert torch.equal(first["a_hat"], last["a_hat"])  # frozen adjacency


def test_interrupted_run_never_shadows_the_finished_one(tmp_path, ctrl_c):
    """Ctrl-C of a second training of the same name leaves runs/<name>/v1 the latest; the interrupted run stays
    in .inprogress (status interrupted) and --resume finishes it into v2. (``ctrl_c``: with SIGINT ignored, as
    under ``nohup python -m pytest &``, ``interrupt_main`` did nothing and this trained 100,000 episodes.)"""
    import _thread
    import threading

    from kgtool.train.runs import train

    store = ArtifactStore(tmp_path / "out")
    inputs = tw.tiny_inputs()
    first = train(store, _cfg(episodes=16, val_episodes_per_room=0), inputs=inputs, progress=False)
    folder = store.root / "runs" / "mjolnir-o" / ".inprogress"

    def ctrl_c():
        deadline = time.monotonic() + 60
        csv_path = folder / "episodes.csv"
        while time.monotonic() < deadline and not (csv_path.is_file() and len(csv_path.read_text().splitlines()) > 9):
            time.sleep(0.05)
        _thread.interrupt_main()

    threading.Thread(target=ctrl_c, daemon=True).start()
    r = train(store, _cfg(episodes=100_000, checkpoint_every=100_000, val_episodes_per_room=0), inputs=inputs,
              progress=False)
    assert r.status == "interrupted" and r.artifact is None and r.run_dir == folder and r.episodes >= 8
    assert json.loads((folder / "state.json").read_text())["status"] == "interrupted"
    assert [e for e, _ in list_checkpoints(folder / "checkpoints")][-1] == r.episodes
    assert store.resolve("mjolnir-o", "runs") == first.artifact  # still the latest: nothing shadows it
    assert load_trained_agent(store, "mjolnir-o", "last").episodes_trained == 16
    done = train(store, TrainConfig(), resume="mjolnir-o", inputs=inputs, progress=False,
                 overrides={"episodes": r.episodes + 8})
    assert done.status == "finished" and done.artifact.ref == "runs/mjolnir-o/v2" and done.episodes == r.episodes + 8
    assert not folder.exists()
    with pytest.raises(KgtoolError, match="--finish needs --resume NAME of an unfinished run"):
        train(store, TrainConfig(), resume="mjolnir-o", inputs=inputs, progress=False, finish=True)


@pytest.mark.parametrize("where", ["building the pool", "starting the workers"])
def test_ctrl_c_before_the_first_episode_leaves_the_run_interrupted_not_running(tmp_path, monkeypatch, where):
    """Ctrl-C while the worker pool is built (a Ray start-up) or its processes start: the run ends as
    interrupted with its first checkpoint, never marked running, and --resume trains it."""
    import kgtool.train.loop as loop
    from kgtool.train.runs import train

    class Interrupted(loop.LocalWorkers):
        def __init__(self, *a, **kw):
            if where == "building the pool":
                raise KeyboardInterrupt
            super().__init__(*a, **kw)

        def start(self):
            raise KeyboardInterrupt

    store = ArtifactStore(tmp_path / "out")
    inputs = tw.tiny_inputs()
    monkeypatch.setattr(loop, "LocalWorkers", Interrupted)
    r = train(store, _cfg(episodes=16, val_episodes_per_room=0), inputs=inputs, progress=False)
    folder = store.root / "runs" / "mjolnir-o" / ".inprogress"
    state = json.loads((folder / "state.json").read_text())
    assert (r.status, r.artifact, r.episodes) == ("interrupted", None, 0)
    assert state["status"] == "interrupted" and state["sessions"][-1]["end_episode"] == 0
    assert [e for e, _ in list_checkpoints(folder / "checkpoints")] == [0]
    monkeypatch.setattr(loop, "LocalWorkers", Interrupted.__mro__[1])
    done = train(store, TrainConfig(), resume="mjolnir-o", inputs=inputs, progress=False)
    assert done.status == "finished" and done.episodes >= 16 and done.artifact.ref == "runs/mjolnir-o/v1"


def test_a_refusal_while_the_pool_is_built_marks_the_run_crashed(tmp_path, monkeypatch):
    """An error before the loop (the Ray cluster too small, say) leaves the run marked crashed, not running."""
    import kgtool.train.loop as loop
    from kgtool.train.runs import train

    def refuse(*a, **kw):
        raise KgtoolError("the Ray cluster has 1 CPUs, 2 rollout workers need 2")

    monkeypatch.setattr(loop, "LocalWorkers", refuse)
    store = ArtifactStore(tmp_path / "out")
    with pytest.raises(KgtoolError, match="the Ray cluster has 1 CPUs"):
        train(store, _cfg(episodes=16, val_episodes_per_room=0), inputs=tw.tiny_inputs(), progress=False)
    state = json.loads((store.root / "runs" / "mjolnir-o" / ".inprogress" / "state.json").read_text())
    assert state["status"] == "crashed"


_KILL_SCRIPT = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    import _train_world as tw
    from kgtool.artifacts import ArtifactStore
    from kgtool.train.config import TrainConfig
    from kgtool.train.runs import train
    cfg = TrainConfig(model="mjolnir-o", name="killme", episodes=100000, workers=1, hidden_size=16, envs_per_worker=4,
                      checkpoint_every=16, val_episodes_per_room=0)
    train(ArtifactStore({out!r}), cfg, inputs=tw.tiny_inputs(), progress=False)
""")


@pytest.mark.slow
def test_resume_after_sigkill_continues_episode_count(tmp_path, processes):
    from kgtool.train.runs import train

    out = tmp_path / "out"
    script = tmp_path / "run.py"
    script.write_text(_KILL_SCRIPT.format(tests=str(TESTS), out=str(out)))
    proc = subprocess.Popen([sys.executable, str(script)], cwd=REPO, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    processes.append(proc)
    folder = out / "runs" / "killme" / ".inprogress"
    deadline = time.time() + 60
    try:
        while time.time() < deadline:
            if any(e >= 32 for e, _ in list_checkpoints(folder / "checkpoints")):
                break
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.2)
        else:
            pytest.fail("no checkpoint within 60 s")
        time.sleep(KILL_DELAY_S)  # a moment inside the next checkpoint interval
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the training process and its worker, as a crash would
        proc.wait()
    time.sleep(0.5)
    assert folder.is_dir()
    saved = max(e for e, _ in list_checkpoints(folder / "checkpoints"))
    played = len((folder / "episodes.csv").read_text().splitlines()) - 1
    # lost: at most one checkpoint interval (+ the episodes of one rollout in flight: 4 rows x 10 steps)
    assert 0 <= played - saved <= 16 + 4 * 10
    store = ArtifactStore(out)
    r = train(store, TrainConfig(), resume="killme", inputs=tw.tiny_inputs(), progress=False,
              overrides={"episodes": saved + 8})
    assert r.status == "finished" and r.episodes == saved + 8 and r.session_episodes == 8
    rows = (r.artifact.path / "episodes.csv").read_text().splitlines()[1:]
    assert [int(x.split(",")[0]) for x in rows] == list(range(1, saved + 9))  # nothing counted twice
    sessions = r.artifact.manifest["sessions"]
    assert len(sessions) == 2 and sessions[1]["start_episode"] == saved
    assert sessions[0]["seeds"] != sessions[1]["seeds"]
    # a finished version continues into a new version and is itself left unchanged
    before = json.loads((r.artifact.path / "manifest.json").read_text())
    r2 = train(store, TrainConfig(), resume="killme", inputs=tw.tiny_inputs(), progress=False,
               overrides={"episodes": saved + 16})
    assert r2.artifact.version == r.artifact.version + 1 and r2.episodes == saved + 16
    assert r2.artifact.manifest["resumed_from"] == r.artifact.ref
    assert json.loads((r.artifact.path / "manifest.json").read_text()) == before


_DIE_WHILE_FINALIZING = textwrap.dedent("""
    import os, sys
    sys.path.insert(0, {tests!r})
    import _train_world as tw
    import kgtool.train.runs as runs
    from kgtool.artifacts import ArtifactStore
    from kgtool.train.config import TrainConfig

    real = runs.link_or_copy_run
    def then_die(*a, **k):  # killed while the run's files go into its version's build folder
        real(*a, **k)
        os._exit(9)
    runs.link_or_copy_run = then_die
    cfg = TrainConfig(model="mjolnir-o", name="killme", episodes=48, workers=1, hidden_size=16, envs_per_worker=8,
                      checkpoint_every=16, val_episodes_per_room=0)
    runs.train(ArtifactStore({out!r}), cfg, inputs=tw.tiny_inputs(), progress=False)
""")


def test_kill_while_a_finished_run_becomes_a_version_loses_nothing(tmp_path):
    """Found by benchmarks/stress_kills.py: finishing moved the run's files one by one into the version's build
    folder, so a kill in between left an unfinished run without its config or checkpoints (not resumable) and
    the trained checkpoints in a stale build folder that the next build deletes."""
    from kgtool.train.runs import train
    from kgtool.verify import verify_store

    out = tmp_path / "out"
    script = tmp_path / "run.py"
    script.write_text(_DIE_WHILE_FINALIZING.format(tests=str(TESTS), out=str(out)))
    proc = subprocess.run([sys.executable, str(script)], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 9, proc.stderr[-800:]
    store = ArtifactStore(out)
    assert store.versions("runs", "killme") == []
    folder = out / "runs" / "killme" / ".inprogress"
    assert sorted(e for e, _ in list_checkpoints(folder / "checkpoints"))[-1] == 48
    assert (folder / "config.json").is_file()
    rep = verify_store(store)
    assert rep.ok and [b.state for b in rep.builds] == ["stale"]  # the half-made version, removable
    r = train(store, TrainConfig(), resume="killme", inputs=tw.tiny_inputs(), progress=False)
    assert r.status == "finished" and r.episodes == 48 and r.session_episodes == 0
    assert [int(x.split(",")[0]) for x in (r.artifact.path / "episodes.csv").read_text().splitlines()[1:]] == \
        list(range(1, 49))
    assert not folder.exists() and verify_store(store).ok and verify_store(store).builds == []


def test_resume_after_the_version_was_made_discards_the_leftover(tmp_path):
    """A kill after the version is made but before the unfinished folder is removed: --resume sees that the version
    holds the run (same sessions), removes the leftover and continues the version instead."""
    from kgtool.train.runs import train

    store = ArtifactStore(tmp_path / "out")
    r = train(store, _cfg(name="left", episodes=16, checkpoint_every=8), inputs=tw.tiny_inputs(), progress=False)
    leftover = tmp_path / "out" / "runs" / "left" / ".inprogress"
    shutil.copytree(r.artifact.path, leftover, ignore=shutil.ignore_patterns(".kgtool-build-owner.json"))
    r2 = train(store, TrainConfig(), resume="left", inputs=tw.tiny_inputs(), progress=False,
               overrides={"episodes": 24})
    assert not leftover.exists()
    assert r2.artifact.version == 2 and r2.artifact.manifest["resumed_from"] == r.artifact.ref and r2.episodes == 24


def test_resume_corrupt_checkpoint_is_one_line(tmp_path):
    from kgtool.cli import app

    folder = tmp_path / "out" / "runs" / "broken" / ".inprogress"
    (folder / "checkpoints").mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps(_cfg(name="broken").to_dict()))
    (folder / "checkpoints" / "checkpoint-ep000000100.pt").write_bytes(b"garbage")
    res = CliRunner().invoke(app, ["train", "--resume", "broken", "--out", str(tmp_path / "out")])
    assert res.exit_code == 2
    assert "corrupt checkpoint" in res.output and "Traceback" not in res.output
    res = CliRunner().invoke(app, ["train", "--resume", "missing", "--out", str(tmp_path / "out")])
    assert res.exit_code == 2 and "no runs/missing artifact" in res.output


# ----------------------------------------------------------------------------------------------- CLI bad input
def _write_graph_and_embeddings(root: Path, graph_types, emb_types):
    store = ArtifactStore(root)
    b = store.begin("graph", "default", params={"t": list(graph_types)})
    with b as w:
        (w / "objects.txt").write_text("\n".join(graph_types) + "\n")
        v = len(graph_types)
        np.save(w / "adjacency.npy", np.eye(v, k=1, dtype=np.int64))
        np.save(w / "adjacency_weighted.npy", np.eye(v, k=1, dtype=np.int64) * 5)
    e = store.begin("embeddings", "glove", params={"t": list(emb_types)})
    with e as w:
        (w / "vocab.txt").write_text("\n".join(emb_types) + "\n")
        np.save(w / "embeddings.npy", np.ones((len(emb_types), 4), dtype=np.float32))
    return store


def test_cli_bad_inputs(tmp_path):
    from kgtool.cli import app

    out = tmp_path / "out"
    _write_graph_and_embeddings(out, ["Mug", "Toaster", "Sink"], ["Mug", "Sink", "Bread"])
    runner = CliRunner()
    res = runner.invoke(app, ["train", "--episodes", "10", "--out", str(out), "--quiet"])
    assert res.exit_code == 2
    assert "vocab.txt: 1 node type(s) of graph/default/v1 objects.txt are not in the embedding vocabulary (Toaster)" \
        in res.output
    res = runner.invoke(app, ["train", "--model", "nope", "--episodes", "10", "--out", str(out)])
    assert res.exit_code == 2 and "unknown model 'nope'" in res.output
    res = runner.invoke(app, ["train", "--episodes", "0", "--out", str(out)])
    assert res.exit_code == 2 and "episodes must be > 0" in res.output
    res = runner.invoke(app, ["train", "--minutes", "0", "--out", str(out)])
    assert res.exit_code == 2 and "minutes must be > 0" in res.output
    res = runner.invoke(app, ["train", "--rollout-steps", "0", "--no-refill", "--out", str(out)])
    assert res.exit_code == 2 and res.output.strip().splitlines() == ["error: rollout-steps must be > 0 (got 0)"]
    empty = tmp_path / "empty"
    res = runner.invoke(app, ["train", "--episodes", "5", "--out", str(empty)])
    assert res.exit_code == 2 and "no graph artifact" in res.output
    assert not (out / "runs").exists() and not (empty / "runs").exists()


def test_cli_subprocess_bad_budget(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "kgtool", "train", "--episodes", "-3", "--out", str(tmp_path)],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == ["error: --episodes must be > 0 (got -3)"]


@pytest.mark.slow
def test_cli_trains_from_artifacts_subprocess(tmp_path):
    out = tmp_path / "out"
    store = tw.tiny_store(out)
    cmd = [sys.executable, "-m", "kgtool", "train", "--episodes", "16", "--workers", "1", "--envs-per-worker", "4",
           "--val-episodes", "3", "--checkpoint-every", "8", "--out", str(out), "--quiet"]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr
    assert "finished: 16 episodes" in proc.stdout and "runs/mjolnir-o/v1" in proc.stdout
    run = store.resolve("mjolnir-o", "runs")
    m = run.manifest
    assert {(u["stage"], u["name"]) for u in m["upstream"]} == {("graph", "default"), ("embeddings", "offline"),
                                                                ("scenes", "tiny"), ("m", "kitchen")}
    assert (run.path / "learning_curve.png").stat().st_size > 1000
    agent = load_trained_agent(store, None)
    # the best checkpoint: the interval's (at 8, or a few episodes after with refilled rows) or the last
    assert set(agent.upstream) >= {"graph", "embeddings", "scenes", "m/kitchen"} and 8 <= agent.episodes_trained <= 16
    from kgtool.cli import app

    again = CliRunner().invoke(app, cmd[3:])
    assert again.exit_code == 0 and "reusing runs/mjolnir-o/v1" in again.output
    # the weighted ablation and no partial reward build from the same artifacts
    res = CliRunner().invoke(app, ["train", "--model", "mjolnir-o-w", "--no-partial-reward", "--episodes", "8", "--workers",
                              "1", "--val-episodes", "0", "--out", str(out), "--quiet", "--rooms", "kitchen"])
    assert res.exit_code == 0, res.output
    w = store.resolve("mjolnir-o-w", "runs")
    assert not [u for u in w.manifest["upstream"] if u["stage"] == "m"]  # no M needed without partial rewards
    assert w.manifest["params"]["partial_reward"] is False



@pytest.mark.slow
def test_ctrl_c_stops_cleanly_with_a_usable_checkpoint(tmp_path, processes):
    out = tmp_path / "out"
    store = tw.tiny_store(out)
    cmd = [sys.executable, "-m", "kgtool", "train", "--episodes", "100000", "--workers", "1", "--envs-per-worker", "4",
           "--val-episodes", "2", "--checkpoint-every", "1000", "--out", str(out), "--quiet", "--name", "ctrlc"]
    # SIGINT's default action in the child: with SIGINT ignored here (nohup python -m pytest &) it inherited that
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=sigint_default)
    processes.append(proc)
    csv_path = out / "runs" / "ctrlc" / ".inprogress" / "episodes.csv"
    deadline = time.time() + 90
    while time.time() < deadline and not (csv_path.is_file() and len(csv_path.read_text().splitlines()) > 20):
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "interrupted; continue with: kgtool train --resume ctrlc" in stdout
    # the interrupted run is not a version: it stays unfinished and resumable, and never shadows a finished run
    folder = out / "runs" / "ctrlc" / ".inprogress"
    state = json.loads((folder / "state.json").read_text())
    assert state["status"] == "interrupted" and store.versions("runs", "ctrlc") == []
    saved = max(e for e, _ in list_checkpoints(folder / "checkpoints"))
    rows = (folder / "episodes.csv").read_text().splitlines()[1:]
    assert saved > 16 and len(rows) == saved  # the last checkpoint holds every episode counted
    with pytest.raises(KgtoolError, match="no runs/ctrlc artifact"):
        store.resolve("ctrlc", "runs")
    # asked for explicitly, it becomes a version as it is (status interrupted), training nothing more
    from kgtool.cli import app

    res = CliRunner().invoke(app, ["train", "--resume", "ctrlc", "--finish", "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    m = store.resolve("ctrlc", "runs").manifest
    assert m["status"] == "interrupted" and m["episodes_trained"] == saved and not folder.exists()
    agent = load_trained_agent(store, "ctrlc", "last")
    assert agent.episodes_trained == saved


def test_wilson_interval_of_the_validation_sr():
    from kgtool.train.runs import wilson_interval

    lo, hi = wilson_interval(0.5, 100)  # (0.5 + 1.96^2/200) / (1 + 1.96^2/100) -/+ ...
    assert round(lo, 4) == 0.4038 and round(hi, 4) == 0.5962
    assert wilson_interval(0.0, 10) == (0.0, pytest.approx(0.27754, abs=1e-5))
    assert wilson_interval(0.3, 0) == (0.0, 1.0)


def test_the_runs_cpu_seconds_count_its_final_validation(tmp_path, monkeypatch):
    """The manifest's cpu_s was taken before the final validation, which validation.csv's last row counts."""
    import csv

    from kgtool.train import validation
    from kgtool.train.runs import train

    real = validation.evaluate_policy

    def costly(*a, **k):  # a validation that takes a measurable 0.3 CPU-seconds
        t0 = time.process_time()
        while time.process_time() - t0 < 0.3:
            pass
        return real(*a, **k)

    monkeypatch.setattr(validation, "evaluate_policy", costly)
    r = train(ArtifactStore(tmp_path / "out"), _cfg(episodes=16, name="cost", val_episodes_per_room=3),
              inputs=tw.tiny_inputs(), progress=False)
    with open(r.artifact.path / "validation.csv", newline="", encoding="utf-8") as fh:
        last = list(csv.DictReader(fh))[-1]
    assert int(last["episode"]) == 16
    assert r.artifact.manifest["cpu_s"] >= float(last["cpu_s"]) >= 0.3
    session = r.artifact.manifest["sessions"][-1]
    assert session["validation_cpu_s"] >= 0.3 and session["main_cpu_s"] >= session["validation_cpu_s"]
