"""The Ray backend's pieces that need no Ray cluster: the parameter server's update and staleness rule (the
actor class is a plain class), option checks, and the CLI's answers without the ray extra."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

import _train_world as tw
from kgtool.errors import KgtoolError
from kgtool.train.pool import Diverged, WorkerError
from kgtool.train.ray_actors import VERSION_STRIDE, ParameterServer
from kgtool.train.ray_connect import RayOptions, backend_options, require_ray

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[2]


def _model_inputs():
    return tw.tiny_inputs().model_inputs(False, 16, 0.0)


def _ps(max_staleness: int, incarnation: int = 0, lr: float = 1e-3):
    from kgtool.agents.registry import make_model

    torch.manual_seed(0)
    model = make_model("mjolnir-o", **_model_inputs())
    return model, ParameterServer("mjolnir-o", _model_inputs(), model.state_dict(), None, lr, True, max_staleness,
                                  incarnation)


def _ones(ps: ParameterServer):
    return [None if not p.requires_grad else torch.ones_like(p).numpy() for p in ps.params]


def test_parameter_server_applies_adam_and_hands_out_versions():
    model, ps = _ps(max_staleness=1)
    weights, version = ps.get_weights()
    assert version == 0 and set(weights) == set(model.state_dict())
    assert all(torch.equal(torch.from_numpy(weights[k]), v) for k, v in model.state_dict().items())
    assert ps.get_weights(0) == (None, 0)  # the caller has this version: nothing is sent
    before = {k: v.clone() for k, v in model.state_dict().items()}
    assert ps.apply_gradients(_ones(ps), 0) == 1
    w1, v1 = ps.get_weights(0)
    assert v1 == 1
    # first Adam step with gradient 1: m_hat = 1, v_hat = 1 -> every trained weight moves by -lr / (1 + eps)
    step = torch.from_numpy(w1["actor.weight"]) - before["actor.weight"]
    assert torch.allclose(step, torch.full_like(step, -1e-3 / (1 + 1e-8)), atol=1e-9, rtol=0)
    assert torch.equal(torch.from_numpy(w1["a_hat"]), before["a_hat"])  # frozen: no gradient, unchanged
    # the same step through the local backend's SharedAdam gives the same weights, bit for bit
    from kgtool.train.a3c import SharedAdam

    opt = SharedAdam(model.parameters(), lr=1e-3, amsgrad=True)
    for p in model.parameters():
        p.grad = torch.ones_like(p) if p.requires_grad else None
    opt.step()
    assert all(torch.equal(torch.from_numpy(w1[k]), v) for k, v in model.state_dict().items())
    state, opt_state, version = ps.get_state()
    assert version == 1 and int(opt_state["state"][0]["step"].item()) == 1 and torch.equal(state["actor.bias"],
                                                                                           model.actor.bias)


def test_parameter_server_drops_stale_gradients_and_counts_them():
    _, ps = _ps(max_staleness=1)
    g = _ones(ps)
    assert ps.apply_gradients(g, 0) == 1  # staleness 0
    assert ps.apply_gradients(g, 0) == 2  # staleness 1 <= 1: applied
    assert ps.apply_gradients(g, 0) == 2  # staleness 2 > 1: dropped, version unchanged
    assert ps.apply_gradients(g, 7) == 2  # a version this server never had: dropped
    s = ps.stats()
    assert (s["applied"], s["dropped"], s["staleness_max"], s["staleness_mean"]) == (2, 2, 1, 0.5)
    _, strict = _ps(max_staleness=0)
    assert strict.apply_gradients(_ones(strict), 0) == 1 and strict.apply_gradients(_ones(strict), 0) == 1
    assert strict.stats()["dropped"] == 1


def test_recreated_parameter_server_drops_gradients_of_the_lost_one():
    _, ps = _ps(max_staleness=10, incarnation=1)
    assert ps.get_weights()[1] == VERSION_STRIDE
    assert ps.apply_gradients(_ones(ps), 5) == VERSION_STRIDE and ps.stats()["dropped"] == 1
    assert ps.apply_gradients(_ones(ps), VERSION_STRIDE) == VERSION_STRIDE + 1


def test_options_are_checked():
    assert RayOptions().staleness_limit(3) == 6 and RayOptions(max_staleness=0).staleness_limit(3) == 0
    for address in ("auto", "10.0.0.5:6379", "head.cluster:6379", "ray://head:10001"):
        assert RayOptions(address=address).address == address
    with pytest.raises(KgtoolError, match="--address must be auto, HOST:PORT"):
        RayOptions(address="10.0.0.5")
    with pytest.raises(KgtoolError, match="--max-staleness must be >= 0"):
        RayOptions(max_staleness=-1)
    with pytest.raises(KgtoolError, match="--backend must be local or ray"):
        backend_options("spark")
    with pytest.raises(KgtoolError, match="apply to --backend ray only"):
        backend_options("local", address="auto")
    assert backend_options("local") is None


def test_without_ray_backend_ray_says_how_to_install(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError, as without the extra
    with pytest.raises(KgtoolError, match=r"pip install 'kgtool\[ray\]'"):
        require_ray()
    from kgtool.cli import app

    res = CliRunner().invoke(app, ["train", "--backend", "ray", "--out", str(tmp_path)])
    assert res.exit_code == 2
    assert res.output.strip().splitlines() == [
        "error: --backend ray needs Ray, which is not installed: pip install 'kgtool[ray]'  (or: pip install "
        "'ray>=2.9')"]
    assert not (tmp_path / "runs").exists()


def test_cli_bad_backend_options(tmp_path):
    from kgtool.cli import app

    runner = CliRunner()
    for args, text in ((["--backend", "spark"], "--backend must be local or ray (got 'spark')"),
                       (["--address", "auto"], "--address and --max-staleness apply to --backend ray only"),
                       (["--max-staleness", "3"], "--address and --max-staleness apply to --backend ray only")):
        res = runner.invoke(app, ["train", *args, "--out", str(tmp_path)])
        assert res.exit_code == 2 and res.output.strip().splitlines() == [f"error: {text}"], res.output


def test_cli_subprocess_without_ray(tmp_path):
    code = "import sys; sys.modules['ray'] = None; sys.argv[0] = 'kgtool'; from kgtool.cli import main; main()"
    proc = subprocess.run([sys.executable, "-c", code, "train", "--backend", "ray", "--workers", "2", "--out",
                           str(tmp_path)], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].startswith("error: --backend ray needs Ray, which is not installed")
    assert "Traceback" not in proc.stderr


class _FakeRay:
    """Just what ``RayWorkers._collect`` touches: ``exceptions`` and a ``get`` that raises the task's error."""

    class exceptions:  # mirrors ray.exceptions
        class RayActorError(Exception):
            pass

        class RayTaskError(Exception):
            def __init__(self, cause):
                super().__init__(str(cause))
                self.cause = cause

    def __init__(self, cause: BaseException):
        self.cause = cause

    def get(self, ref):
        raise self.exceptions.RayTaskError(self.cause)


def _collecting(cause: BaseException):
    from collections import deque

    from kgtool.train.ray_backend import RayWorkers

    pool = object.__new__(RayWorkers)  # no cluster: only the state _collect reads and writes
    pool.ray, pool.pending, pool.idle, pool.out, pool._stop = _FakeRay(cause), {"ref": (1, 8, 0)}, set(), deque(), False
    pool._collect("ref")
    return pool


def test_a_workers_divergence_reaches_the_main_process_as_its_own_message():
    from kgtool.train.guards import NonFiniteWeights

    pool = _collecting(NonFiniteWeights("training diverged: 20 updates in a row had a non-finite gradient"))
    assert list(pool.out) == [Diverged(1, "training diverged: 20 updates in a row had a non-finite gradient")]
    assert pool._stop and pool.idle == {1}


def test_a_workers_other_error_stays_an_error_of_one_line():
    pool = _collecting(ValueError("bad value\nsecond line"))
    assert list(pool.out) == [WorkerError(1, "ValueError: bad value")]
