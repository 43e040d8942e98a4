"""`kgtool runs import --format savn`: SAVN's released checkpoint (a state dict built here with the release's
names and shapes) on kgtool's adaptive `savn` model, checked against a transcription of the release's
evaluation (runners/savn_val.py: the BaseModel forward with a parameter dict, the learned loss of
models/savn.py + models/tcn.py, train_util.SGD_step), then imported and evaluated through the CLI, and the
bad inputs (one line, exit code 2, no run written)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from typer.testing import CliRunner

from _released import D, H, V, glove_text, lstm_step, release_visual, released_state_dict, save
from kgtool.agents.base import ObsBatch
from kgtool.artifacts import ArtifactStore
from kgtool.cli import app
from kgtool.errors import KgtoolError
from kgtool.train.checkpoints import load_trained_agent
from kgtool.train.release_import import ImportConfig, import_release
from kgtool.vocab import DEFAULT_VOCABULARY

runner = CliRunner()
torch.set_num_threads(1)

# release name -> kgtool savn name, written out by hand (not derived from the code under test)
NAME_MAP = {
    "conv1.weight": "conv1.weight", "conv1.bias": "conv1.bias",
    "embed_glove.weight": "embed_glove.weight", "embed_glove.bias": "embed_glove.bias",
    "embed_action.weight": "embed_action.weight", "embed_action.bias": "embed_action.bias",
    "pointwise.weight": "pointwise.weight", "pointwise.bias": "pointwise.bias",
    "lstm.weight_ih": "lstm.weight_ih", "lstm.weight_hh": "lstm.weight_hh",
    "lstm.bias_ih": "lstm.bias_ih", "lstm.bias_hh": "lstm.bias_hh",
    "actor_linear.weight": "actor.weight", "actor_linear.bias": "actor.bias",
    "critic_linear.weight": "critic.weight", "critic_linear.bias": "critic.bias",
    "ll_tc.ll_temporal_block0.ll_conv1.weight": "loss_net.ll_conv1.weight",
    "ll_tc.ll_temporal_block0.ll_conv1.bias": "loss_net.ll_conv1.bias",
    "ll_tc.ll_temporal_block1.ll_conv1.weight": "loss_net.ll_conv2.weight",
    "ll_tc.ll_temporal_block1.ll_conv1.bias": "loss_net.ll_conv2.bias",
}


# ----------------------------------------------------------------- SAVN's evaluation, transcribed
def release_learned_loss(theta, rows):
    """models/savn.py learned_loss: TemporalConvNet(k, [10, 1]) over the k rows as channels; each block runs
    only its ll_conv1 (padding (2-1)*dilation, chomped), then leaky ReLU; the L2 norm of the output."""
    x = torch.cat(rows, dim=0).unsqueeze(0)  # (1, k, 518)
    for block, dilation in ((0, 1), (1, 2)):
        name = f"ll_tc.ll_temporal_block{block}.ll_conv1"
        x = F.conv1d(x, theta[f"{name}.weight"], theta[f"{name}.bias"], padding=dilation, dilation=dilation)
        x = F.leaky_relu(x[:, :, :-dilation])
    return x.squeeze(0).pow(2).sum(1).pow(0.5)


def release_episode(sd, target_vec, feats, k=6, inner_lr=1e-4, gradient_limit=4):
    """savn_val's loop for one episode: (logits, value) at every step. theta starts as the checkpoint's
    tensors; after every k actions (at most gradient_limit times) the gradient of the learned loss of those
    k rows w.r.t. every tensor of theta is taken and SGD_step moves each one whose gradient exists and whose
    name has no 'll' in it."""
    theta = {n: t.clone().requires_grad_(True) for n, t in sd.items()}
    h, c, probs = torch.zeros(1, H), torch.zeros(1, H), torch.zeros(1, 6)
    rows, out, steps = [], [], 0
    for t, feat in enumerate(feats):
        h, c = lstm_step(theta, release_visual(theta, feat, target_vec, probs), h, c)
        logits = F.linear(h, theta["actor_linear.weight"], theta["actor_linear.bias"])
        value = F.linear(h, theta["critic_linear.weight"], theta["critic_linear.bias"])
        probs = F.softmax(logits, dim=1)
        rows.append(torch.cat([h, probs], dim=1))
        out.append((logits.detach(), value.detach()))
        if (t + 1) % k == 0 and steps < gradient_limit:
            names = list(theta)
            grads = torch.autograd.grad(release_learned_loss(theta, rows[-k:]), [theta[n] for n in names],
                                        retain_graph=True, allow_unused=True)
            theta = {n: theta[n] - inner_lr * g if g is not None and "ll" not in n and "exclude" not in n else theta[n]
                     for n, g in zip(names, grads)}
            steps += 1
            rows = []
    return out


def _import(tmp_path, sd, **cfg):
    glove = glove_text(tmp_path / "glove.txt", np.random.default_rng(1).normal(size=(V, D)).astype(np.float32))
    store = ArtifactStore(tmp_path / "outputs")
    res = import_release(store, ImportConfig(format="savn", **cfg), save(sd, tmp_path / "savn_pretrained.dat"), glove=glove)
    return res, load_trained_agent(store, res.artifact.name)


def test_names_and_shapes_map_onto_kgtool_savn(tmp_path):
    sd = released_state_dict("savn")
    res, agent = _import(tmp_path, sd)
    assert res.model_name == "savn" and agent.model_name == "savn"
    mine = agent.model.state_dict()
    assert set(mine) == set(NAME_MAP.values()) | {"word_vectors"}
    for src, dst in NAME_MAP.items():
        assert tuple(mine[dst].shape) == tuple(sd[src].shape) and torch.equal(mine[dst], sd[src]), src
    assert torch.equal(mine["word_vectors"], torch.as_tensor(agent.observation_builder.word_vectors))
    model = agent.model  # the release's evaluation settings, and eval mode (no dropout, as model.eval())
    assert (model.k, model.inner_lr, model.gradient_limit, model.p, model.training) == (6, 1e-4, 4, 0.25, False)
    note = " ".join(res.notes)
    assert "an SGD step of 0.0001 on the learned loss after every 6 actions, at most 4 per episode" in note
    assert ("not used (saved, but outside the released forward pass): action_predict_linear, ll_key, ll_linear, "
            "ll_tc.ll_temporal_block0.ll_conv2, ll_tc.ll_temporal_block1.ll_conv2") in note


def _run_kgtool(model, targets, feats):
    state, out = None, []
    for t in range(feats.shape[1]):
        obs = ObsBatch(torch.zeros(len(targets), V, 5), torch.tensor(targets), torch.full((len(targets),), 6),
                       feats[:, t])
        with torch.no_grad():  # as kgtool eval runs it: the model takes its inner steps under enable_grad itself
            logits, value, state = model(obs, state)
        out.append((logits, value))
    return out


def test_imported_savn_computes_the_release_evaluation(tmp_path):
    """Two episodes at once (each adapts its own weights), 14 steps: two inner steps (after actions 6 and 12)
    with a large inner lr, so that the adaptation moves the logits far beyond the tolerance."""
    sd = released_state_dict("savn", seed=4)
    _, agent = _import(tmp_path, sd, inner_lr=0.05, gradient_limit=2)
    wv = torch.as_tensor(agent.observation_builder.word_vectors)
    targets = [DEFAULT_VOCABULARY.index("Toaster"), DEFAULT_VOCABULARY.index("Mug")]
    feats = torch.rand(2, 14, 512, 7, 7, generator=torch.Generator().manual_seed(5))
    mine = _run_kgtool(agent.model, targets, feats)
    for row, tgt in enumerate(targets):
        ref = release_episode(sd, wv[tgt], feats[row], inner_lr=0.05, gradient_limit=2)
        frozen = release_episode(sd, wv[tgt], feats[row], gradient_limit=0)
        for t in range(14):
            assert torch.allclose(mine[t][0][row], ref[t][0][0], atol=2e-5), (row, t)
            assert torch.allclose(mine[t][1][row], ref[t][1][0], atol=2e-5), (row, t)
        moved = [float((ref[t][0] - frozen[t][0]).abs().max()) for t in range(14)]
        assert max(moved[:6]) == 0.0  # the first k steps run the checkpoint's own weights
        assert min(moved[6:]) > 1e-3  # then the adapted ones, which differ well beyond the tolerance


def test_one_adaptation_step_at_the_release_settings(tmp_path):
    """The release's inner lr (1e-4): the 7th step's logits are the release's, and differ from the unadapted."""
    sd = released_state_dict("savn", seed=6)
    _, agent = _import(tmp_path, sd)
    wv = torch.as_tensor(agent.observation_builder.word_vectors)
    tgt = DEFAULT_VOCABULARY.index("Toaster")
    feats = torch.rand(1, 7, 512, 7, 7, generator=torch.Generator().manual_seed(7))
    mine = _run_kgtool(agent.model, [tgt], feats)
    ref, frozen = release_episode(sd, wv[tgt], feats[0]), release_episode(sd, wv[tgt], feats[0], gradient_limit=0)
    assert float((ref[6][0] - frozen[6][0]).abs().max()) > 1e-3  # the release's step is not negligible
    for t in range(7):
        assert torch.allclose(mine[t][0], ref[t][0], atol=1e-5), t


