"""The visual models through the training stage and the trained-agent loader: a short smoke training of each."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import _train_world as tw  # tests/ is on sys.path under pytest's rootdir conftest
from kgtool.artifacts import ArtifactStore
from kgtool.errors import KgtoolError

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def visual_store(tmp_path_factory):
    """Scenes artifact = the training tests' tiny kitchens (1, 2, 17); features from a torchvision-layout
    checkpoint (fast: no pretraining) at 32 x 32."""
    from _vision_fakes import fake_torchvision_state
    from kgtool.scenes.store import write_scene_set
    from kgtool.vision.features import FeaturesConfig, build_features

    tmp_path = tmp_path_factory.mktemp("visual")
    store = ArtifactStore(tmp_path / "out")
    b = store.begin("scenes", "tiny", params={"tiny": 1})
    with b as work:
        write_scene_set(work, [tw.tiny_scene(1), tw.tiny_scene(2, 0.25), tw.tiny_scene(17, 0.5)])
    ckpt = tmp_path / "r18.pth"
    torch.save(fake_torchvision_state(), ckpt)
    build_features(store, FeaturesConfig(resolution=32, input_size=32), scenes_ref="tiny", resnet_weights=ckpt,
                   show_progress=False)
    return store


def _cfg(model, **kw):
    from kgtool.train.config import TrainConfig

    base = dict(model=model, episodes=16, workers=1, hidden_size=16, envs_per_worker=4, checkpoint_every=8,
                val_episodes_per_room=2, val_max_steps=6, lr=1e-3, keep_checkpoints=2)
    base.update(kw)
    return TrainConfig(**base)


@pytest.mark.parametrize("name", ["baseline", "mjolnir-r", "scene-priors"])
def test_smoke_training_and_loading(visual_store, name):
    from kgtool.train.checkpoints import load_trained_agent
    from kgtool.train.runs import train
    from kgtool.vision.observe import VisualObservationBuilder

    r = train(visual_store, _cfg(name, keep_checkpoints=10), inputs=tw.tiny_inputs(), progress=False)
    assert r.status == "finished" and r.episodes == 16, r.messages
    m = r.artifact.manifest
    assert "features/tiny/v1" in {f"{u['stage']}/{u['name']}/v{u['version']}" for u in m["upstream"]}
    agent = load_trained_agent(visual_store, name, "last")
    assert agent.model_name == name and isinstance(agent.observation_builder, VisualObservationBuilder)
    world = tw.tiny_world(1)
    obs = agent.observation_builder.build(world, [0, 7], ["Mug", "Toaster"], [6, 2])
    assert obs.features.shape == (2, 512, 7, 7)
    fs_map = agent.observation_builder.feature_set.for_world(1, world).numpy([7])[0]
    assert np.array_equal(obs.features[1].numpy(), fs_map)
    logits, value, _ = agent.model(obs, agent.model.initial_state(2))
    assert logits.shape == (2, 6) and torch.isfinite(logits).all()
    # the weights moved away from their initialisation during training
    from kgtool.train.checkpoints import list_checkpoints

    # against the checkpoint written before the workers started (a checkpoint at 8 episodes may already hold
    # every update when the main process reads the workers' messages late)
    kept = dict(list_checkpoints(r.artifact.path / "checkpoints"))
    assert 0 in kept and max(kept) == 16
    first = load_trained_agent(visual_store, name, kept[0].name)
    moved = [(a - b).abs().max().item() for a, b in zip(agent.model.state_dict().values(),
                                                          first.model.state_dict().values()) if a.is_floating_point()]
    assert max(moved) > 0


def test_training_without_features_for_the_scene_set_is_one_line(tmp_path):
    from kgtool.scenes.store import write_scene_set
    from kgtool.train.runs import train

    store = ArtifactStore(tmp_path / "out")
    b = store.begin("scenes", "tiny", params={"tiny": 1})
    with b as work:
        write_scene_set(work, [tw.tiny_scene(1)])
    with pytest.raises(KgtoolError, match=r"no features for scene set 'tiny'.*kgtool features build"):
        train(store, _cfg("baseline"), inputs=tw.tiny_inputs(), progress=False)


def test_imported_savn_features_feed_the_visual_models(visual_store, tmp_path):
    """A scene set imported from SAVN offline data with its own resnet18_featuremap.hdf5 (and no features
    artifact) trains a visual model on those maps, and the trained agent reads them back."""
    import shutil

    from kgtool.scenes.import_savn import import_savn
    from kgtool.scenes.savn import export_savn
    from kgtool.scenes.store import load_scene_set, write_scene_set
    from kgtool.train.checkpoints import load_trained_agent
    from kgtool.train.runs import train

    src = load_scene_set(visual_store, "tiny")
    export, _ = export_savn(visual_store, src)
    feats = visual_store.resolve("tiny", "features").path
    for fp in (1, 2, 17):
        shutil.copyfile(feats / f"FloorPlan{fp}" / "resnet18_featuremap.hdf5",
                        export.path / f"FloorPlan{fp}" / "resnet18_featuremap.hdf5")
    store = ArtifactStore(tmp_path / "savn-out")
    b = store.begin("scenes", "savn", params={"from": str(export.path)})
    with b as work:
        write_scene_set(work, import_savn(export.path))
    inputs = tw.tiny_inputs()
    r = train(store, _cfg("baseline", episodes=8, checkpoint_every=8), inputs=inputs, progress=False)
    assert r.status == "finished"
    assert inputs.train_worlds[0].visual.path.name == "resnet18_featuremap.hdf5"
    agent = load_trained_agent(store, "baseline", "last")
    world = load_scene_set(store).world(2)
    obs = agent.observation_builder.build(world, [3], ["Mug"], [6])
    expect = visual_store and load_scene_set(visual_store, "tiny")
    from kgtool.vision.feature_set import load_features

    ref = load_features(visual_store, feats).for_world(2, expect.world(2)).numpy([3])
    assert np.array_equal(obs.features.numpy(), ref)


def _two_features_versions(store: ArtifactStore, tmp_path) -> None:
    """features/tiny/v1 (float32) and v2 (float16) of the store's tiny scene set, from a fake checkpoint."""
    from _vision_fakes import fake_torchvision_state
    from kgtool.vision.features import FeaturesConfig, build_features

    ckpt = tmp_path / "r18.pth"
    torch.save(fake_torchvision_state(), ckpt)
    for dtype in ("float32", "float16"):
        build_features(store, FeaturesConfig(resolution=32, input_size=32, dtype=dtype), scenes_ref="tiny",
                       resnet_weights=ckpt, show_progress=False)


