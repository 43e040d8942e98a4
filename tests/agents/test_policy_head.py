"""The recurrent head MJOLNIR-o and mjolnir-zs share (kgtool.agents.policy_head): their checkpoints keep the
layout they had when each model declared its head itself, so checkpoints saved before still load."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from kgtool.agents.base import ObsBatch
from kgtool.agents.mjolnir import MjolnirO
from kgtool.agents.policy_head import LstmActorCritic
from kgtool.agents.registry import make_model
from kgtool.errors import KgtoolError

torch.set_num_threads(1)

V, D, HIDDEN = 7, 6, 16  # LSTM gates: 4 * 16 = 64 rows

# MJOLNIR-o with a 12-wide graph embedding: LSTM input 10 (action) + 7 * 5 (context) + 12 = 57
MJOLNIR_O = [
    ("a_hat", (7, 7)), ("word_vectors", (7, 6)), ("a_wv", (7, 6)), ("W0.weight", (13, 13)),
    ("W1.weight", (13, 13)), ("W2.weight", (5, 13)), ("W3.weight", (1, 10)), ("final_mapping.weight", (12, 7)),
    ("final_mapping.bias", (12,)), ("embed_action.weight", (7, 10)), ("lstm.weight_ih", (64, 57)),
    ("lstm.weight_hh", (64, 16)), ("lstm.bias_ih", (64,)), ("lstm.bias_hh", (64,)), ("actor.weight", (6, 16)),
    ("actor.bias", (6,)), ("critic.weight", (1, 16)), ("critic.bias", (1,)),
]
# mjolnir-zs with 8-wide nodes and the previous action's probabilities: LSTM input 10 + 2 * 8 = 26
MJOLNIR_ZS_PROBS = [
    ("a_hat", (7, 7)), ("a_hat2", (7, 7)), ("linked", (7, 7)), ("linked2", (7, 7)), ("word_vectors", (7, 6)),
    ("word.weight", (8, 6)), ("word.bias", (8,)), ("gcn1.weight", (8, 9)), ("gcn1.bias", (8,)),
    ("gcn2.weight", (8, 8)), ("gcn2.bias", (8,)), ("node.weight", (8, 19)), ("node.bias", (8,)),
    ("query.weight", (8, 6)), ("query.bias", (8,)), ("key.weight", (8, 8)), ("key.bias", (8,)),
    ("value.weight", (8, 8)), ("value.bias", (8,)), ("embed_action.weight", (10, 6)), ("embed_action.bias", (10,)),
    ("lstm.weight_ih", (64, 26)), ("lstm.weight_hh", (64, 16)), ("lstm.bias_ih", (64,)), ("lstm.bias_hh", (64,)),
    ("actor.weight", (6, 16)), ("actor.bias", (6,)), ("critic.weight", (1, 16)), ("critic.bias", (1,)),
]


def _graph():
    rng = np.random.default_rng(0)
    return (rng.random((V, V)) > 0.6).astype(np.float64), rng.standard_normal((V, D)).astype(np.float32)


def _models():
    a, wv = _graph()
    # MjolnirO itself: the registry gives the paper's 512-wide graph embedding
    return {"mjolnir-o": MjolnirO(a, wv, hidden_size=HIDDEN, graph_embedding=12),
            "mjolnir-zs": make_model("mjolnir-zs", adjacency=a, word_vectors=wv, hidden_size=HIDDEN, node_size=8,
                                     prev_action="probs")}


@pytest.mark.parametrize("name, layout", [("mjolnir-o", MJOLNIR_O), ("mjolnir-zs", MJOLNIR_ZS_PROBS)])
def test_checkpoint_layout_is_the_one_before_the_head_was_shared(name, layout):
    model = _models()[name]
    assert isinstance(model, LstmActorCritic)
    assert [(k, tuple(t.shape)) for k, t in model.state_dict().items()] == layout
    # a checkpoint of that layout loads strictly (keys and shapes are all load_state_dict checks)
    model.load_state_dict({k: torch.full(shape, 0.5) for k, shape in layout}, strict=True)
    assert model.lstm_input_size == dict(layout)["lstm.weight_ih"][1]
    assert all(float(t.float().mean()) == 0.5 for t in model.state_dict().values())


def test_the_head_steps_both_models_alike():
    """One step: logits (B, 6), a value (B, 1), the next (h, c) (with the probabilities when they are read)."""
    g = torch.Generator().manual_seed(3)
    context = torch.rand(2, V, 5, generator=g)
    obs = ObsBatch(context, torch.tensor([1, 4]), torch.tensor([6, 2]))
    for name, model in _models().items():
        logits, value, state = model.eval()(obs, None)
        assert logits.shape == (2, 6) and value.shape == (2, 1)
        probs = [(2, 6)] if name == "mjolnir-zs" else []  # mjolnir-zs reads the previous probabilities here
        assert [tuple(s.shape) for s in state] == [(2, HIDDEN), (2, HIDDEN)] + probs
        assert model.sequence_extra(state) is (state[2] if name == "mjolnir-zs" else None)


def test_an_unknown_previous_action_input_is_one_line():
    a, wv = _graph()
    for name in ("mjolnir-o", "mjolnir-zs"):
        with pytest.raises(KgtoolError, match="prev_action must be one of index, probs, not 'last'"):
            make_model(name, adjacency=a, word_vectors=wv, hidden_size=HIDDEN, prev_action="last")
