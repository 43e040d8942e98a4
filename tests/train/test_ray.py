"""The Ray backend on a local Ray instance (loopback, 2 CPUs): same run artifact as the local backend, resume
across backends, a killed worker actor does not stop training, the staleness counter, the CLI."""

from __future__ import annotations

import _thread
import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install 'kgtool[ray]')")

import _train_world as tw  # noqa: E402
from kgtool.artifacts import ArtifactStore  # noqa: E402
from kgtool.train.checkpoints import list_checkpoints, load_checkpoint, load_trained_agent  # noqa: E402
from kgtool.train.config import TrainConfig  # noqa: E402
from kgtool.train.ray_connect import NAMESPACE, RayOptions  # noqa: E402

pytestmark = pytest.mark.ray
torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def local_ray():
    if ray.is_initialized():
        ray.shutdown()
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False,
             namespace=NAMESPACE)
    yield ray
    ray.shutdown()


def _cfg(**kw):
    base = dict(model="mjolnir-o", episodes=32, workers=2, hidden_size=16, envs_per_worker=8, checkpoint_every=16,
                val_episodes_per_room=3, val_max_steps=10, lr=1e-3, keep_checkpoints=2)
    base.update(kw)
    return TrainConfig(**base)


def _layout(path: Path) -> set[str]:
    return {p.name for p in path.iterdir() if p.name != "tensorboard"} | {"tensorboard"}


def _rows(path: Path) -> list[list[str]]:
    return [line.split(",") for line in path.read_text().splitlines()[1:]]


