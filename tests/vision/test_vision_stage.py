"""Vision stages end to end on a 2-room toy scene set at low resolution: pretraining, features, frames, CLI."""

from __future__ import annotations

import subprocess
import sys

import h5py
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from kgtool.artifacts import ArtifactStore
from kgtool.cli import app
from kgtool.errors import KgtoolError
from kgtool.scenes.model import Scene, SceneObject, make_object_id

torch.set_num_threads(1)
runner = CliRunner()
TINY_PRETRAIN = dict(steps=3, batch_size=4, input_size=32, frames=12, val_frames=6)


def _obj(t, c, s):
    return SceneObject(make_object_id(t, c), t, c, s)


def toy_scenes() -> list[Scene]:
    """Two tiny kitchens: FloorPlan1 (an RL-training floorplan) and FloorPlan17 (a validation floorplan)."""
    reach = np.array([[x, z] for x in (0.0, 0.25, 0.5) for z in (0.0, 0.25, 0.5)])
    a = [_obj("CounterTop", (1.2, 0.45, 0.25), (0.6, 0.9, 1.5)), _obj("Toaster", (1.2, 1.0, 0.1), (0.25, 0.2, 0.2)),
         _obj("Fridge", (-0.7, 0.9, 0.25), (0.6, 1.8, 0.6)), _obj("Mug", (0.25, 0.05, 1.3), (0.1, 0.1, 0.1))]
    b = [_obj("Sink", (0.25, 0.45, 1.3), (0.8, 0.9, 0.5)), _obj("Apple", (0.25, 0.95, 1.3), (0.1, 0.1, 0.1)),
         _obj("Microwave", (-0.6, 1.0, 0.25), (0.5, 0.3, 0.4))]
    return [Scene(1, "kitchen", reach, tuple(a)), Scene(17, "kitchen", reach, tuple(b))]


@pytest.fixture
def toy_store(tmp_path):
    from kgtool.scenes.store import write_scene_set

    store = ArtifactStore(tmp_path / "outputs")
    build = store.begin("scenes", "toy", params={"toy": 1})
    with build as work:
        write_scene_set(work, toy_scenes())
    return store


def _pretrain_cfg():
    from kgtool.vision.pretrain import PretrainConfig

    return PretrainConfig(**TINY_PRETRAIN)


def test_pretrain_encoder_artifact(toy_store):
    from kgtool.vision.pretrain import load_encoder, pretrain_encoder

    res = pretrain_encoder(toy_store, _pretrain_cfg(), show_progress=False)
    assert not res.reused and res.artifact.ref == "encoders/builtin-multilabel/v1"
    model, info = load_encoder(res.artifact)
    assert info["kind"] == "pretrained-builtin" and info["activation"] == "sigmoid" and len(info["classes"]) == 101
    assert model.fc.weight.shape == (101, 512)
    assert res.stats["train_floorplans"] == [1] and "val_mean_average_precision" in res.stats
    assert res.stats["val_source"].startswith("floorplans [17]")
    assert (res.artifact.path / "loss.png").is_file()
    lines = (res.artifact.path / "loss.csv").read_text().splitlines()
    assert lines[0] == "step,loss" and len(lines) == 4
    again = pretrain_encoder(toy_store, _pretrain_cfg(), show_progress=False)
    assert again.reused and again.artifact.ref == res.artifact.ref


@pytest.mark.slow
def test_pretraining_lowers_the_loss(toy_store):
    from kgtool.vision.pretrain import PretrainConfig, pretrain_encoder

    cfg = PretrainConfig(steps=12, batch_size=8, input_size=32, frames=32, val_frames=0, lr=3e-3)
    res = pretrain_encoder(toy_store, cfg, name="longer", show_progress=False)
    losses = [float(row.split(",")[1]) for row in (res.artifact.path / "loss.csv").read_text().splitlines()[1:]]
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:3])


def test_labels_are_the_simulators_visible_types(toy_store):
    from kgtool.scenes.store import load_scene_set
    from kgtool.vision.pretrain import _labels

    world = load_scene_set(toy_store).world(1)
    types = ["Toaster", "Fridge", "Mug", "CounterTop"]
    states = np.arange(world.n_states)
    lab = _labels(world, states, {t: i for i, t in enumerate(types)})
    for s in range(0, world.n_states, 7):
        assert {types[i] for i in np.flatnonzero(lab[s])} == set(world.visible_types(s))


