"""eval --graph-controls: the degree-preserving rewiring, a model rebuilt with another graph, exact paired
differences for a model that reads its graph and one that ignores it, and the CLI's report section."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from eval_helpers import DONE, MA, TYPES, FakeSceneSet, corridor_scene, make_run, scripted
from kgtool.agents.mjolnir import normalize_adjacency
from kgtool.agents.registry import MODELS, register_model
from kgtool.artifacts import ArtifactStore
from kgtool.cli import app
from kgtool.evaluate.config import EvalConfig
from kgtool.evaluate.episodes import Episode
from kgtool.evaluate.graph_controls import control_models, graph_control_blocks, graph_control_rows, with_graph
from kgtool.evaluate.models import EvalModel
from kgtool.evaluate.runner import run_all
from kgtool.graph.controls import control_adjacency, rewire_degree_preserving
from kgtool.train.checkpoints import load_checkpoint, save_checkpoint
from kgtool.vocab import MJOLNIR_OBJECT_TYPES

START = "0.00|0.00|0|0"
runner = CliRunner()


# ----- the rewiring -----
def degrees(a: np.ndarray) -> tuple[list[int], list[int], list[int]]:
    off = (a != 0) & ~np.eye(len(a), dtype=bool)
    return off.sum(1).tolist(), off.sum(0).tolist(), np.diag(a).tolist()


def test_rewiring_keeps_every_degree_and_self_loop_and_follows_its_seed():
    rng = np.random.default_rng(3)
    a = (rng.random((12, 12)) < 0.3).astype(np.int64)
    r = rewire_degree_preserving(a, seed=7)
    assert degrees(r) == degrees(a)
    assert r.sum() == a.sum() and set(np.unique(r)) <= {0, 1}
    assert (r != a).sum() > 0.5 * (a != 0).sum()  # most edges moved
    assert np.array_equal(r, rewire_degree_preserving(a, seed=7))
    assert not np.array_equal(r, rewire_degree_preserving(a, seed=8))


def test_rewiring_by_hand_two_edges():
    a = np.zeros((4, 4), dtype=np.int64)
    a[0, 1] = a[2, 3] = 1
    # the only swap is 0->1, 2->3 <-> 0->3, 2->1; 2 edges x 1 swap each = 2 swaps, back where it began
    assert np.array_equal(rewire_degree_preserving(a, seed=0, swaps_per_edge=1), a)
    swapped = np.zeros_like(a)
    swapped[0, 3] = swapped[2, 1] = 1
    assert np.array_equal(rewire_degree_preserving(swapped, seed=0, swaps_per_edge=1), swapped)
    # a swap that would make a self-loop (0->1, 1->0 -> 0->0, 1->1) never happens
    b = np.zeros((2, 2), dtype=np.int64)
    b[0, 1] = b[1, 0] = 1
    assert np.array_equal(rewire_degree_preserving(b, seed=0), b)


def test_weights_travel_with_their_edges():
    w = np.zeros((4, 4))
    w[0, 1], w[2, 3], w[1, 1] = 5.0, 2.0, 9.0
    r = rewire_degree_preserving(w, seed=0, swaps_per_edge=1)  # two swaps: back to the start
    assert np.array_equal(r, w)
    r3 = rewire_degree_preserving(np.where(w == 9.0, 0, w), seed=0, swaps_per_edge=1)
    assert sorted(r3[r3 != 0].tolist()) == [2.0, 5.0]
    assert np.array_equal(control_adjacency(w, "empty", 0), np.zeros((4, 4)))
    with pytest.raises(ValueError, match="unknown graph control 'full'"):
        control_adjacency(w, "full", 0)


# ----- the model rebuilt with another graph -----
def mjolnir_checkpoint(tmp_path: Path, train_adjacency: bool = False) -> Path:
    rng = np.random.default_rng(0)
    v = len(TYPES)
    adj = (rng.random((v, v)) < 0.5).astype(np.int64)
    wv = rng.normal(size=(v, 8)).astype(np.float32)
    inputs = {"types": TYPES, "adjacency": adj, "adjacency_weighted": adj * 3, "word_vectors": wv,
              "hidden_size": 16, "dropout": 0.0, "train_adjacency": train_adjacency}
    torch.manual_seed(1)
    model = MODELS["mjolnir-o"](**inputs)
    with torch.no_grad():
        model.W0.weight.add_(1.0)  # "trained": not what a fresh model from any seed holds
        if train_adjacency:
            model.a_hat.mul_(2.0)
    return save_checkpoint(tmp_path / "checkpoints", {
        "model_name": "mjolnir-o", "model_state": model.state_dict(), "optimizer_state": None, "episodes": 20,
        "frames": 400, "config": {}, "model_inputs": inputs, "observation": {"types": list(TYPES),
                                                                            "word_vectors": wv},
        "validation": None})


@pytest.mark.parametrize("train_adjacency", [False, True])
def test_with_graph_replaces_only_what_the_adjacency_makes(tmp_path, train_adjacency):
    data = load_checkpoint(mjolnir_checkpoint(tmp_path, train_adjacency))
    empty = np.zeros((len(TYPES), len(TYPES)), dtype=np.int64)
    model = with_graph(data, {"adjacency": empty, "adjacency_weighted": empty})
    state = model.state_dict()
    for key, value in data["model_state"].items():
        if key in ("a_hat", "a_wv"):
            assert torch.equal(state[key], torch.zeros_like(value)), key
        else:
            assert torch.equal(state[key], value), key  # every trained weight kept
    own = with_graph(data, {})
    assert all(torch.equal(own.state_dict()[k], v) for k, v in data["model_state"].items())
    ring = np.roll(np.eye(len(TYPES), dtype=np.int64), 1, axis=1)
    ringed = with_graph(data, {"adjacency": ring}).state_dict()
    assert torch.allclose(ringed["a_hat"], torch.from_numpy(normalize_adjacency(ring)))


# ----- exact paired differences -----
class GraphGate(torch.nn.Module):
    """Walks to the corridor's target (MoveAhead, MoveAhead, Done) when its graph has an edge, else says Done at
    once; ``ignore=True`` always walks. Its adjacency is a buffer built from its input, as MJOLNIR-o's Â."""

    def __init__(self, adjacency, ignore: bool):
        super().__init__()
        self.register_buffer("a_hat", torch.as_tensor(np.asarray(adjacency), dtype=torch.float32))
        self.ignore = ignore

    def initial_state(self, batch):
        return torch.zeros(batch, dtype=torch.int64)

    def forward(self, obs, state):
        walk = self.ignore or bool(self.a_hat.sum() > 0)
        plan = torch.tensor([MA, MA, DONE] if walk else [DONE])
        action = plan[torch.clamp(state, max=len(plan) - 1)]
        logits = torch.full((obs.batch_size, 6), -1e9)
        logits[torch.arange(obs.batch_size), action] = 0.0
        return logits, torch.zeros(obs.batch_size, 1), state + 1


