"""`kgtool scenes scrape --resnet-weights`: the scrape's own frames encoded into resnet18_featuremap.hdf5
(SAVN's layout), passed through to the scene set, and a released-layout SAVN checkpoint evaluated on them;
the encoder of one floorplan folder on its own; the bad inputs."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from _released import D, V, glove_text, released_state_dict, save
from _vision_fakes import fake_torchvision_state
from kgtool.artifacts import ArtifactStore
from kgtool.cli import app
from kgtool.errors import KgtoolError
from kgtool.scenes.store import ensure_builtin_scenes
from kgtool.thor.features import encode_floorplan
from kgtool.vision.features import encode_frames
from kgtool.vision.resnet import load_resnet18_state_dict

runner = CliRunner()


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("thorf") / "outputs"
    ensure_builtin_scenes(ArtifactStore(root), floorplans=(402,))
    return root


@pytest.fixture(scope="module")
def resnet(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("w") / "resnet18-f37072fd.pth"
    torch.save(fake_torchvision_state(), path)
    return path


def test_encode_floorplan_folder(tmp_path, resnet):
    rng = np.random.default_rng(0)
    frames = {f"0.{i}0|0.00|0|0": rng.integers(0, 256, (40, 40, 3), dtype=np.uint8) for i in range(3)}
    with h5py.File(tmp_path / "images.hdf5", "w") as f:
        for k, v in frames.items():
            f.create_dataset(k, data=v)
    model = load_resnet18_state_dict(resnet).eval()
    assert encode_floorplan(tmp_path, model, 32, states=3, keep_images=False) == 3
    assert not (tmp_path / "images.hdf5").exists()  # the frames were only the encoder's input
    with h5py.File(tmp_path / "resnet18_featuremap.hdf5", "r") as f:
        assert sorted(f) == sorted(frames)
        for k, v in frames.items():
            got = f[k][()]
            assert got.shape == (512, 7, 7) and got.dtype == np.float32
            assert np.allclose(got, encode_frames(model, v[None], 32)[0], atol=1e-5)  # batched vs one frame
    with h5py.File(tmp_path / "images.hdf5", "w") as f:
        f.create_dataset("0.00|0.00|0|0", data=frames["0.00|0.00|0|0"])
    with pytest.raises(KgtoolError, match=r"returned frames for 1 of 2 states"):
        encode_floorplan(tmp_path, model, 32, states=2)


def test_scrape_with_features_then_a_released_savn_evaluates_on_them(built, resnet, tmp_path):
    root = tmp_path / "outputs"
    shutil.copytree(built, root)
    r = runner.invoke(app, ["scenes", "scrape", "--floorplans", "402", "--double", "builtin-subset", "--name", "thor",
                            "--resnet-weights", str(resnet), "--image-size", "32", "--input-size", "32", "--images",
                            "--no-state-metadata", "--out", str(root)])
    assert r.exit_code == 0, r.output
    assert "ResNet-18 maps" in r.output
    folder = root / "savn" / "thor" / "v1" / "FloorPlan402"
    nodes = sorted(n["id"] for n in json.loads((folder / "graph.json").read_text())["nodes"])
    model = load_resnet18_state_dict(resnet).eval()
    with h5py.File(folder / "resnet18_featuremap.hdf5", "r") as f, h5py.File(folder / "images.hdf5", "r") as im:
        assert sorted(f) == nodes == sorted(im)
        for k in nodes[::300]:  # the maps are the encoder's of the recorded frames
            assert np.allclose(f[k][()], encode_frames(model, im[k][()][None], 32)[0], atol=1e-5)
    # a released SAVN checkpoint reads them through the scene set (no features stage)
    ckpt = save(released_state_dict("savn"), tmp_path / "savn_pretrained.dat")
    glove = glove_text(tmp_path / "glove.txt", np.random.default_rng(1).normal(size=(V, D)).astype(np.float32))
    r = runner.invoke(app, ["runs", "import", str(ckpt), "--format", "savn", "--glove", str(glove), "--out", str(root)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["episodes", "--scenes", "thor", "--per-room", "2", "--rooms", "bathroom",
                            "--floorplans", "402", "--name", "thor-test", "--out", str(root)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["eval", "--run", "savn", "--episodes", "thor-test", "--workers", "1", "--bootstrap", "20",
                            "--out", str(root)])
    assert r.exit_code == 0, r.output
    assert "savn" in json.dumps(json.loads(next((root / "eval").glob("*/v1/results.json")).read_text()))


@pytest.mark.parametrize("args, message", [
    (["--resnet-weights", "{bad}"], "not a readable torch checkpoint"),
    (["--resnet-weights", "{good}", "--input-size", "16"], "input size 16 is below what the encoder accepts"),
])
def test_bad_feature_options(built, resnet, tmp_path, args, message):
    bad = tmp_path / "bad.pth"
    bad.write_bytes(b"not torch")
    args = [a.format(bad=bad, good=resnet) for a in args]
    root = tmp_path / "outputs"
    shutil.copytree(built, root)
    r = runner.invoke(app, ["scenes", "scrape", "--floorplans", "402", "--double", "builtin-subset", *args,
                            "--out", str(root)])
    assert r.exit_code == 2, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0]
    assert not (root / "savn").exists() and not (root / ".scrape").exists()