def test_build_features_savn_layout_and_values(toy_store):
    from kgtool.scenes.store import load_scene_set
    from kgtool.vision.feature_set import load_features
    from kgtool.vision.features import FeaturesConfig, build_features, encode_frames
    from kgtool.vision.pretrain import load_encoder
    from kgtool.vision.render import Renderer

    cfg = FeaturesConfig(resolution=32, input_size=32)
    res = build_features(toy_store, cfg, scenes_ref="toy", show_progress=False, pretrain_cfg=_pretrain_cfg())
    art = res.artifact
    assert art.ref == "features/toy/v1" and res.stats["states"] == 2 * 9 * 8 * 2
    m = art.manifest
    assert m["encoder"]["kind"] == "pretrained-builtin" and m["encoder"]["artifact"] == "encoders/builtin-multilabel/v1"
    assert {u["stage"] for u in m["upstream"]} == {"scenes", "encoders"}
    scene_set = load_scene_set(toy_store, "toy")
    world = scene_set.world(17)
    path = art.path / "FloorPlan17" / "resnet18_featuremap.hdf5"
    with h5py.File(path) as h5:
        assert sorted(h5.keys()) == sorted(world.states)
        ds = h5[world.states[5]]
        assert ds.shape == (512, 7, 7) and ds.dtype == np.float32
        stored = np.asarray(ds)
    # the stored map is the encoder applied to the rendered frame of that state
    encoder, _ = load_encoder(toy_store.resolve("builtin-multilabel", "encoders"))
    frame = Renderer.for_world(world, 32).render_world_states(world, [5])
    assert np.allclose(encode_frames(encoder, frame, 32)[0], stored, atol=1e-4)
    # reading back through the FeatureSet for the trainer
    fs = load_features(toy_store, scenes=scene_set.artifact)
    assert fs.artifact.ref == art.ref and fs.floorplans == [1, 17]
    wf = fs.for_world(17, world)
    assert torch.allclose(wf[[5, 0]][0], torch.from_numpy(stored))
    head = fs.model_inputs()["class_head"]
    assert head["weight"].shape == (101, 512) and head["activation"] == "sigmoid"
    again = build_features(toy_store, cfg, scenes_ref="toy", show_progress=False, pretrain_cfg=_pretrain_cfg())
    assert again.reused and again.artifact.ref == art.ref


def test_features_with_a_torchvision_checkpoint_and_horizon_subset(toy_store, tmp_path):
    from _vision_fakes import fake_torchvision_state
    from kgtool.scenes.store import load_scene_set
    from kgtool.sim.world import SimConfig
    from kgtool.vision.feature_set import load_features
    from kgtool.vision.features import FeaturesConfig, build_features

    ckpt = tmp_path / "resnet18-imagenet.pth"
    torch.save({"state_dict": {f"module.{k}": v for k, v in fake_torchvision_state().items()}}, ckpt)
    cfg = FeaturesConfig(resolution=32, input_size=64, horizons=(0,), floorplans=(1,))
    res = build_features(toy_store, cfg, scenes_ref="toy", resnet_weights=ckpt, show_progress=False)
    enc = res.artifact.manifest["encoder"]
    assert enc["kind"] == "checkpoint" and enc["path"] == str(ckpt) and len(enc["sha256"]) == 64
    assert res.artifact.manifest["inputs"]["resnet_weights"]["path"] == str(ckpt)
    assert res.stats["states"] == 9 * 8
    fs = load_features(toy_store, res.artifact.path)
    assert fs.model_inputs()["class_head"]["weight"].shape == (1000, 512)
    scene_set = load_scene_set(toy_store, "toy")
    assert fs.for_world(1, scene_set.world(1, SimConfig(horizons=(0,))))[[0]].shape == (1, 512, 7, 7)
    # the default world has horizons (0, 30): its states do not match these features
    with pytest.raises(KgtoolError, match=r"state keys do not match the scene's states.*horizons \(0,\)"):
        fs.for_world(1, scene_set.world(1))
    with pytest.raises(KgtoolError, match="have no FloorPlan17"):
        fs.for_world(17, scene_set.world(17))