def test_ray_run_has_the_local_layout_and_resumes_on_the_local_backend(local_ray, tmp_path):
    """`kgtool train --backend ray` writes the run `--backend local` writes; the run continues on local."""
    from kgtool.cli import app
    from kgtool.train.runs import train

    out = tmp_path / "out"
    store = tw.tiny_store(out)
    res = CliRunner().invoke(app, ["train", "--backend", "ray", "--workers", "2", "--episodes", "16",
                                   "--envs-per-worker", "4", "--val-episodes", "2", "--checkpoint-every", "8",
                                   "--max-staleness", "3", "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    assert "finished: 16 episodes" in res.output and "runs/mjolnir-o/v1" in res.output
    r = store.resolve("mjolnir-o", "runs")
    # the CLI's defaults otherwise; whole batches, so that its checkpoints fall where the Ray tasks' do
    local = train(store, TrainConfig(name="local", workers=1, episodes=16, envs_per_worker=4, checkpoint_every=8,
                                     val_episodes_per_room=2, refill=False), progress=False)
    assert _layout(r.path) == _layout(local.artifact.path)
    for path in (r.path, local.artifact.path):  # the last two and the best (validation picks it)
        kept = [e for e, _ in list_checkpoints(path / "checkpoints")]
        assert kept[-2:] == [8, 16] and set(kept) <= {0, 8, 16}
    assert (r.path / "episodes.csv").read_text().splitlines()[0] == \
        (local.artifact.path / "episodes.csv").read_text().splitlines()[0]
    rows = _rows(r.path / "episodes.csv")
    assert [int(x[0]) for x in rows] == list(range(1, 17)) and {x[1] for x in rows} == {"0", "1"}  # both workers
    session = r.manifest["sessions"][0]
    assert session["backend"] == "ray" and session["ray"]["address"] == "local"
    assert session["ray"]["updates_applied"] >= 1 and session["ray"]["max_staleness"] == 3
    assert r.manifest["params"] == {**local.artifact.manifest["params"], "name": None, "workers": 2, "refill": True}
    first = load_checkpoint(r.path / "checkpoints" / "checkpoint-ep000000008.pt")
    last = load_checkpoint(r.path / "checkpoints" / "checkpoint-ep000000016.pt")
    assert not torch.equal(first["model_state"]["actor.weight"], last["model_state"]["actor.weight"])
    assert int(last["optimizer_state"]["state"][0]["step"].item()) == session["ray"]["updates_applied"]
    agent = load_trained_agent(store, "mjolnir-o", "last")  # what kgtool eval reads
    assert agent.episodes_trained == 16 and agent.run.ref == "runs/mjolnir-o/v1"
    # the Ray run continues on the local backend: optimiser state, episode count and logs carry over
    cont = train(store, _cfg(), resume="mjolnir-o", overrides={"episodes": 24, "workers": 1}, progress=False)
    assert cont.status == "finished" and cont.episodes == 24 and cont.artifact.ref == "runs/mjolnir-o/v2"
    assert [s["backend"] for s in cont.artifact.manifest["sessions"]] == ["ray", "local"]
    assert [int(x[0]) for x in _rows(cont.artifact.path / "episodes.csv")] == list(range(1, 25))
    end = load_checkpoint(cont.artifact.path / "checkpoints" / "checkpoint-ep000000024.pt")
    steps = int(end["optimizer_state"]["state"][0]["step"].item())
    assert steps > session["ray"]["updates_applied"]
    # ... and back onto Ray: the parameter server starts from the local session's weights and Adam state
    again = train(store, _cfg(), resume="mjolnir-o", overrides={"episodes": 32, "workers": 2}, progress=False,
                  backend="ray")
    assert again.episodes == 32 and again.artifact.ref == "runs/mjolnir-o/v3"
    assert [s["backend"] for s in again.artifact.manifest["sessions"]] == ["ray", "local", "ray"]
    final = load_checkpoint(again.artifact.path / "checkpoints" / "checkpoint-ep000000032.pt")
    assert int(final["optimizer_state"]["state"][0]["step"].item()) == \
        steps + again.artifact.manifest["sessions"][2]["ray"]["updates_applied"]


def _actor_names(prefix: str) -> list[str]:
    names = []
    for a in ray.util.list_named_actors(all_namespaces=True):
        name = a["name"] if isinstance(a, dict) else a
        if name.startswith(prefix):
            names.append(name)
    return sorted(names)


@pytest.mark.slow
def test_killing_workers_and_the_parameter_server_does_not_stop_training(local_ray, tmp_path, ctrl_c):
    """Worker 0's process dies (Ray restarts it), worker 1 is killed for good (the driver replaces it), then
    the parameter server is lost (recreated from the latest checkpoint); training goes on through all three.

    The run is stopped by a simulated Ctrl-C (``_thread.interrupt_main``), which needs Python's SIGINT handler
    (``ctrl_c``): in a suite started with SIGINT ignored it did nothing, and this test trained on forever."""
    from kgtool.train.runs import INPROGRESS, train

    store = ArtifactStore(tmp_path / "out")
    folder = store.root / "runs" / "killed" / INPROGRESS
    seen: dict[str, int] = {}

    def episodes() -> int:
        try:
            return max(0, len((folder / "episodes.csv").read_text().splitlines()) - 1)
        except OSError:
            return 0

    def last_checkpoint() -> int:
        found = list_checkpoints(folder / "checkpoints")
        return found[-1][0] if found else -1

    def killer():
        deadline = time.monotonic() + 600  # a loaded machine (load 8 on 2 cores) took over 240 s to train 4 episodes

        def wait(cond):
            while not cond():
                if time.monotonic() > deadline:
                    raise TimeoutError(seen)
                time.sleep(0.1)

        try:
            wait(lambda: episodes() >= 4)
            w0, w1 = _actor_names("kgtool-worker-killed-")
            ray.kill(ray.get_actor(w0, namespace=NAMESPACE), no_restart=False)
            seen["w0"] = episodes()
            wait(lambda: episodes() >= seen["w0"] + 4)
            ray.kill(ray.get_actor(w1, namespace=NAMESPACE), no_restart=True)
            seen["w1"] = episodes()
            wait(lambda: episodes() >= seen["w1"] + 4 and last_checkpoint() >= 8)
            seen["checkpoint"] = last_checkpoint()
            (ps,) = _actor_names("kgtool-ps-killed-")
            ray.kill(ray.get_actor(ps, namespace=NAMESPACE), no_restart=True)
            seen["ps"] = episodes()
            wait(lambda: episodes() >= seen["ps"] + 12)
        finally:
            _thread.interrupt_main()  # Ctrl-C: the run stops cleanly with a last checkpoint

    thread = threading.Thread(target=killer, daemon=True)
    thread.start()
    try:
        r = train(store, _cfg(name="killed", episodes=100_000, envs_per_worker=4, checkpoint_every=8,
                              keep_checkpoints=50, val_episodes_per_room=0), inputs=tw.tiny_inputs(), progress=False,
                  backend="ray")
    except KeyboardInterrupt:  # the killer gave up before the training loop ran: a failure, not the suite's end
        pytest.fail(f"interrupted before training started (killer saw {seen})")
    thread.join(timeout=30)
    assert r.status == "interrupted" and set(seen) == {"w0", "w1", "checkpoint", "ps"}, seen
    assert r.artifact is None and r.run_dir == folder  # interrupted: the run stays unfinished, resumable
    st = json.loads((folder / "state.json").read_text())["sessions"][0]["ray"]
    assert st["worker_failures"] == 2 and st["ps_restarts"] == 1, st
    assert r.episodes >= seen["ps"] + 12
    rows = _rows(folder / "episodes.csv")
    assert [int(x[0]) for x in rows] == list(range(1, r.episodes + 1))  # nothing counted twice, nothing skipped
    assert {x[1] for x in rows[seen["w1"]:]} == {"0", "1"}  # both workers (restarted, replaced) still train
    # the new server started from the latest checkpoint written before the loss, and training went on from it
    (restored,) = st["ps_restored_from"]
    ck = {e: p for e, p in list_checkpoints(folder / "checkpoints")}
    start = int(restored.split("ep")[1].split(".")[0])
    assert seen["checkpoint"] <= start <= seen["ps"] and ck[start].name == restored
    last, base = load_checkpoint(ck[r.episodes]), load_checkpoint(ck[start])
    assert not torch.equal(last["model_state"]["actor.weight"], base["model_state"]["actor.weight"])
    assert int(last["optimizer_state"]["state"][0]["step"].item()) > int(base["optimizer_state"]["state"][0]["step"].item())


def test_staleness_counter_moves_when_a_worker_is_delayed(local_ray, tmp_path):
    from kgtool.train.runs import train

    store = ArtifactStore(tmp_path / "out")
    slow = train(store, _cfg(name="slow", episodes=8, envs_per_worker=4, rollout_steps=4, val_episodes_per_room=0),
                 inputs=tw.tiny_inputs(), progress=False, backend="ray",
                 ray_options=RayOptions(max_staleness=0, push_delay_s=(0.2, 0.0)))
    st = slow.artifact.manifest["sessions"][0]["ray"]
    assert slow.status == "finished" and slow.episodes == 8
    assert st["stale_dropped"] > 0 and st["updates_applied"] > 0 and st["staleness_max"] == 0
    # the count is in the TensorBoard logs too
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(slow.artifact.path / "tensorboard"))
    acc.Reload()
    assert acc.Scalars("ray/stale_dropped")[-1].value == st["stale_dropped"]


def test_cli_subprocess_unreachable_address_leaves_nothing(tmp_path):
    out = tmp_path / "out"
    tw.tiny_store(out)
    proc = subprocess.run([sys.executable, "-m", "kgtool", "train", "--backend", "ray", "--address", "127.0.0.1:1",
                           "--episodes", "8", "--out", str(out), "--quiet"],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "error: --address 127.0.0.1:1: no Ray cluster answers there (Connection refused); start one with "
        "`ray start --head` (see docs/ray.md)"]
    assert not (out / "runs").exists()


def test_savn_adapts_inside_the_rollout_workers_and_its_meta_gradient_reaches_the_server(local_ray, tmp_path):
    """`--model savn` on Ray: each rollout actor runs SAVN's episodes with their inner SGD steps (kgtool.train.meta)
    and pushes the second-order meta-gradient; the parameter server's loss network moves, which only a gradient
    through an inner step can do (the learned loss enters nothing else), and both workers' updates are applied."""
    from _vision_fakes import build_tiny_features as _features
    from kgtool.agents.savn import K_STEPS
    from kgtool.train.runs import train

    store = tw.tiny_store(tmp_path / "out")
    _features(store, tmp_path)
    r = train(store, TrainConfig(model="savn", scenes="tiny", rooms=("kitchen",), episodes=8, workers=2,
                                 envs_per_worker=4, hidden_size=16, checkpoint_every=8, val_episodes_per_room=0,
                                 lr=1e-3), progress=False, backend="ray")
    assert r.status == "finished" and r.episodes == 8
    st = r.artifact.manifest["sessions"][0]["ray"]
    assert st["updates_applied"] == 2 and st["stale_dropped"] == 0 and st["worker_failures"] == 0  # 2 x 4 episodes
    rows = _rows(r.artifact.path / "episodes.csv")
    assert {x[1] for x in rows} == {"0", "1"}
    assert max(int(x[7]) for x in rows) > K_STEPS  # some episode acted with adapted weights (fixed seeds)
    found = dict(list_checkpoints(r.artifact.path / "checkpoints"))
    first, last = load_checkpoint(found[min(found)]), load_checkpoint(found[8])
    assert min(found) == 0
    for key in ("loss_net.ll_conv1.weight", "loss_net.ll_conv2.weight", "lstm.weight_ih", "actor.weight"):
        assert not torch.equal(first["model_state"][key], last["model_state"][key]), key
    assert int(last["optimizer_state"]["state"][0]["step"].item()) == 2