@pytest.fixture
def gate_models():
    """The two GraphGate models, registered for the test only (the registry is global)."""
    names = {"test-graph-gate": False, "test-graph-ignored": True}
    for name, ignore in names.items():
        register_model(name, graph_input="adjacency")(
            lambda *, adjacency=None, _ignore=ignore, **_: GraphGate(adjacency, _ignore))
    yield
    for name in names:
        MODELS.pop(name, None)


def gate_model(tmp_path: Path, name: str):
    adj = np.zeros((len(TYPES), len(TYPES)), dtype=np.int64)
    adj[0, 1] = adj[2, 3] = adj[1, 4] = 1
    inputs = {"types": TYPES, "adjacency": adj, "adjacency_weighted": adj}
    path = save_checkpoint(tmp_path / name / "checkpoints", {
        "model_name": name, "model_state": MODELS[name](**inputs).state_dict(), "optimizer_state": None,
        "episodes": 1, "frames": 1, "config": {}, "model_inputs": inputs, "observation": None, "validation": None})
    builder = scripted([DONE]).builder
    return EvalModel(name, name, MODELS[name](**inputs).eval(), builder, TYPES,
                     run=SimpleNamespace(ref=f"runs/{name}"), checkpoint=path)


def test_a_model_that_reads_its_graph_and_one_that_ignores_it(tmp_path, gate_models):
    sset = FakeSceneSet([corridor_scene(21), corridor_scene(22)])
    eps = [Episode(f"k-{i}", "kitchen", 21 + i % 2, "Mug", START, 3) for i in range(6)]
    models = [gate_model(tmp_path, "test-graph-gate"), gate_model(tmp_path, "test-graph-ignored"),
              scripted([MA, MA, DONE], label="no graph")]
    cfg = EvalConfig(seeds=2, workers=1, max_steps=30, bootstrap=200)
    controlled = control_models(models, seed=0)
    assert [(m.label, control, c.label) for m, control, c in controlled] == [
        ("test-graph-gate", "rewired", "test-graph-gate [rewired]"),
        ("test-graph-gate", "empty", "test-graph-gate [empty]"),
        ("test-graph-ignored", "rewired", "test-graph-ignored [rewired]"),
        ("test-graph-ignored", "empty", "test-graph-ignored [empty]")]  # the scripted model has no graph
    own = run_all(models, eps, sset, cfg)["sampled"]
    ctrl = run_all([c for _, _, c in controlled], eps, sset, cfg)["sampled"]
    rows = graph_control_rows([t.result for t in own + ctrl], controlled, cfg.bootstrap, cfg.seed)
    gate, ignored = rows["test-graph-gate"], rows["test-graph-ignored"]
    # the gate walks with its own and the rewired graph (edges remain), stops at once with none
    assert gate["own"] == {"SR L>=1": 100.0, "SPL L>=1": 100.0}
    assert gate["rewired"] == {"SR L>=1": 100.0, "SPL L>=1": 100.0}
    assert gate["empty"] == {"SR L>=1": 0.0, "SPL L>=1": 0.0}
    assert gate["own_minus_rewired"] == [0.0, 0.0, 0.0]
    assert gate["own_minus_empty"] == [100.0, 100.0, 100.0]
    assert gate["episodes_changed"] == {"rewired": 0, "empty": 12} and gate["runs_compared"] == 12
    assert ignored["own_minus_rewired"] == [0.0, 0.0, 0.0] and ignored["own_minus_empty"] == [0.0, 0.0, 0.0]
    assert ignored["episodes_changed"] == {"rewired": 0, "empty": 0}
    blocks = graph_control_blocks(rows, "sampled", seed=0)
    assert blocks[0] == ("h2", "What the graph buys (stop: sampled)")
    assert blocks[1][2][0] == ["test-graph-gate", "100.0 / 100.0", "100.0 / 100.0", "0.0 / 0.0",
                               "+0.0 [+0.0, +0.0]", "+100.0 [+100.0, +100.0]", "0 / 12 of 12"]
    assert graph_control_blocks({}, "sampled", 0) == []