def test_render_frames_artifact_and_view(toy_store, tmp_path):
    from kgtool.scenes.store import load_scene_set
    from kgtool.vision.frames import RenderConfig, render_scenes, render_view

    res = render_scenes(toy_store, RenderConfig(resolution=24, floorplans=(1,)), show_progress=False)
    world = load_scene_set(toy_store).world(1)
    with h5py.File(res.artifact.path / "FloorPlan1" / "images.hdf5") as h5:
        assert sorted(h5.keys()) == sorted(world.states)
        assert h5[world.states[0]].shape == (24, 24, 3) and h5[world.states[0]].dtype == np.uint8
    assert (res.artifact.path / "FloorPlan1" / "preview.png").is_file()
    png = render_view(toy_store, 1, world.states[3], tmp_path / "v.png", resolution=40)
    import matplotlib.image as mpimg

    assert mpimg.imread(png).shape[:2] == (40, 40)
    with pytest.raises(KgtoolError, match="is not a state of FloorPlan1"):
        render_view(toy_store, 1, "9.00|9.00|0|0", tmp_path / "w.png")


# ----------------------------------------------------------------------------------------------- CLI
def _run(args, store_root):
    return runner.invoke(app, [*args, "--out", str(store_root)])


def test_cli_features_build_reuse_and_bad_inputs(toy_store, tmp_path):
    root = toy_store.root
    base = ["features", "build", "--resolution", "32", "--input-size", "32", "-q"]
    # a resolution below what the encoder accepts
    r = _run(["features", "build", "--resolution", "16", "-q"], root)
    assert r.exit_code == 2 and "resolution 16 is below what the encoder accepts (32 px" in r.output
    r = _run(["features", "build", "--input-size", "8", "-q"], root)
    assert r.exit_code == 2 and "input size 8 is below what the encoder accepts" in r.output
    # a checkpoint that is not a ResNet-18 state dict: one line, exit 2, no features version left
    bad = tmp_path / "resnet50.pth"
    torch.save({"conv1.weight": torch.zeros(64, 3, 7, 7), "layer1.0.conv3.weight": torch.zeros(256, 64, 1, 1)}, bad)
    r = _run([*base, "--resnet-weights", str(bad)], root)
    assert r.exit_code == 2
    assert r.output.strip().splitlines()[-1].startswith(f"error: {bad}: not a ResNet-18 state dict (")
    assert not (root / "features").exists() or not any((root / "features").rglob("manifest.json"))
    r = _run([*base, "--floorplan", "5"], root)
    assert r.exit_code == 2 and "has no floorplan 5" in r.output
    r = _run([*base, "--horizons", "0,x"], root)
    assert r.exit_code == 2 and "--horizons" in r.output
    # without --encoder the latest stand-in encoder trained on this scene set is used
    r = _run(["features", "pretrain", "--steps", "2", "--batch-size", "2", "--input-size", "32", "--frames", "8",
              "--val-frames", "4", "-q"], root)
    assert r.exit_code == 0, r.output
    r = _run([*base, "--floorplan", "1"], root)
    assert r.exit_code == 0, r.output
    assert "wrote features/toy/v1: 144 states of 1 floorplan(s)" in r.output
    assert "encoder: pretrained-builtin (encoders/builtin-multilabel/v1)" in r.output
    r = _run([*base, "--floorplan", "1"], root)
    assert r.exit_code == 0 and "reusing features/toy/v1 (inputs and parameters unchanged; --force rebuilds)" in r.output


def test_cli_features_check_mismatched_keys(toy_store, tmp_path):
    from kgtool.scenes.store import load_scene_set
    from kgtool.vision.savn_io import SavnWriter

    world = load_scene_set(toy_store).world(1)
    good = tmp_path / "good" / "resnet18_featuremap.hdf5"
    with SavnWriter(good, (512, 7, 7), "float32") as w:
        w.write(world.states, np.zeros((world.n_states, 512, 7, 7), np.float32))
    r = _run(["features", "check", str(good.parent), "--floorplan", "FloorPlan1"], toy_store.root)
    assert r.exit_code == 0 and f"ok: {world.n_states} states of FloorPlan1, maps (512, 7, 7)" in r.output
    bad = tmp_path / "bad.hdf5"
    with SavnWriter(bad, (512, 7, 7), "float32") as w:
        w.write(world.states[:-1] + ["7.00|7.00|0|0"], np.zeros((world.n_states, 512, 7, 7), np.float32))
    r = _run(["features", "check", str(bad), "--floorplan", "1"], toy_store.root)
    assert r.exit_code == 2
    assert r.output.strip() == (f"error: {bad}: state keys do not match the scene's states (1 of the scene's 144 "
                                f"states missing, e.g. {world.states[-1]!r}; 1 keys that are not states of the "
                                "scene, e.g. '7.00|7.00|0|0')")


