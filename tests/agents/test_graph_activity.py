"""Graph-stage activity (kgtool.agents.graph_activity) on hand-set MJOLNIR-o weights, and the trainer's record."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from kgtool.agents.base import ObsBatch
from kgtool.agents.graph_activity import (
    ActivityTally,
    dead_stage_warning,
    has_graph_stages,
    record_graph_activity,
    smallest_stage,
)
from kgtool.agents.mjolnir import MjolnirO
from kgtool.errors import KgtoolError
from kgtool.train.run_folder import graph_active_columns


def hand_model(context_weights, graph_unit="relu", adjacency=None) -> MjolnirO:
    """3 nodes, all linked (Â = 1/3 everywhere) unless ``adjacency`` says otherwise, positive word vectors and
    GCN weights of ones: every GCN value is > 0; the context stage's weights are ``context_weights`` (10
    values: H3's 5, then the context's 5)."""
    adjacency = np.ones((3, 3)) if adjacency is None else adjacency
    m = MjolnirO(adjacency, np.ones((3, 2), dtype=np.float32), hidden_size=4, graph_unit=graph_unit)
    with torch.no_grad():
        for w in (m.W0, m.W1, m.W2):
            w.weight.fill_(1.0)
        m.W3.weight.copy_(torch.tensor([context_weights], dtype=torch.float32))
    return m.eval()


def obs(context: torch.Tensor) -> ObsBatch:
    b = context.shape[0]
    return ObsBatch(context, torch.zeros(b, dtype=torch.int64), torch.zeros(b, dtype=torch.int64))


def two_states() -> torch.Tensor:
    """State 0 sees type 1 (visible, box 0.5 0.5 0.1); state 1 sees nothing; cosine column all 0."""
    ctx = torch.zeros(2, 3, 5)
    ctx[0, 1, :4] = torch.tensor([1.0, 0.5, 0.5, 0.1])
    return ctx


def test_fractions_of_each_stage_exactly():
    # context weight 1 on "visible" only: node i's pre-activation is the mean visibility (1/3 in state 0,
    # 0 in state 1), so 3 of the 6 values are active; every GCN value is > 0
    m = hand_model([0, 0, 0, 0, 0, 1, 0, 0, 0, 0])
    with record_graph_activity(m) as tally:
        m(obs(two_states()))
    assert tally.fractions() == {"gcn1": 1.0, "gcn2": 1.0, "gcn3": 1.0, "context": 0.5}
    assert tally.total == {"gcn1": 2 * 3 * 5, "gcn2": 30, "gcn3": 2 * 3 * 5, "context": 6}  # padded columns left out
    assert m.activity is None  # recording ends with the block


def test_a_dead_context_stage_and_its_warning():
    m = hand_model([-1.0] * 5 + [0.0] * 5)  # H3 > 0 everywhere, weighted -1: every pre-activation < 0
    with record_graph_activity(m) as tally:
        m(obs(two_states()))
    frac = tally.fractions()
    assert frac["context"] == 0.0 and smallest_stage(frac) == ("context", 0.0)
    assert dead_stage_warning(frac, 70_000) == (
        "warning: graph stage context is dead at 70,000 episodes (0.0% of its values active on the validation "
        "states): it passes nothing on and gets no gradient, so the policy runs without its graph from here "
        "(docs/train.md, \"is the graph alive\")")
    assert dead_stage_warning({"gcn1": 0.5, "context": 0.01}, 10) is None  # 1 % is alive
    assert dead_stage_warning({}, 10) is None
    # the graph embedding is then final_mapping's bias for every state: the graph carries nothing
    g = m.graph_embedding(two_states())
    assert torch.equal(g[0], m.final_mapping.bias) and torch.equal(g[1], m.final_mapping.bias)


def test_the_leaky_unit_passes_negative_values_on():
    ctx = two_states()
    m = hand_model([0.0] * 5 + [-3.0, 0, 0, 0, 0], graph_unit="leaky")
    x = torch.matmul(m.a_hat, m.W3(torch.cat([m.node_embedding(ctx[..., 0]), ctx], dim=-1))).squeeze(-1)
    assert x[0].tolist() == pytest.approx([-1.0] * 3)  # -3 x the mean visibility 1/3
    assert m.unit(x)[0].tolist() == pytest.approx([-0.01] * 3)
    relu = hand_model([0.0] * 5 + [-3.0, 0, 0, 0, 0])
    assert relu.unit(x)[0].tolist() == [0.0] * 3
    with pytest.raises(KgtoolError, match="graph_unit must be relu, leaky or norm, not 'tanh'"):
        hand_model([0.0] * 10, graph_unit="tanh")


def test_the_norm_unit_standardises_each_state_of_a_narrow_stage():
    m = hand_model([0.0] * 10, graph_unit="norm")
    x = torch.tensor([[[1.0], [2.0], [3.0]], [[-5.0], [-5.0], [-5.0]]])  # (B=2, V=3, 1)
    out = m.unit(x, narrow=True)
    # state 0: mean 2, variance 2/3 -> (-1.2247, 0, 1.2247) -> ReLU; state 1: all equal -> 0
    assert out[0, :, 0].tolist() == pytest.approx([0.0, 0.0, (1 / (2 / 3 + 1e-5)) ** 0.5])
    assert out[1].abs().sum() == 0.0
    assert torch.equal(m.unit(x), torch.relu(x))  # a wide stage keeps the ReLU
    # a ring (Â = Aᵀ: node i reads node i - 1) and weights that make every context pre-activation negative,
    # -1 - 0.1 cos of the node read: -1.09, -1.03, -0.98 (mean -1.0333) in both states; standardised, the
    # two above the mean are > 0
    ring = np.roll(np.eye(3), 1, axis=1)
    ctx = torch.ones(2, 3, 5)
    ctx[..., 4] = torch.tensor([0.3, -0.2, 0.9])
    for unit, active in (("relu", 0.0), ("norm", 2 / 3)):
        neg = hand_model([0.0] * 5 + [-1.0, 0, 0, 0, -0.1], graph_unit=unit, adjacency=ring)
        with record_graph_activity(neg) as tally:
            neg(obs(ctx))
        assert tally.fractions()["context"] == pytest.approx(active)


def test_recording_gives_the_same_outputs_and_counts_repeated_states():
    m = hand_model([0, 0, 0, 0, 0, 1, 0, 0, 0, 0])
    ctx = torch.cat([two_states(), two_states()[:1]])  # state 0 twice
    plain = m(obs(ctx))
    with record_graph_activity(m) as tally:
        recorded = m(obs(ctx))
    assert torch.equal(plain[0], recorded[0])
    assert tally.total["context"] == 9 and tally.active["context"] == 6  # the repeat counted
    assert tally.total["gcn1"] == 3 * 3 * 5 and tally.active["gcn1"] == 45  # computed twice, counted three times


def test_a_model_without_graph_stages_records_nothing():
    lin = torch.nn.Linear(2, 2)
    assert not has_graph_stages(lin)
    with record_graph_activity(lin) as tally:
        lin(torch.zeros(1, 2))
    assert tally.fractions() == {}
    assert graph_active_columns({"sr": 0.5}) == {"graph_active": "", "active_gcn1": "", "active_gcn2": "",
                                                 "active_gcn3": "", "active_context": ""}


def test_validation_csv_columns():
    row = graph_active_columns({"graph_activity": {"gcn1": 0.5, "gcn2": 0.25, "gcn3": 0.125, "context": 0.75}})
    assert row == {"graph_active": "0.1250", "active_gcn1": "0.5000", "active_gcn2": "0.2500",
                   "active_gcn3": "0.1250", "active_context": "0.7500"}
    tally = ActivityTally()
    tally.add("context", torch.tensor([0.0, 1.0]))
    tally.add("gcn1", torch.tensor([[2.0, -1.0, 0.0, 3.0]]))
    assert tally.fractions() == {"gcn1": 0.5, "context": 0.5}  # in stage order