def test_training_reads_the_features_artifact_it_is_given(tmp_path):
    """With two features artifacts for one scene set, ``train(features=...)`` reads the one it is given and
    records it; without it, the latest."""
    from kgtool.scenes.store import write_scene_set
    from kgtool.train.runs import train

    store = ArtifactStore(tmp_path / "out")
    with store.begin("scenes", "tiny", params={"tiny": 1}) as work:
        write_scene_set(work, [tw.tiny_scene(1), tw.tiny_scene(2, 0.25), tw.tiny_scene(17, 0.5)])
    _two_features_versions(store, tmp_path)

    def features_upstream(run) -> list[str]:
        return [f"{u['stage']}/{u['name']}/v{u['version']}" for u in run.artifact.manifest["upstream"]
                if u["stage"] == "features"]

    chosen = train(store, _cfg("baseline", episodes=8, checkpoint_every=8, name="chosen"),
                   inputs=tw.tiny_inputs(), progress=False, features="features/tiny/v1")
    latest = train(store, _cfg("baseline", episodes=8, checkpoint_every=8, name="latest"),
                   inputs=tw.tiny_inputs(), progress=False)
    assert features_upstream(chosen) == ["features/tiny/v1"]
    assert features_upstream(latest) == ["features/tiny/v2"]


def test_cli_train_features_option(tmp_path):
    """``kgtool train --features REF`` reads that features artifact; an unknown one is one line, exit 2."""
    from typer.testing import CliRunner

    from kgtool.cli import app

    out = tmp_path / "out"
    store = tw.tiny_store(out)
    _two_features_versions(store, tmp_path)
    base = ["train", "--model", "baseline", "--episodes", "4", "--workers", "1", "--envs-per-worker", "4",
            "--val-episodes", "0", "--rooms", "kitchen", "--out", str(out), "--quiet"]
    runner = CliRunner()
    bad = runner.invoke(app, base + ["--features", "features/tiny/v7"])
    assert bad.exit_code == 2, bad.output
    assert bad.output.strip().splitlines() == [f"error: no artifact features/tiny/v7 under {out}"]
    assert not list((out / "runs").glob("baseline/v*"))
    res = runner.invoke(app, base + ["--features", "features/tiny/v1"])
    assert res.exit_code == 0, res.output
    run = store.resolve("baseline", "runs")
    assert [(u["name"], u["version"]) for u in run.manifest["upstream"] if u["stage"] == "features"] == [("tiny", 1)]