def test_cli_render_and_pretrain(toy_store, tmp_path):
    root = toy_store.root
    r = _run(["render", "--floorplan", "17", "--resolution", "16", "-q"], root)
    assert r.exit_code == 0 and "wrote frames/toy/v1: 144 frames of 1 floorplan(s) at 16x16" in r.output
    r = _run(["render", "--floorplan", "17", "--resolution", "16", "-q"], root)
    assert "reusing frames/toy/v1" in r.output
    r = _run(["render", "--floorplan", "17", "--resolution", "4", "-q"], root)
    assert r.exit_code == 2 and "below the renderer's minimum" in r.output
    r = _run(["render", "--view", "0.00|0.00|0|0", "--png", str(tmp_path / "a.png")], root)
    assert r.exit_code == 2 and "exactly one --floorplan" in r.output
    # the same command under the scenes group
    r = _run(["scenes", "render", "--floorplan", "FloorPlan17", "--view", "0.25|0.50|180|30", "--png",
              str(tmp_path / "b.png"), "--resolution", "20"], root)
    assert r.exit_code == 0 and (tmp_path / "b.png").is_file(), r.output
    r = _run(["features", "pretrain", "--steps", "2", "--batch-size", "2", "--input-size", "32", "--frames", "8",
              "--val-frames", "4", "-q"], root)
    assert r.exit_code == 0 and "wrote encoders/builtin-multilabel/v1: 8 frames" in r.output
    r = _run(["features", "pretrain", "--steps", "0"], root)
    assert r.exit_code == 2 and "steps must be > 0" in r.output


@pytest.mark.slow
def test_cli_render_view_subprocess(toy_store, tmp_path):
    png = tmp_path / "view.png"
    out = subprocess.run([sys.executable, "-m", "kgtool", "render", "--floorplan", "1", "--view", "0.25|0.25|90|30",
                          "--png", str(png), "--resolution", "48", "--out", str(toy_store.root)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert f"wrote {png} (FloorPlan1, state 0.25|0.25|90|30, 48x48)" in out.stdout and png.stat().st_size > 100
    bad = _run(["render", "--floorplan", "1", "--view", "nonsense", "--png", str(png)], toy_store.root)
    assert bad.exit_code == 2 and bad.output.strip().startswith("error: 'nonsense' is not a state of FloorPlan1")


def test_features_read_back_through_the_savn_offline_reader(toy_store):
    """Export the scene set in SAVN's offline layout, put the features file beside it (as SAVN ships it),
    import it with the SAVN importer: the passed-through resnet18_featuremap.hdf5 reads back for the imported
    world's states, identical to the artifact's maps."""
    import shutil

    from kgtool.scenes.import_savn import import_savn
    from kgtool.scenes.savn import export_savn
    from kgtool.scenes.store import load_scene_set
    from kgtool.sim.world import World
    from kgtool.vision.feature_set import load_features, open_savn_features
    from kgtool.vision.features import FeaturesConfig, build_features

    res = build_features(toy_store, FeaturesConfig(resolution=32, input_size=32, floorplans=(1,)),
                         show_progress=False, pretrain_cfg=_pretrain_cfg())
    scene_set = load_scene_set(toy_store)
    export, _ = export_savn(toy_store, scene_set, floorplans=(1,))
    folder = export.path / "FloorPlan1"
    shutil.copyfile(res.artifact.path / "FloorPlan1" / "resnet18_featuremap.hdf5", folder / "resnet18_featuremap.hdf5")
    (scene,) = import_savn(export.path)
    world = World(scene)
    assert world.states == scene_set.world(1).states
    wf = open_savn_features(scene.extras["savn_features"], world)
    ours = load_features(toy_store, res.artifact.path).for_world(1, scene_set.world(1))
    idx = list(range(0, world.n_states, 11))
    assert np.array_equal(wf.numpy(idx), ours.numpy(idx))
