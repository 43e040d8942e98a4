"""mjolnir-zs (kgtool.agents.zeroshot): no layer indexed by type position, so a permutation of the nodes with
the target permutes nothing; its graph relations by hand; it trains, resumes and evaluates like MJOLNIR-o."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import _train_world as tw
from kgtool.agents.base import ObsBatch
from kgtool.agents.registry import make_model
from kgtool.errors import KgtoolError

torch.set_num_threads(1)


def _graph(v=9, d=6, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.random((v, v)) < 0.3).astype(np.float32), rng.standard_normal((v, d)).astype(np.float32)


def _obs(v, batch=4, seed=1):
    g = torch.Generator().manual_seed(seed)
    ctx = torch.rand(batch, v, 5, generator=g)
    ctx[..., 0] = (ctx[..., 0] > 0.5).float()
    return ObsBatch(context=ctx, target=torch.randint(0, v, (batch,), generator=g),
                    prev_action=torch.randint(0, 7, (batch,), generator=g))


@pytest.mark.parametrize("node_input,query", [("words", "target"), ("context", "target"), ("context", "learned")])
def test_permuting_the_nodes_with_the_target_permutes_nothing(node_input, query):
    a, wv = _graph()
    v = a.shape[0]
    perm = np.random.default_rng(3).permutation(v)  # new node k is old node perm[k]
    torch.manual_seed(0)
    model = make_model("mjolnir-zs", adjacency=a, word_vectors=wv, hidden_size=16, node_input=node_input,
                       attention_query=query).eval()
    torch.manual_seed(0)  # the same weights: none of them depends on the node order
    permuted = make_model("mjolnir-zs", adjacency=a[np.ix_(perm, perm)], word_vectors=wv[perm], hidden_size=16,
                          node_input=node_input, attention_query=query).eval()
    assert all(torch.equal(p, q) for p, q in zip(model.parameters(), permuted.parameters()))
    obs = _obs(v)
    inverse = torch.from_numpy(np.argsort(perm))
    obs_p = ObsBatch(context=obs.context[:, torch.from_numpy(perm)], target=inverse[obs.target],
                     prev_action=obs.prev_action)
    logits, value, _ = model(obs)
    logits_p, value_p, _ = permuted(obs_p)
    assert torch.allclose(logits, logits_p, atol=1e-6) and torch.allclose(value, value_p, atol=1e-6)
    other = ObsBatch(context=obs.context, target=(obs.target + 1) % v, prev_action=obs.prev_action)
    assert not torch.allclose(model(other)[0], logits, atol=1e-4)  # the target does reach the policy


def test_relations_of_a_path_by_hand():
    # the path 0 - 1 - 2, both directions: degrees (1, 2, 1); Â[0, 1] = Â[1, 2] = 1/sqrt(2); Â²[0, 2] = 1/2
    a = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=np.float32)
    model = make_model("mjolnir-zs", adjacency=a, word_vectors=np.eye(3, dtype=np.float32), hidden_size=8)
    rel = model.relations(torch.tensor([2]))[0]  # target: node 2; columns Â[i,t], Â[t,i], Â²[i,t], Â²[t,i] (x V)
    r2 = 3 / math.sqrt(2)
    expected = torch.tensor([[0, 0, 1.5, 1.5, 0, 1],  # node 0: two hops from the target
                             [r2, r2, 0, 0, 1, 0],  # node 1: its neighbour
                             [0, 0, 1.5, 1.5, 0, 1]])  # the target itself: back in two hops
    assert torch.allclose(rel, expected, atol=1e-6)


def test_options_it_has_not_are_one_line():
    a, wv = _graph()
    for bad in ({"train_adjacency": True}, {"graph_unit": "leaky"}, {"graph_init": "zero"}):
        with pytest.raises(KgtoolError, match="mjolnir-zs has no trainable adjacency"):
            make_model("mjolnir-zs", adjacency=a, word_vectors=wv, **bad)
    with pytest.raises(KgtoolError, match="needs the graph adjacency"):
        make_model("mjolnir-zs", adjacency=None, word_vectors=wv)
    with pytest.raises(KgtoolError, match=r"expected \(9, D\)"):
        make_model("mjolnir-zs", adjacency=a, word_vectors=wv[:3])


def test_batched_learning_pass_equals_step_by_step():
    a, wv = _graph()
    torch.manual_seed(0)
    model = make_model("mjolnir-zs", adjacency=a, word_vectors=wv, hidden_size=16).eval()
    steps = [_obs(a.shape[0], batch=2, seed=s) for s in range(3)]
    state = model.initial_state(2)
    want = []
    for o in steps:
        logits, value, state = model(o, state)
        want.append((logits, value.squeeze(1)))
    cat = ObsBatch(context=torch.cat([o.context for o in steps]), target=torch.cat([o.target for o in steps]),
                   prev_action=torch.cat([o.prev_action for o in steps]))
    logits, values = model.forward_sequence(cat, torch.ones(3, 2, dtype=torch.bool), model.initial_state(2))
    assert torch.allclose(logits, torch.cat([w[0] for w in want]), atol=1e-5)
    assert torch.allclose(values, torch.cat([w[1] for w in want]), atol=1e-5)


def test_trains_resumes_and_never_trains_on_a_held_out_target(tmp_path):
    from kgtool.artifacts import ArtifactStore
    from kgtool.train.runs import train

    store = ArtifactStore(tmp_path / "out")
    cfg = tw.tiny_config(model="mjolnir-zs", name="zs", episodes=24, holdout_targets=("Toaster",))
    first = train(store, cfg, inputs=tw.tiny_inputs(), progress=False)
    assert first.status == "finished" and first.episodes == 24
    rows = (first.artifact.path / "episodes.csv").read_text().splitlines()
    header = rows[0].split(",")
    targets = {r.split(",")[header.index("target")] for r in rows[1:]}
    assert targets == {"Mug"}  # Toaster is a node and an object in view, never a goal
    again = train(store, cfg, resume="zs", inputs=tw.tiny_inputs(), progress=False, overrides={"episodes": 32})
    assert again.status == "finished" and again.episodes == 32 and again.session_episodes == 8


def test_named_splits_stand_for_their_types():
    from kgtool.evaluate.config import EpisodesConfig
    from kgtool.train.config import TrainConfig
    from kgtool.vocab import DEFAULT_ROOMS, TARGET_SPLITS

    targets = {t for room in DEFAULT_ROOMS.values() for t in room.targets}
    assert len(targets) == 22 and all(set(s) <= targets for s in TARGET_SPLITS.values())
    assert TrainConfig(holdout_targets=("ssnet-18-4",)).holdout_targets == ("Laptop", "Pillow", "Toaster",
                                                                            "ToiletPaper")
    assert len(TrainConfig(holdout_targets=("ssnet-14-8", "Mug")).holdout_targets) == 9
    assert EpisodesConfig(targets=("ssnet-14-8",)).targets == TARGET_SPLITS["ssnet-14-8"]
    with pytest.raises(KgtoolError, match="unknown type 'ssnet-9-9'"):
        TrainConfig(holdout_targets=("ssnet-9-9",))


def test_node_size_is_one_declared_option(tmp_path):
    from typer.testing import CliRunner

    from kgtool.artifacts import ArtifactStore
    from kgtool.cli import app
    from kgtool.train.config import TrainConfig, train_command
    from kgtool.train.runs import train

    assert "node_size" not in TrainConfig().to_dict()  # at 64 earlier runs' parameters stay as they were
    cfg = tw.tiny_config(model="mjolnir-zs", name="narrow", episodes=8, node_size=8)
    assert cfg.to_dict()["node_size"] == 8 and "--node-size 8" in train_command(cfg)
    r = train(ArtifactStore(tmp_path / "out"), cfg, inputs=tw.tiny_inputs(), progress=False)
    state = torch.load(r.artifact.path / "checkpoints" / next(
        p.name for p in (r.artifact.path / "checkpoints").iterdir() if p.suffix == ".pt"), weights_only=False)
    assert state["model_inputs"]["node_size"] == 8 and state["model_state"]["node.weight"].shape == (8, 5 + 6 + 8)
    res = CliRunner().invoke(app, ["train", "--out", str(tmp_path / "o2"), "--node-size", "6"])
    assert res.exit_code == 2 and "--node-size must be a whole number > 0 and a multiple of 4 (got 6)" in res.output
    assert not (tmp_path / "o2" / "runs").exists()
    with pytest.raises(KgtoolError, match="--attention-query, --target-row and --no-node-cosine are mjolnir-zs.s"):
        make_model("mjolnir-o", adjacency=np.eye(3), word_vectors=np.eye(3, dtype=np.float32), node_size=8)


def test_with_context_node_inputs_no_weight_reads_a_non_target_word_vector():
    # --node-input context: a node's graph convolutions read its context row (its cosine to the target is in
    # it), so swapping the word vectors of two nodes that are not the target changes no output; with words it does
    a, wv = _graph()
    obs = ObsBatch(context=_obs(9).context, target=torch.tensor([0, 0, 0, 0]), prev_action=torch.tensor([1, 2, 3, 4]))
    swapped = wv.copy()
    swapped[[3, 5]] = wv[[5, 3]]
    for node_input, same in (("context", True), ("words", False)):
        outs = []
        for vectors in (wv, swapped):
            torch.manual_seed(0)
            model = make_model("mjolnir-zs", adjacency=a, word_vectors=vectors, hidden_size=16,
                               node_input=node_input).eval()
            outs.append(model(obs)[0])
        assert torch.equal(outs[0], outs[1]) is same, node_input
    torch.manual_seed(0)
    model = make_model("mjolnir-zs", adjacency=a, word_vectors=wv, hidden_size=16, node_input="context")
    assert not hasattr(model, "word") and model.gcn1.weight.shape == (64, 5)


def test_node_input_is_one_declared_option(tmp_path):
    from typer.testing import CliRunner

    from kgtool.cli import app
    from kgtool.train.config import TrainConfig, train_command

    assert "node_input" not in TrainConfig().to_dict()  # at "words" earlier runs' parameters stay as they were
    cfg = tw.tiny_config(model="mjolnir-zs", name="ctx", episodes=8, node_input="context")
    assert cfg.to_dict()["node_input"] == "context" and "--node-input context" in train_command(cfg)
    res = CliRunner().invoke(app, ["train", "--out", str(tmp_path / "o"), "--node-input", "types"])
    assert res.exit_code == 2 and "--node-input must be words or context, not 'types'" in res.output
    assert not (tmp_path / "o" / "runs").exists()
    with pytest.raises(KgtoolError, match="--attention-query, --target-row and --no-node-cosine are mjolnir-zs.s"):
        make_model("mjolnir-o", adjacency=np.eye(3), word_vectors=np.eye(3, dtype=np.float32), node_input="context")


def test_with_a_learned_query_and_context_inputs_no_weight_reads_a_word_vector():
    # --attention-query learned with --node-input context: the word vectors reach the model only through the
    # context rows' cosines (given by the observation here), so replacing every word vector changes nothing
    a, wv = _graph()
    obs = _obs(9)
    outs = []
    for vectors in (wv, -2 * wv[::-1].copy()):
        torch.manual_seed(0)
        model = make_model("mjolnir-zs", adjacency=a, word_vectors=vectors, hidden_size=16, node_input="context",
                           attention_query="learned").eval()
        outs.append(model(obs)[0])
    assert torch.equal(outs[0], outs[1])
    assert not hasattr(model, "query") and model.query_vector.shape == (64,)
    from typer.testing import CliRunner

    from kgtool.cli import app
    from kgtool.train.config import TrainConfig

    assert "attention_query" not in TrainConfig().to_dict()
    res = CliRunner().invoke(app, ["train", "--attention-query", "word"])
    assert res.exit_code == 2 and "--attention-query must be target or learned, not 'word'" in res.output


def test_the_target_row_reaches_the_lstm_as_it_is():
    # --target-row: the LSTM input gains the target's own context row, 5 values, copied from the observation
    a, wv = _graph()
    obs = _obs(9)
    torch.manual_seed(0)
    model = make_model("mjolnir-zs", adjacency=a, word_vectors=wv, hidden_size=16, target_row=True).eval()
    assert model.lstm.input_size == 10 + 2 * 64 + 5
    pooled = model.pooled(obs)
    assert torch.equal(pooled[:, -5:], obs.context[torch.arange(4), obs.target])
    from kgtool.train.config import TrainConfig, train_command

    cfg = TrainConfig(model="mjolnir-zs", target_row=True)
    assert cfg.to_dict()["target_row"] is True and "--target-row" in train_command(cfg)
    assert "target_row" not in TrainConfig().to_dict()


def test_without_node_cosines_no_node_but_the_target_reads_its_cosine():
    # --no-node-cosine: the cosine column is zero in every node's features, so changing the cosines changes
    # nothing; the target's own row (--target-row) still reaches the LSTM as it is, its cosine included
    a, wv = _graph()
    obs = _obs(9)
    changed = obs.context.clone()
    changed[..., 4] = torch.rand(changed.shape[:2], generator=torch.Generator().manual_seed(5))
    changed[torch.arange(4), obs.target] = obs.context[torch.arange(4), obs.target]  # the targets' rows as they were
    other = ObsBatch(context=changed, target=obs.target, prev_action=obs.prev_action)
    outs = {}
    for cosine in (True, False):
        torch.manual_seed(0)
        model = make_model("mjolnir-zs", adjacency=a, word_vectors=wv, hidden_size=16, node_input="context",
                           attention_query="learned", target_row=True, node_cosine=cosine).eval()
        outs[cosine] = (model(obs)[0], model(other)[0])
        assert "no_cosine" not in model.state_dict()  # earlier checkpoints load as they are
    assert torch.equal(*outs[False])
    assert not torch.allclose(*outs[True], atol=1e-4)  # so the check above can fail
    from kgtool.train.config import TrainConfig, train_command

    cfg = TrainConfig(model="mjolnir-zs", node_cosine=False)
    assert cfg.to_dict()["node_cosine"] is False and "--no-node-cosine" in train_command(cfg)
    assert "node_cosine" not in TrainConfig().to_dict()  # earlier runs' parameters stay as they were
    with pytest.raises(KgtoolError, match="--no-node-cosine are mjolnir-zs's"):
        make_model("mjolnir-o", adjacency=np.eye(3), word_vectors=np.eye(3, dtype=np.float32), node_cosine=False)
