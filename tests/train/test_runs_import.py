"""`kgtool runs import`: released MJOLNIR-o / MJOLNIR-r / SAVN non-adaptive A3C checkpoints (state dicts built
here with the released names and shapes) mapped onto kgtool's released-forward models, checked step by step
against a transcription of the released forward pass, evaluated by `kgtool eval`, and every bad input. SAVN
itself (learned loss, test-time adaptation): tests/train/test_runs_import_savn.py."""

from __future__ import annotations

import json
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from typer.testing import CliRunner

from _released import D, H, V, glove_text, lstm_step, release_visual, released_state_dict, save
from conftest import shared_path
from kgtool.agents.base import ObsBatch
from kgtool.artifacts import ArtifactStore
from kgtool.cli import app
from kgtool.errors import KgtoolError
from kgtool.train.checkpoints import load_trained_agent
from kgtool.train.release_import import ImportConfig, import_release
from kgtool.vocab import DEFAULT_VOCABULARY

runner = CliRunner()


# ----------------------------------------------------------------- the released forward pass, transcribed
def release_gcn(sd, objstate):
    """MJOLNIR's new_gcn_embed for one frame: objstate (V, 5) whose first column is the class one-hot."""
    a = sd["A"]
    x = torch.cat([objstate[:, 0][None, :].repeat(V, 1), sd["all_glove"]], dim=1)
    x = F.relu((a @ x) @ sd["W0.weight"].T)
    x = F.relu((a @ x) @ sd["W1.weight"].T)
    x = F.relu((a @ x) @ sd["W2.weight"].T)
    x = F.relu((a @ torch.cat([x, objstate], dim=1)) @ sd["W3.weight"].T).view(1, V)
    return x @ sd["final_mapping.weight"].T + sd["final_mapping.bias"]


def release_step(fmt, sd, objstate, feature, target_vec, probs, h, c):
    if fmt == "mjolnir-o":
        act = F.relu(probs @ sd["embed_action.weight"].T + sd["embed_action.bias"])
        x = torch.cat([objstate.view(1, -1), act, release_gcn(sd, objstate)], dim=1)
    elif fmt == "mjolnir-r":
        x = torch.cat([release_visual(sd, feature, target_vec, probs), release_gcn(sd, objstate)], dim=1)
    else:
        x = release_visual(sd, feature, target_vec, probs)
    h, c = lstm_step(sd, x, h, c)
    logits = h @ sd["actor_linear.weight"].T + sd["actor_linear.bias"]
    value = h @ sd["critic_linear.weight"].T + sd["critic_linear.bias"]
    return logits, value, h, c


# ----------------------------------------------------------------- the mapping computes the release
@pytest.mark.parametrize("fmt", ["mjolnir-o", "mjolnir-r", "nonadaptive-a3c"])
def test_imported_model_computes_the_released_forward(tmp_path, fmt):
    sd = released_state_dict(fmt)
    ckpt = save(sd, tmp_path / f"{fmt}.dat")
    glove = None
    if fmt == "nonadaptive-a3c":
        glove = glove_text(tmp_path / "glove.txt", np.random.default_rng(1).normal(size=(V, D)).astype(np.float32))
    store = ArtifactStore(tmp_path / "outputs")
    res = import_release(store, ImportConfig(format=fmt), ckpt, glove=glove)
    agent = load_trained_agent(store, res.artifact.name)
    assert agent.model_name == {"mjolnir-o": "mjolnir-o", "mjolnir-r": "mjolnir-r-release",
                                "nonadaptive-a3c": "baseline-release"}[fmt]
    wv = agent.observation_builder.word_vectors if agent.observation_builder is not None else None
    wv = torch.as_tensor(wv if wv is not None else np.zeros((V, D), np.float32))
    g = torch.Generator().manual_seed(3)
    target = DEFAULT_VOCABULARY.index("Toaster")
    state = None
    h, c, probs = torch.zeros(1, H), torch.zeros(1, H), torch.zeros(1, 6)
    for _ in range(3):  # three steps: the previous probabilities feed back
        vis = (torch.rand(V, generator=g) < 0.1).float()
        objstate = torch.cat([vis[:, None], torch.rand(V, 3, generator=g) * vis[:, None],
                              torch.rand(V, 1, generator=g)], dim=1)
        feature = torch.rand(512, 7, 7, generator=g)
        obs = ObsBatch(objstate[None], torch.tensor([target]), torch.tensor([6]), feature[None])
        with torch.no_grad():
            logits, value, state = agent.model(obs, state)
            ref_logits, ref_value, h, c = release_step(fmt, sd, objstate, feature, wv[target], probs, h, c)
        probs = F.softmax(ref_logits, dim=1)
        assert torch.allclose(logits, ref_logits, atol=1e-5) and torch.allclose(value, ref_value, atol=1e-5)
        assert logits.abs().max() > 1e-3  # not trivially zero
    if fmt == "mjolnir-o":
        assert agent.model.prev_action == "probs" and agent.model.train_adjacency  # MjolnirO's release variant
    assert any("not used (saved, but outside the released forward pass): action_predict_linear" in n for n in res.notes)


