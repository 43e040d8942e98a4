"""Models, registry and observation builder of kgtool.agents (exact values on tiny inputs)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from kgtool.agents.base import ObsBatch, RandomAgent
from kgtool.agents.mjolnir import MjolnirO, normalize_adjacency
from kgtool.agents.observation import ObservationBuilder, cosine_matrix
from kgtool.agents.registry import MODELS, make_model, model_spec, register_model
from kgtool.errors import KgtoolError

torch.set_num_threads(1)


def test_normalize_adjacency_hand_computed():
    a = np.array([[0, 1, 0], [1, 0, 1], [0, 0, 0]])
    # row sums d = [1, 2, 0]; entry (i, j) = A[j, i] / sqrt(d_i d_j); node 2 has d = 0 -> zero row and column
    s = 1 / np.sqrt(2)
    expected = np.array([[0, s, 0], [s, 0, 0], [0, 0, 0]], dtype=np.float32)
    np.testing.assert_allclose(normalize_adjacency(a), expected, rtol=1e-6)
    # not symmetrised: the transpose matters for a directed graph
    b = np.array([[0, 1], [0, 0]])
    np.testing.assert_allclose(normalize_adjacency(b), [[0, 0], [0, 0]])  # d = [1, 0]: node 1 is dropped
    c = np.array([[0, 1], [0, 1]])  # d = [1, 1]; result = A^T
    np.testing.assert_allclose(normalize_adjacency(c), [[0, 0], [1, 1]])
    # counts: scale-invariant
    np.testing.assert_allclose(normalize_adjacency(a * 7), expected, rtol=1e-6)
    with pytest.raises(KgtoolError):
        normalize_adjacency(np.zeros((2, 3)))
    with pytest.raises(KgtoolError):
        normalize_adjacency(np.array([[0, -1], [1, 0]]))


def _inputs(v=7, d=5, seed=0):
    rng = np.random.default_rng(seed)
    a = (rng.random((v, v)) < 0.35).astype(np.int64)
    a[0] = 0  # a zero-degree row
    wv = rng.standard_normal((v, d)).astype(np.float32)
    return a, wv


def _obs(v, b=3, seed=1):
    g = torch.Generator().manual_seed(seed)
    ctx = torch.rand(b, v, 5, generator=g)
    ctx[..., 0] = (ctx[..., 0] > 0.5).float()
    return ObsBatch(ctx, torch.arange(b) % v, torch.tensor([6, 0, 3][:b]))


@pytest.mark.parametrize("name", ["mjolnir-o", "mjolnir-o-no-g", "mjolnir-o-w"])
@pytest.mark.parametrize("train_adjacency", [False, True])
def test_fast_forward_equals_reference(name, train_adjacency):
    a, wv = _inputs()
    torch.manual_seed(0)
    m = make_model(name, adjacency=a, adjacency_weighted=a * np.arange(1, 50).reshape(7, 7), word_vectors=wv,
                   hidden_size=16, train_adjacency=train_adjacency).eval()
    # make the graph stream non-trivial (the default init leaves many ReLUs at zero)
    with torch.no_grad():
        for p in m.parameters():
            p.add_(0.3 * torch.randn_like(p))
    obs = _obs(7)
    fast = m(obs)
    with m.rollout_cache():
        cached = m(obs)
    ref = m.forward_reference(obs)
    for x, y, z in zip(fast[:2], cached[:2], ref[:2]):
        torch.testing.assert_close(x, z, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(y, z, rtol=1e-5, atol=1e-6)
    assert fast[0].shape == (3, 6) and fast[1].shape == (3, 1)
    g = m.graph_embedding(obs.context)
    assert g.std(0).sum() > 0  # the embedding depends on the observation
    # gradients agree too
    m.zero_grad()
    (m(obs)[0].sum() + m(obs)[1].sum()).backward()
    g_fast = [p.grad.clone() for p in m.parameters()]
    m.zero_grad()
    (m.forward_reference(obs)[0].sum() + m.forward_reference(obs)[1].sum()).backward()
    for gf, p in zip(g_fast, m.parameters()):
        torch.testing.assert_close(gf, p.grad, rtol=1e-4, atol=1e-5)


def test_paper_dimensions_and_frozen_adjacency():
    v, d = 101, 300
    a = np.eye(v, k=1, dtype=np.int64)
    wv = np.ones((v, d), dtype=np.float32)
    m = make_model("mjolnir-o", adjacency=a, word_vectors=wv)
    assert isinstance(m, MjolnirO)
    assert m.W0.weight.shape == (401, 401) and m.W1.weight.shape == (401, 401) and m.W2.weight.shape == (5, 401)
    assert m.W3.weight.shape == (1, 10) and m.final_mapping.weight.shape == (512, 101)
    assert m.lstm.input_size == 10 + 505 + 512 == 1027 and m.lstm.hidden_size == 512
    assert m.actor.out_features == 6 and m.critic.out_features == 1 and m.dropout.p == 0.0  # the release applies none
    assert "a_hat" not in dict(m.named_parameters()) and "a_hat" in dict(m.named_buffers())
    no_g = make_model("mjolnir-o-no-g", adjacency=a, word_vectors=wv)
    assert no_g.lstm.input_size == 10 + 505 + 505 and not hasattr(no_g, "W3")
    trained = make_model("mjolnir-o", adjacency=a, word_vectors=wv, train_adjacency=True)
    assert "a_hat" in dict(trained.named_parameters())
    w = make_model("mjolnir-o-w", adjacency=a, adjacency_weighted=a * 9, word_vectors=wv)
    torch.testing.assert_close(w.a_hat, m.a_hat)  # counts normalise to the same matrix when uniform


def test_registry_and_random():
    assert {"mjolnir-o", "mjolnir-o-no-g", "mjolnir-o-w", "random"} <= set(MODELS)
    with pytest.raises(KgtoolError, match="unknown model 'nope'"):
        make_model("nope")
    assert model_spec("random").trainable is False and model_spec("mjolnir-o").needs_features is False
    r = make_model("random")
    assert isinstance(r, RandomAgent)
    logits, value, state = r(_obs(4, b=2))
    assert torch.equal(logits, torch.zeros(2, 6)) and state is None  # uniform after softmax

    @register_model("test-dummy", needs_features=True, description="test")
    def _dummy(**_):
        return RandomAgent()

    try:
        assert MODELS["test-dummy"].needs_features and isinstance(MODELS["test-dummy"](), RandomAgent)
        assert isinstance(make_model("test-dummy", adjacency=None), RandomAgent)
    finally:
        MODELS.pop("test-dummy")
    with pytest.raises(KgtoolError, match="word vectors have shape"):
        make_model("mjolnir-o", adjacency=np.zeros((3, 3)), word_vectors=np.zeros((4, 2)))


class _FakeWorld:
    """Two states, three types: the builder needs only type_features."""

    def __init__(self):
        self.calls = 0

    def type_features(self, types):
        self.calls += 1
        f = np.zeros((2, len(types), 4), dtype=np.float32)
        f[1, 2] = [1.0, 0.5, 0.25, 0.1]
        return f


def test_observation_builder_exact_context():
    wv = np.array([[1, 0], [0, 2], [3, 3]], dtype=np.float32)
    cos = cosine_matrix(wv)
    s = 1 / np.sqrt(2)
    torch.testing.assert_close(cos, torch.tensor([[1, 0, s], [0, 1, s], [s, s, 1]], dtype=torch.float32))
    b = ObservationBuilder(["A", "B", "C"], wv)
    w = _FakeWorld()
    obs = b.build(w, [1, 0], ["C", "A"], [0, 6])
    assert obs.context.shape == (2, 3, 5)
    torch.testing.assert_close(obs.context[0, 2], torch.tensor([1.0, 0.5, 0.25, 0.1, 1.0]))
    torch.testing.assert_close(obs.context[0, :, 4], torch.tensor([s, s, 1.0], dtype=torch.float32))
    torch.testing.assert_close(obs.context[1, :, 4], torch.tensor([1.0, 0.0, s], dtype=torch.float32))
    assert obs.target.tolist() == [2, 0] and obs.prev_action.tolist() == [0, 6]
    b.build(w, [0], [1])
    assert w.calls == 1  # features cached per world
    many = b.build_many([w, w], [1, 1], [2, 2])
    torch.testing.assert_close(many.context[0], many.context[1])
    first = b.build(w, [0], ["A"])
    assert first.prev_action.tolist() == [6]
    with pytest.raises(KgtoolError, match="not a node"):
        b.build(w, [0], ["Zebra"])
    again = ObservationBuilder.from_state_dict(b.state_dict())
    torch.testing.assert_close(again.cosine, b.cosine)