# ----- the CLI -----
@pytest.fixture(scope="module")
def store_dir(tmp_path_factory) -> Path:
    from kgtool.scenes.config import GenerateConfig
    from kgtool.scenes.store import generate_builtin

    root = tmp_path_factory.mktemp("graphcontrols") / "outputs"
    store = ArtifactStore(root)
    generate_builtin(store, GenerateConfig(floorplans=(21,), name="small"))
    make_run(store, "tiny", MJOLNIR_OBJECT_TYPES)
    res = runner.invoke(app, ["episodes", "--out", str(root), "--per-room", "4", "--rooms", "kitchen"])
    assert res.exit_code == 0, res.output
    return root


def test_eval_graph_controls_through_the_cli(store_dir):
    args = ["eval", "--out", str(store_dir), "--run", "tiny", "--random", "--workers", "1", "--bootstrap", "100",
            "--name", "controls", "--graph-controls", "--graph-control-seed", "5"]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    folder = ArtifactStore(store_dir).resolve("controls", "eval").path
    results = json.loads((folder / "results.json").read_text())
    entry = results["graph_controls"]["tiny"]
    assert set(entry) == {"own", "rewired", "empty", "own_minus_rewired", "own_minus_empty", "episodes_changed",
                          "runs_compared"}
    assert entry["own"]["SR L>=1"] == results["table1"]["tiny"]["SR L>=1"]
    assert len(entry["own_minus_empty"]) == 3 and entry["runs_compared"] == 4
    assert "Random" not in results["graph_controls"]
    md = (folder / "report.md").read_text()
    assert "## What the graph buys (stop: sampled)" in md and "rewiring (seed 5:" in md
    line = next(ln for ln in res.output.splitlines() if ln.startswith("  graph controls: tiny: own graph SR "))
    assert "minus rewired" in line and "minus empty" in line
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["params"]["graph_controls"] is True and manifest["params"]["graph_control_seed"] == 5
    with open(folder / "graph_controls.csv", newline="") as fh:  # the controls' episodes, for the page's pooling
        rows = list(csv.DictReader(fh))
    assert sorted({r["model"] for r in rows}) == ["tiny [empty]", "tiny [rewired]"] and len(rows) == 8
    empty_sr = 100 * sum(r["success"] == "True" for r in rows if r["model"] == "tiny [empty]") / 4
    assert empty_sr == entry["empty"]["SR L>=1"]
    tiny = next(m for m in results["models"] if m["label"] == "tiny")
    assert "budget_episodes" in tiny and "budget_minutes" in tiny  # what the page groups budgets by


def test_without_controls_the_fingerprint_is_as_before(store_dir):
    res = runner.invoke(app, ["eval", "--out", str(store_dir), "--run", "tiny", "--workers", "1", "--bootstrap",
                              "100", "--name", "plain"])
    assert res.exit_code == 0, res.output
    folder = ArtifactStore(store_dir).resolve("plain", "eval").path
    params = json.loads((folder / "manifest.json").read_text())["params"]
    assert "graph_controls" not in params and "graph_control_seed" not in params
    assert "graph_controls" not in json.loads((folder / "results.json").read_text())
    assert not (folder / "graph_controls.csv").exists()
    assert "What the graph buys" not in (folder / "report.md").read_text()


def test_a_negative_rewiring_seed_is_one_line(store_dir):
    res = runner.invoke(app, ["eval", "--out", str(store_dir), "--run", "tiny", "--graph-controls",
                              "--graph-control-seed", "-1", "--name", "bad"])
    assert res.exit_code == 2
    assert res.output.strip() == "error: --graph-control-seed must be 0 or more, got -1"