# ----------------------------------------------------------------- the CLI, then kgtool eval
def test_cli_import_then_eval_on_savn_layout_scenes(tmp_path):
    """A user's path: SAVN-layout offline data with its resnet18_featuremap.hdf5, SAVN's checkpoint and GloVe
    table, `kgtool runs import --format savn`, episodes, `kgtool eval`."""
    import h5py

    from kgtool.scenes.store import ensure_builtin_scenes

    root = tmp_path / "outputs"
    ensure_builtin_scenes(ArtifactStore(root), floorplans=(421,))
    r = runner.invoke(app, ["scenes", "export", "--format", "savn", "--scenes", "builtin-subset", "--out", str(root)])
    assert r.exit_code == 0, r.output
    offline = tmp_path / "thor_offline_data"
    shutil.copytree(root / "savn" / "builtin-subset" / "v1", offline)
    keys = [n["id"] for n in json.loads((offline / "FloorPlan421" / "graph.json").read_text())["nodes"]]
    rng = np.random.default_rng(0)
    with h5py.File(offline / "FloorPlan421" / "resnet18_featuremap.hdf5", "w") as f:
        for k in keys:
            f.create_dataset(k, data=rng.random((512, 7, 7), dtype=np.float32).astype(np.float16))
    r = runner.invoke(app, ["scenes", "import", str(offline), "--from", "savn", "--name", "savn-data", "--out", str(root)])
    assert r.exit_code == 0, r.output
    ckpt = save(released_state_dict("savn"), tmp_path / "savn_pretrained.dat")
    glove = glove_text(tmp_path / "glove_map300d.txt", rng.normal(size=(V, D)).astype(np.float32))
    r = runner.invoke(app, ["runs", "import", str(ckpt), "--format", "savn", "--glove", str(glove), "--out", str(root)])
    assert r.exit_code == 0, r.output
    assert "as model savn" in r.output and "at most 4 per episode" in r.output
    r = runner.invoke(app, ["episodes", "--scenes", "savn-data", "--per-room", "2", "--rooms", "bathroom",
                            "--floorplans", "421", "--name", "rel", "--out", str(root)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["eval", "--run", "savn", "--episodes", "rel", "--workers", "1", "--bootstrap", "20",
                            "--out", str(root)])
    assert r.exit_code == 0, r.output
    results = json.loads(next((root / "eval").glob("*/v1/results.json")).read_text())
    assert "savn" in json.dumps(results)


# ----------------------------------------------------------------- bad input
def _fails(tmp_path, sd, fmt, *extra) -> str:
    path = save(sd, tmp_path / "x.dat")
    glove = glove_text(tmp_path / "g.txt", np.ones((V, D)))
    r = runner.invoke(app, ["runs", "import", str(path), "--format", fmt, "--glove", str(glove), *extra,
                            "--out", str(tmp_path / "o")])
    assert r.exit_code == 2, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert not (tmp_path / "o" / "runs").exists() or not any((tmp_path / "o" / "runs").rglob("manifest.json"))
    return lines[0]


def test_missing_and_misshaped_learned_loss_tensors_are_named(tmp_path):
    sd = released_state_dict("savn")
    del sd["ll_tc.ll_temporal_block1.ll_conv1.bias"]
    sd["ll_tc.ll_temporal_block0.ll_conv1.weight"] = torch.zeros(10, 6, 3)
    line = _fails(tmp_path, sd, "savn")
    assert "does not fit the released savn (101 nodes, 300-d vectors)" in line
    assert "missing ll_tc.ll_temporal_block1.ll_conv1.bias" in line
    assert "wrong shape ll_tc.ll_temporal_block0.ll_conv1.weight (10, 6, 3) (expected (10, 6, 2))" in line
    sd = released_state_dict("savn")
    sd["ll_tc.network.0.conv1.weight"] = sd.pop("ll_tc.ll_temporal_block0.ll_conv1.weight")  # another TCN's names
    line = _fails(tmp_path, sd, "savn")
    assert "missing ll_tc.ll_temporal_block0.ll_conv1.weight" in line and "unexpected ll_tc.network.0.conv1.weight" in line


def test_another_models_checkpoint_is_refused(tmp_path):
    assert ("a nonadaptive-a3c checkpoint (visual tensors (conv1), no graph and no learned loss ll_*), not savn; "
            "pass --format nonadaptive-a3c") in _fails(tmp_path, released_state_dict("nonadaptive-a3c"), "savn")
    assert ("a savn checkpoint (visual tensors (conv1) and the learned loss ll_*), not nonadaptive-a3c; pass "
            "--format savn") in _fails(tmp_path, released_state_dict("savn"), "nonadaptive-a3c")
    assert "a mjolnir-r checkpoint" in _fails(tmp_path, released_state_dict("mjolnir-r"), "savn")


def test_adaptation_options_are_checked(tmp_path):
    assert "--inner-lr and --gradient-limit are SAVN's test-time adaptation; --format mjolnir-o does not adapt" in \
        _fails(tmp_path, released_state_dict("mjolnir-o"), "mjolnir-o", "--inner-lr", "0.01")
    assert "--gradient-limit must be >= 0, got -1" in _fails(tmp_path, released_state_dict("savn"), "savn",
                                                             "--gradient-limit", "-1")
    with pytest.raises(KgtoolError, match="--inner-lr must be a finite number >= 0"):
        ImportConfig(format="savn", inner_lr=float("nan"))


def test_subprocess_refuses_the_nonadaptive_checkpoint_as_savn(tmp_path):
    ckpt = save(released_state_dict("nonadaptive-a3c"), tmp_path / "nonadaptivea3c_pretrained.dat")
    r = subprocess.run([sys.executable, "-m", "kgtool", "runs", "import", str(ckpt), "--format", "savn",
                        "--glove", str(glove_text(tmp_path / "g.txt", np.ones((V, D)))), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr == (f"error: {ckpt}: a nonadaptive-a3c checkpoint (visual tensors (conv1), "
                                              f"no graph and no learned loss ll_*), not savn; pass --format "
                                              f"nonadaptive-a3c\n")
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").rglob("manifest.json"))