# ----------------------------------------------------------------- the CLI, then kgtool eval
@pytest.fixture(scope="module")
def eval_store(tmp_path_factory) -> Path:
    from kgtool.scenes.store import ensure_builtin_scenes

    root = tmp_path_factory.mktemp("rel") / "outputs"
    ensure_builtin_scenes(ArtifactStore(root), floorplans=(421,))
    return root


def test_cli_import_then_eval(eval_store, tmp_path):
    import shutil

    root = tmp_path / "outputs"
    shutil.copytree(eval_store, root)
    ckpt = save(released_state_dict("mjolnir-o"), tmp_path / "mjolnir_o_pretrain.dat")
    r = runner.invoke(app, ["runs", "import", str(ckpt), "--format", "mjolnir-o", "--episodes", "6000000",
                            "--out", str(root)])
    assert r.exit_code == 0, r.output
    assert ("wrote runs/mjolnir-o/v1" in r.output and "not used" in r.output
            and "kgtool eval --run mjolnir-o" in r.output)
    r = runner.invoke(app, ["runs", "import", str(ckpt), "--format", "mjolnir-o", "--episodes", "6000000",
                            "--out", str(root)])
    assert r.exit_code == 0 and "reusing runs/mjolnir-o/v1" in r.output
    r = runner.invoke(app, ["episodes", "--per-room", "3", "--rooms", "bathroom", "--floorplans", "421",
                            "--out", str(root)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["eval", "--run", "mjolnir-o", "--random", "--workers", "1", "--bootstrap", "50",
                            "--out", str(root)])
    assert r.exit_code == 0, r.output
    results = json.loads(next((root / "eval").glob("*/v1/results.json")).read_text())
    assert "mjolnir-o" in json.dumps(results)
    agent = load_trained_agent(ArtifactStore(root), "mjolnir-o")
    assert agent.model.prev_action == "probs" and agent.model.dropout_p == 0.0 and agent.episodes_trained == 6000000


# ----------------------------------------------------------------- bad input
def _fails(tmp_path, sd_or_path, fmt, *extra) -> str:
    path = sd_or_path if isinstance(sd_or_path, Path) else save(sd_or_path, tmp_path / "x.dat")
    r = runner.invoke(app, ["runs", "import", str(path), "--format", fmt, *extra, "--out", str(tmp_path / "o")])
    assert r.exit_code == 2, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert not (tmp_path / "o" / "runs").exists() or not any((tmp_path / "o" / "runs").rglob("manifest.json"))
    return lines[0]


def test_missing_and_misshaped_tensors_are_named(tmp_path):
    sd = released_state_dict("mjolnir-o")
    del sd["W3.weight"]
    sd["lstm.weight_ih"] = torch.zeros(2048, 1000)
    line = _fails(tmp_path, sd, "mjolnir-o")
    assert "does not fit the released mjolnir-o (101 nodes, 300-d vectors)" in line
    assert "missing W3.weight" in line and "wrong shape lstm.weight_ih (2048, 1000) (expected (2048, 1027))" in line


def test_another_models_checkpoint_is_refused(tmp_path):
    assert "a mjolnir-r checkpoint (graph (W0, A) and visual (conv1) tensors), not mjolnir-o; pass --format mjolnir-r" \
        in _fails(tmp_path, released_state_dict("mjolnir-r"), "mjolnir-o")
    assert "a mjolnir-o checkpoint" in _fails(tmp_path, released_state_dict("mjolnir-o"), "savn", "--glove",
                                              str(glove_text(tmp_path / "g.txt", np.ones((V, D)))))
    assert "not a released MJOLNIR or SAVN checkpoint" in _fails(tmp_path, {"fc.weight": torch.zeros(2, 2)},
                                                                 "mjolnir-o")


def test_kgtool_checkpoint_and_code_are_refused(tmp_path):
    from kgtool.train.checkpoints import save_checkpoint

    own = save_checkpoint(tmp_path / "ck", {"model_name": "mjolnir-o", "model_state": {}, "episodes": 1,
                                            "model_inputs": {"adjacency": np.zeros((2, 2))}})
    assert "this is a kgtool training checkpoint" in _fails(tmp_path, own, "mjolnir-o")
    marker = tmp_path / "ran"
    evil = tmp_path / "evil.dat"

    class Boom:
        def __reduce__(self):
            return (Path.touch, (marker,))

    torch.save({"W0.weight": Boom()}, evil)
    assert "refused: the file calls or builds getattr" in _fails(tmp_path, evil, "mjolnir-o")
    with open(evil, "wb") as f:  # a plain pickle (protocol 4) is refused too
        pickle.dump({"W0.weight": Boom()}, f)
    assert "refused: the file holds objects other than tensors" in _fails(tmp_path, evil, "mjolnir-o")
    assert not marker.exists()  # nothing of it ran


def test_glove_must_match_the_checkpoints_table(tmp_path):
    sd = released_state_dict("mjolnir-o")
    vec = sd["all_glove"].numpy().copy()
    ok = glove_text(tmp_path / "ok.txt", vec)
    store = ArtifactStore(tmp_path / "o2")
    import_release(store, ImportConfig(format="mjolnir-o"), save(sd, tmp_path / "m.dat"), glove=ok)
    vec[DEFAULT_VOCABULARY.index("Mug")] += 1.0
    bad = glove_text(tmp_path / "bad.txt", vec)
    line = _fails(tmp_path, sd, "mjolnir-o", "--glove", str(bad))
    assert "all_glove differs from" in line and "for 1 types (first: Mug)" in line


def test_savn_needs_glove_and_unknown_format(tmp_path):
    assert "--format savn needs --glove" in _fails(tmp_path, released_state_dict("savn"), "savn")
    assert "--format nonadaptive-a3c needs --glove" in _fails(tmp_path, released_state_dict("nonadaptive-a3c"),
                                                              "nonadaptive-a3c")
    assert "unknown checkpoint format 'gcn'; use one of: mjolnir-o, mjolnir-r, savn, nonadaptive-a3c" in _fails(
        tmp_path, released_state_dict("savn"), "gcn")


def test_release_glove_table_from_reference_data(tmp_path):
    """MJOLNIR's own 300-d table (its text export) is accepted as --glove for a checkpoint built from it."""
    path = shared_path("mjolnir", "glove_thorv1_300.txt")
    from kgtool.train.release_import import read_vectors

    vec, absent = read_vectors(path, tuple(DEFAULT_VOCABULARY))
    assert vec.shape == (V, 300) and absent == []
    sd = released_state_dict("mjolnir-o")
    sd["all_glove"] = torch.from_numpy(vec)
    res = import_release(ArtifactStore(tmp_path / "o"), ImportConfig(format="mjolnir-o"), save(sd, tmp_path / "m.dat"),
                         glove=path)
    assert res.artifact.ref == "runs/mjolnir-o/v1"


def test_subprocess_import(tmp_path):
    ckpt = save(released_state_dict("mjolnir-o"), tmp_path / "m.dat")
    r = subprocess.run([sys.executable, "-m", "kgtool", "runs", "import", str(ckpt), "--format", "savn",
                        "--glove", str(glove_text(tmp_path / "g.txt", np.ones((V, D)))), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.startswith(f"error: {ckpt}: a mjolnir-o checkpoint")


def test_unknown_prefix_named(tmp_path):
    sd = released_state_dict("mjolnir-o")
    sd["extra_head.weight"] = torch.zeros(3)
    assert "unexpected extra_head.weight" in _fails(tmp_path, sd, "mjolnir-o")


def test_checkpoint_not_found(tmp_path):
    assert "checkpoint not found" in _fails(tmp_path, tmp_path / "nope.dat", "mjolnir-o")


def test_kgtool_error_type():
    with pytest.raises(KgtoolError):
        ImportConfig(format="mjolnir-o", episodes=-1)


def test_graph_file_is_read_weights_only_and_compared(tmp_path):
    sd = released_state_dict("mjolnir-o")
    raw = (sd["A"].T.numpy() != 0).astype(np.int64)  # the 0/1 graph the test's A was normalised from
    torch.save(raw, tmp_path / "adjmat.dat")  # the release's adjmat.dat: a torch-saved numpy array
    res = import_release(ArtifactStore(tmp_path / "o"), ImportConfig(format="mjolnir-o"), save(sd, tmp_path / "m.dat"),
                         graph=tmp_path / "adjmat.dat")
    import re

    def moved(notes):
        [note] = [n for n in notes if "differs from the normalised adjmat.dat" in n]
        return float(re.search(r"by up to ([0-9.e+-]+) ", note).group(1))

    assert moved(res.notes) < 1e-6  # kgtool's normalisation of the graph is the release's
    sd["A"] = sd["A"] * 1.5  # a trained A moves away from the normalised graph: said, not refused
    res = import_release(ArtifactStore(tmp_path / "o3"), ImportConfig(format="mjolnir-o"),
                         save(sd, tmp_path / "m2.dat"),
                         graph=tmp_path / "adjmat.dat")
    assert moved(res.notes) == pytest.approx(0.5 * float(sd["A"].max()) / 1.5, rel=1e-4)


def test_visual_release_evaluates_on_savn_scenes_with_their_features(eval_store, tmp_path):
    """MJOLNIR-r's release on a SAVN-layout scene set that ships resnet18_featuremap.hdf5 (as the release's does)."""
    import shutil

    import h5py

    root = tmp_path / "outputs"
    shutil.copytree(eval_store, root)
    r = runner.invoke(app, ["scenes", "export", "--format", "savn", "--scenes", "builtin-subset", "--out", str(root)])
    assert r.exit_code == 0, r.output
    offline = tmp_path / "offline"
    shutil.copytree(root / "savn" / "builtin-subset" / "v1", offline)
    folder = offline / "FloorPlan421"
    keys = [n["id"] for n in json.loads((folder / "graph.json").read_text())["nodes"]]
    rng = np.random.default_rng(0)
    with h5py.File(folder / "resnet18_featuremap.hdf5", "w") as f:
        for k in keys:
            f.create_dataset(k, data=rng.random((512, 7, 7), dtype=np.float32).astype(np.float16))
    r = runner.invoke(app, ["scenes", "import", str(offline), "--from", "savn", "--name", "released-data",
                            "--out", str(root)])
    assert r.exit_code == 0, r.output
    ckpt = save(released_state_dict("mjolnir-r"), tmp_path / "mjolnir_r_pretrain.dat")
    r = runner.invoke(app, ["runs", "import", str(ckpt), "--format", "mjolnir-r", "--out", str(root)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["episodes", "--scenes", "released-data", "--per-room", "2", "--rooms", "bathroom",
                            "--floorplans", "421", "--name", "rel", "--out", str(root)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["eval", "--run", "mjolnir-r", "--episodes", "rel", "--workers", "1", "--bootstrap", "20",
                            "--out", str(root)])
    assert r.exit_code == 0, r.output
    assert "mjolnir-r" in r.output


def test_savn_glove_covers_savn_targets(tmp_path):
    """SAVN's real 300-d GloVe map as --glove: every target of SAVN's released episode lists has its vector."""
    glove = shared_path("savn", "glove_map300d.txt")
    targets = {e["goal_object_type"] for room in ("kitchen", "living_room", "bedroom", "bathroom")
               for e in json.loads(shared_path("savn", f"{room}_test.json").read_text())}
    res = import_release(ArtifactStore(tmp_path / "o"), ImportConfig(format="savn"),
                         save(released_state_dict("savn"), tmp_path / "savn_pretrained.dat"), glove=glove)
    agent = load_trained_agent(ArtifactStore(tmp_path / "o"), res.artifact.name)
    wv = agent.observation_builder.word_vectors
    idx = {t: i for i, t in enumerate(agent.types)}
    assert len(targets) == 15 and all(np.abs(wv[idx[t]]).sum() > 0 for t in targets)
    assert any("types have no vector in" in n and "they cannot be targets" in n for n in res.notes)
