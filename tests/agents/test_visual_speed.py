"""The visual models' speed-ups compute what they replace: the deferred weight gradient, the LSTM cell, the
memory-mapped feature cache, and the bfloat16 option of Scene Priors' GCN."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from kgtool.agents.fastops import deferred_linear, lowp_linear, lstm_cell
from kgtool.errors import KgtoolError

torch.set_num_threads(1)


def test_deferred_linear_hand_computed():
    """Two uses of one weight in one backward pass: the gradient is the sum of both outer products, written
    once at the end; the input gradient is the plain one."""
    w = torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], requires_grad=True)
    x1 = torch.tensor([[1.0, 2.0]], requires_grad=True)
    x2 = torch.tensor([[3.0, -1.0]])
    y1 = deferred_linear(x1, w)
    assert y1.tolist() == [[1.0, 2.0, 3.0]]
    y2 = deferred_linear(x2, w)
    (y1.sum() + 2 * y2.sum()).backward()
    # d/dW of sum(W x1) + 2 sum(W x2) = 1 x1^T + 2 x2^T per row = [1+6, 2-2] = [7, 0]
    assert w.grad.tolist() == [[7.0, 0.0], [7.0, 0.0], [7.0, 0.0]]
    assert x1.grad.tolist() == [[2.0, 2.0]]  # column sums of W
    # a second backward pass accumulates, as autograd does
    deferred_linear(x2, w).sum().backward()
    assert w.grad.tolist() == [[10.0, -1.0], [10.0, -1.0], [10.0, -1.0]]


def test_lstm_cell_equals_torch_lstmcell_with_gradients():
    torch.manual_seed(0)
    cell = torch.nn.LSTMCell(5, 3)
    xs = [torch.randn(4, 5) for _ in range(3)]

    def run(step):
        cell.zero_grad()
        h = c = torch.zeros(4, 3)
        total = 0.0
        for x in xs:
            h, c = step(x, (h, c))
            total = total + (h * torch.arange(3.0)).sum() + c.sum()
        total.backward()
        return h.detach(), {k: p.grad.clone() for k, p in cell.named_parameters()}

    h_ref, g_ref = run(lambda x, s: cell(x, s))
    h_new, g_new = run(lambda x, s: lstm_cell(x, s, cell))
    assert torch.allclose(h_ref, h_new, atol=1e-6)
    for k in g_ref:
        assert torch.allclose(g_ref[k], g_new[k], atol=1e-5), k


def test_lowp_linear_is_close_to_float32():
    torch.manual_seed(0)
    x, w, b = torch.randn(6, 64), torch.randn(32, 64) / 8, torch.randn(32)
    exact = torch.nn.functional.linear(x, w, b)
    approx = lowp_linear(x, w, b)
    assert approx.dtype == torch.float32
    assert (approx - exact).abs().max().item() < 0.05 and not torch.equal(approx, exact)


def test_scene_gcn_bfloat16_close_to_float32():
    from kgtool.agents.visual import SceneGCN

    torch.manual_seed(0)
    v = 6
    adj = torch.rand(v, v)
    args = (torch.randn(v, 8), adj / adj.sum(1, keepdim=True), torch.randn(4, 512), torch.randn(4))
    a32 = SceneGCN(*args, class_activation="sigmoid", node_dim=16, hidden=32)
    a16 = SceneGCN(*args, class_activation="sigmoid", node_dim=16, hidden=32, precision="bfloat16")
    a16.load_state_dict(a32.state_dict())
    f = torch.randn(3, 512, 7, 7)
    assert (a32(f) - a16(f)).abs().max().item() < 0.05
    with pytest.raises(ValueError, match="precision must be float32 or bfloat16"):
        SceneGCN(*args, precision="float8")


def test_memmap_cache_equals_hdf5_and_is_reused(tmp_path):
    """features/<name>/vN's HDF5 file -> <store>/.cache/features/<name>/vN/FloorPlan1.npy, same values (the
    artifact's dtype), reused on the next open; another world's states are refused in one line."""
    import os

    from kgtool.artifacts import ArtifactStore
    from kgtool.vision.feature_cache import MemmapFeatureFile, cache_path
    from kgtool.vision.feature_set import FeatureSet
    from kgtool.vision.savn_io import SavnFeatureFile, SavnWriter

    store = ArtifactStore(tmp_path / "out")
    states = ["0.00|0.00|0|0", "0.25|0.00|0|0", "0.50|0.00|90|30"]
    maps = np.random.default_rng(0).standard_normal((3, 512, 7, 7)).astype(np.float16)
    with store.begin("features", "tiny", params={"x": 1}) as work:
        with SavnWriter(work / "FloorPlan1" / "resnet18_featuremap.hdf5", (512, 7, 7), "float16") as w:
            w.write(list(reversed(states)), maps[::-1])  # file order is not the world's order
        (work / "encoder.json").write_text("{}")
    art = store.resolve("tiny", "features")

    class W:
        def __init__(self, s):
            self.states = s

    fs = FeatureSet(art)
    mf = fs.for_world(1, W(states))
    assert isinstance(mf, MemmapFeatureFile)
    cache = cache_path(art.path, 1)
    assert cache == (tmp_path / "out" / ".cache" / "features" / "tiny" / "v1" / "FloorPlan1.npy").resolve()
    assert np.load(cache, mmap_mode="r").dtype == np.float16
    assert np.array_equal(mf.numpy([2, 0]), maps[[2, 0]].astype(np.float32))
    out = np.zeros((2, 512, 7, 7), dtype=np.float32)
    mf.gather_into(out, [1, 1])
    assert np.array_equal(out, maps[[1, 1]].astype(np.float32))
    h5 = SavnFeatureFile(fs.path(1), states)
    assert np.array_equal(h5.numpy([0, 1, 2]), mf.numpy([0, 1, 2]))
    mtime = os.path.getmtime(cache)
    again = FeatureSet(art).for_world(1, W(states))
    assert os.path.getmtime(cache) == mtime and np.array_equal(again.numpy([1]), mf.numpy([1]))
    with pytest.raises(KgtoolError, match=r"state keys do not match the scene's states \(1 of the scene's 3"):
        FeatureSet(art).for_world(1, W(states[:2] + ["9.00|9.00|0|0"]))
    # the pickled file (spawned workers) carries no data and maps the same file again
    import pickle

    clone = pickle.loads(pickle.dumps(mf))
    assert clone._array is None and np.array_equal(clone.numpy([0]), mf.numpy([0]))


def test_deferred_linear_leaves_grad_alone_under_autograd_grad():
    """torch.autograd.grad with respect to the input (SAVN's inner step) writes no weight gradient."""
    w = torch.tensor([[2.0, 0.0], [0.0, 3.0]], requires_grad=True)
    x = torch.tensor([[1.0, 1.0]], requires_grad=True)
    (gx,) = torch.autograd.grad(deferred_linear(x, w).sum(), [x], create_graph=True)
    assert gx.tolist() == [[2.0, 3.0]] and w.grad is None
    (gx * torch.tensor([[1.0, 2.0]])).sum().backward()  # second order: d/dW of sum_j c_j sum_i W_ij = c
    assert w.grad.tolist() == [[1.0, 2.0], [1.0, 2.0]]


@pytest.mark.parametrize("name", ["baseline", "mjolnir-r", "scene-priors"])
def test_visual_forward_sequence_equals_stepwise(name):
    """The trainer's learning pass (every step of a rollout at once) gives the logits and values of the
    acting steps, with the same dropout masks; row 1 ends after the second step."""
    from kgtool.agents.base import ObsBatch
    from kgtool.agents.registry import make_model
    from kgtool.train.a3c import cat_obs

    torch.manual_seed(0)
    v = 6
    adj = (torch.rand(v, v) > 0.5).long().numpy()
    model = make_model(name, adjacency=adj, word_vectors=np.random.default_rng(0).standard_normal((v, 4)),
                       class_head={"weight": np.ones((3, 512), np.float32) / 512, "bias": np.zeros(3, np.float32),
                                   "activation": "sigmoid"}, hidden_size=8).train()
    g = torch.Generator().manual_seed(3)
    rows_per_step = [torch.tensor([0, 1]), torch.tensor([0, 1]), torch.tensor([0])]
    state = model.initial_state(2)
    state0 = (state[0].clone(), state[1].clone())
    steps, logits_ref, values_ref = [], [], []
    for rows in rows_per_step:
        k = len(rows)
        obs = ObsBatch(torch.rand(k, v, 5, generator=g), torch.tensor([1, 2])[rows], torch.tensor([6, 3])[rows],
                       features=torch.rand(k, 512, 7, 7, generator=g),
                       dropout_mask=(torch.rand(k, model.lstm_input_size, generator=g) > 0.25).float() / 0.75)
        sub = tuple(s[rows] for s in state)
        logits, value, new = model(obs, sub)
        state = tuple(s.index_copy(0, rows, n) for s, n in zip(state, new))
        steps.append(obs)
        logits_ref.append(logits)
        values_ref.append(value.squeeze(1))
    valid = torch.tensor([[True, True], [True, True], [True, False]])
    logits, values = model.forward_sequence(cat_obs(steps), valid, state0)
    assert torch.allclose(logits, torch.cat(logits_ref), atol=1e-5)
    assert torch.allclose(values, torch.cat(values_ref), atol=1e-5)


def _structured_adjacency() -> torch.Tensor:
    """9 nodes: 3 and 4 hang off the same nodes as 2 (equal rows), 8 is isolated (a zero row and column), and
    row 7 = row 5 + row 6, so the normalised matrix has 6 distinct rows and rank 5."""
    from kgtool.agents.mjolnir import normalize_adjacency

    a = np.zeros((9, 9))
    for s, o in [(0, 1), (1, 0), (0, 5), (5, 0), (2, 0), (2, 1), (3, 0), (3, 1), (4, 0), (4, 1), (5, 6), (6, 5),
                 (0, 6), (1, 7)]:
        a[o, s] = 1.0  # normalize_adjacency transposes: node o aggregates from subject s
    return torch.from_numpy(normalize_adjacency(a))


def test_adjacency_plan_is_exact_on_a_hand_built_graph():
    from kgtool.agents.graph_plan import plan_adjacency

    a = _structured_adjacency()
    plan = plan_adjacency(a)
    assert plan.distinct == len({tuple(r) for r in a.tolist()}) and plan.rank == torch.linalg.matrix_rank(a).item()
    assert plan.rank < plan.distinct < a.shape[0]
    group = [next(i for i, r in enumerate(plan.rows.tolist()) if r == row) for row in a.tolist()]
    p = torch.zeros(a.shape[0], plan.distinct)
    p[range(a.shape[0]), group] = 1.0
    assert torch.allclose(plan.left @ plan.right, plan.rows @ p, atol=1e-6)
    assert torch.allclose(plan.spread, a @ p) and torch.equal(plan.row_sums, plan.rows.sum(1))


@pytest.mark.parametrize("adjacency", ["structured", "dense"])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_scene_gcn_equals_the_plain_computation_with_gradients(adjacency, dtype):
    """The restructured GCN (distinct rows, rank-r aggregation, node-major products, the per-rollout word
    term, repeated frames once) gives the plain computation's output and every parameter's gradient: to
    1e-10 in float64 (the same function) and to 1e-5 of each tensor's scale in float32 (rounding), on a
    graph with equal rows, an isolated node and rank 5 of 9, and on a dense full-rank one, with a batch
    that repeats two frames; reloading other adjacency values replans."""
    from kgtool.agents.visual import SceneGCN

    torch.manual_seed(0)
    a = _structured_adjacency() if adjacency == "structured" else torch.rand(9, 9)
    gcn = SceneGCN(torch.randn(9, 8), a, torch.randn(4, 512), torch.randn(4), class_activation="sigmoid",
                   node_dim=16, hidden=32).to(dtype)
    with torch.no_grad():
        for p in gcn.parameters():  # biases large enough that the ReLUs cut both ways
            p.add_(0.3 * torch.randn_like(p))
    f = torch.randn(5, 512, 7, 7, dtype=dtype)
    f = torch.cat([f, f[[3, 0]]])  # a revisited state: equal frames in one batch
    w = torch.randn(7, 512, dtype=dtype)
    tol = 1e-10 if dtype == torch.float64 else 1e-5

    def close(x, y):
        return (x - y).abs().max().item() <= tol * max(1.0, y.abs().max().item())

    def run(fn):
        gcn.zero_grad()
        out = fn(f)
        (out * w).sum().backward()
        return out.detach(), {k: p.grad.clone() for k, p in gcn.named_parameters()}

    ref, g_ref = run(gcn.forward_reference)
    assert 0 < (ref > 0).double().mean() < 1 and all(g.abs().sum() > 0 for g in g_ref.values())
    out, g = run(gcn.forward)
    assert close(out, ref), (out - ref).abs().max()
    assert [k for k in g_ref if not close(g[k], g_ref[k])] == []
    with gcn.rollout_cache():
        out, g = run(gcn.forward)
    assert close(out, ref) and [k for k in g_ref if not close(g[k], g_ref[k])] == []
    # acting inside a rollout (no gradient): each distinct frame is computed once, later batches reuse it
    rows = []
    inner = gcn._from_scores
    gcn._from_scores = lambda s: rows.append(len(s)) or inner(s)
    with torch.no_grad(), gcn.rollout_cache():
        parts = [gcn(f[:3]), gcn(f[2:6]), gcn(f[5:])]
    del gcn._from_scores
    assert rows == [3, 2] and close(torch.cat(parts), ref[[0, 1, 2, 2, 3, 4, 5, 5, 6]])
    assert gcn(f[:0]).shape == (0, 512)  # an empty batch, as the plain computation allows
    gcn.load_state_dict({**gcn.state_dict(), "adjacency": torch.rand(9, 9, dtype=dtype)})
    assert gcn.plan().rank == 9
    assert close(gcn(f), gcn.forward_reference(f))
