"""`kgtool pipeline`: budgets, bad options, and the whole pipeline end to end with the tiny budget."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from kgtool.cli import app
from kgtool.errors import KgtoolError
from kgtool.pipeline import BUDGETS, budget_from

runner = CliRunner()


def test_budgets():
    assert budget_from("tiny") is BUDGETS["tiny"]
    assert budget_from("PAPER").train_episodes == 3_000_000
    assert budget_from("paper").eval_per_room == 250
    custom = budget_from("600")
    assert custom.train_episodes == 600 and custom.eval_per_room == BUDGETS["small"].eval_per_room
    assert custom.checkpoint_every == 200
    # the main job trains MJOLNIR-o alone at the trainer's defaults; a number of episodes trains every default model
    small = BUDGETS["small"]
    assert small.models == ("mjolnir-o",) and small.train_episodes == 70_000 and small.envs_per_worker is None
    assert small.eval_per_room == 250 and custom.models is None
    with pytest.raises(KgtoolError, match="unknown budget 'huge'"):
        budget_from("huge")
    with pytest.raises(KgtoolError):
        budget_from("0")


def test_a_budgets_training_fields_are_the_trainers_options():
    """Each training field of a budget names a TrainConfig option, defaults to its value and sets it in
    every run the pipeline trains."""
    from dataclasses import fields

    from kgtool.pipeline.budgets import Budget, train_options
    from kgtool.train.config import TrainConfig

    assert train_options(BUDGETS["tiny"]) == {
        "episodes": 48, "minutes": None, "envs_per_worker": 4, "val_episodes_per_room": 2, "checkpoint_every": 24,
        "checkpoint_minutes": 5.0, "lr": None, "train_sr_episodes_per_room": 0}
    repro = train_options(BUDGETS["repro"])
    assert (repro["episodes"], repro["minutes"], repro["train_sr_episodes_per_room"]) == (None, 60.0, 250)
    defaults = {f.name: f.default for f in fields(TrainConfig)}
    plain = train_options(Budget("plain", eval_per_room=1, eval_seeds=1))
    assert plain == {name: defaults[name] for name in plain}
    assert plain["val_episodes_per_room"] == 250 and plain["checkpoint_every"] == 50_000


@pytest.mark.parametrize("args, message", [
    (["--budget", "huge"],
     "error: unknown budget 'huge'; use tiny, small, repro, paper or a number of training episodes"),
    (["--models", "nope"], "error: unknown model 'nope'"),
    (["--models", "mjolnir-o", "--resnet-weights", "{ckpt}"],
     "error: --resnet-weights is for visual models (mjolnir-r, baseline, scene-priors); none is chosen"),
    (["--models", "baseline", "--resnet-weights", "{ckpt}"], "error: {ckpt}: not a readable torch checkpoint"),
    (["--report", "pdf"], "error: unknown report format 'pdf'; use md or html"),
    (["--models", "mjolnir-o,random"], "error: model 'random' has nothing to train"),
    (["--models", "", "--no-random"], "error: nothing to evaluate: no models and no Random"),
    (["--graph", "mjolnir"], "error: no graph/mjolnir artifact under {out}; run the stage that builds it first"),
])
def test_bad_options(tmp_path, args, message):
    out = tmp_path / "outputs"
    ckpt = tmp_path / "not-a-checkpoint.pth"
    ckpt.write_text("these are not weights\n")
    args = [a.replace("{ckpt}", str(ckpt)) for a in args]
    res = runner.invoke(app, ["pipeline", "--out", str(out), *args])
    assert res.exit_code == 2, res.output
    assert res.output.strip().splitlines()[-1].startswith(
        message.replace("{ckpt}", str(ckpt)).replace("{out}", str(out)))
    assert not out.exists()  # validated before any stage ran


def test_visual_models_add_the_encoder_and_features_stages(tmp_path):
    """With a visual model chosen, the pipeline pretrains the stand-in encoder and builds the features of
    every floorplan, at the budget's sizes; a second call reuses both; a checkpoint replaces the encoder."""
    import torch

    import _train_world as tw
    from _vision_fakes import fake_torchvision_state
    from kgtool.artifacts import ArtifactStore
    from kgtool.pipeline import visual_stages
    from kgtool.scenes.store import write_scene_set

    store = ArtifactStore(tmp_path / "out")
    with store.begin("scenes", "tiny", params={"tiny": 1}) as work:
        write_scene_set(work, [tw.tiny_scene(1), tw.tiny_scene(2, 0.25), tw.tiny_scene(17, 0.5)])
    scenes_ref = str(store.resolve("tiny", "scenes").path)
    lines: list[tuple[str, str, bool]] = []

    def record(stage, artifact, reused, note=""):
        lines.append((stage, artifact.ref, reused))

    budget = BUDGETS["tiny"]
    first = visual_stages(store, budget, scenes_ref, None, 1, False, False, record)
    assert lines == [("encoder", "encoders/builtin-multilabel/v1", False), ("features", "features/tiny/v1", False)]
    m = first.manifest
    assert (m["params"]["resolution"], m["params"]["input_size"], m["params"]["dtype"]) == (32, 32, "float16")
    assert m["params"]["floorplans"] == [1, 2, 17] and m["encoder"]["kind"] == "pretrained-builtin"
    enc = store.resolve("builtin-multilabel/v1", "encoders").manifest["params"]
    assert (enc["steps"], enc["frames"], enc["input_size"]) == (10, 256, 32)

    lines.clear()
    assert visual_stages(store, budget, scenes_ref, None, 1, False, False, record).path == first.path
    assert lines == [("encoder", "encoders/builtin-multilabel/v1", True), ("features", "features/tiny/v1", True)]

    lines.clear()
    ckpt = tmp_path / "r18.pth"
    torch.save(fake_torchvision_state(), ckpt)
    with_weights = visual_stages(store, budget, scenes_ref, ckpt, 1, False, False, record)
    assert lines == [("features", "features/tiny/v2", False)]
    assert with_weights.manifest["encoder"]["kind"] == "checkpoint"


@pytest.mark.slow
def test_pipeline_tiny_end_to_end(tmp_path):
    out = tmp_path / "outputs"
    args = ["pipeline", "--budget", "tiny", "--workers", "2", "--out", str(out)]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    stages = [ln.split()[0] for ln in lines if re.match(r"^\w+ +\S+/\S+/v\d+ +(built|reused)", ln)]
    assert stages == ["graph", "embeddings", "scenes", "m", "m", "m", "m", "train", "train", "train", "episodes",
                      "eval"]
    assert all(" built " in ln for ln in lines if re.match(r"^(graph|train|eval) +\S+/\S+/v\d+ ", ln))
    report = Path(lines[-1].removeprefix("report: "))
    md = report.read_text()
    for label in ("| mjolnir-o |", "| mjolnir-o-no-g |", "| mjolnir-o-w |", "| Random |"):
        assert label in md
    assert "Table 3: ablations" in md and "| sampled+env | mjolnir-o |" in md
    for link in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md):
        assert (report.parent / link).is_file()
    results = json.loads((report.parent / "results.json").read_text())
    assert set(results["table1"]) == {"mjolnir-o", "mjolnir-o-no-g", "mjolnir-o-w", "Random"}
    # the main job's report shows what the graph buys, for every run with a graph
    assert set(results["graph_controls"]) == {"mjolnir-o", "mjolnir-o-no-g", "mjolnir-o-w"}
    assert "## What the graph buys (stop: sampled)" in md
    assert [ln.split(":")[1].strip() for ln in lines if ln.startswith("  graph controls: ")] == [
        "mjolnir-o", "mjolnir-o-no-g", "mjolnir-o-w"]
    manifest = json.loads((report.parent / "manifest.json").read_text())
    assert sum(u["stage"] == "runs" for u in manifest["upstream"]) == 3

    # a second run reuses every stage: nothing is built or trained again, no version is added
    versions = sorted(str(p.relative_to(out)) for p in out.glob("*/*/v*"))
    again = runner.invoke(app, args)
    assert again.exit_code == 0, again.output
    reused = [ln for ln in again.output.splitlines() if re.match(r"^\w+ +\S+/\S+/v\d+ +reused", ln)]
    assert len(reused) == 12
    assert sorted(str(p.relative_to(out)) for p in out.glob("*/*/v*")) == versions


def test_repro_budget_trains_each_variant_for_an_hour():
    from kgtool.pipeline import BUDGETS, budget_from, split_variant

    b = budget_from("repro")
    assert (b.train_minutes, b.eval_per_room, b.val_episodes_per_room) == (60.0, 250, 250)
    assert (b.checkpoint_minutes, b.checkpoint_every) == (5.0, 50_000)
    assert b.train_sr_episodes_per_room == b.val_episodes_per_room  # the convergence figure, as many as validation
    assert {k: v.train_sr_episodes_per_room for k, v in BUDGETS.items() if k != "repro"} == {
        "tiny": 0, "small": 0, "paper": 0}
    assert b.models == ("mjolnir-o", "mjolnir-o-no-g", "mjolnir-o-w", "mjolnir-o:no-pr")
    assert split_variant("mjolnir-o:no-pr") == ("mjolnir-o", False, "mjolnir-o-no-pr")
    assert split_variant("mjolnir-o-w") == ("mjolnir-o-w", True, "mjolnir-o-w")


def test_no_partial_reward_variant_trains_its_own_run_on_a_given_graph(tmp_path):
    """``<model>:no-pr`` is the model without partial rewards, under its own run name; ``graph=`` (``--graph``)
    trains on an existing graph artifact (here one imported from an adjacency file) instead of building one."""
    import numpy as np

    from kgtool.artifacts import ArtifactStore
    from kgtool.graph.config import GraphConfig
    from kgtool.graph.imported import import_adjacency
    from kgtool.pipeline import PipelineConfig, run_pipeline

    store = ArtifactStore(tmp_path / "o")
    adjacency = np.eye(101, dtype=np.float32)
    adjacency[0, 1] = adjacency[1, 0] = 1.0
    np.save(tmp_path / "adjmat.npy", adjacency)
    mine = import_adjacency(GraphConfig(adjacency=tmp_path / "adjmat.npy", name="mine"), store).artifact
    res = run_pipeline(store, PipelineConfig(budget="tiny", models=("mjolnir-o:no-pr",), random=False,
                                             workers=1, stop=("sampled",), graph="mine"), progress=False)
    assert [(s.artifact, s.reused, s.note) for s in res.stages if s.stage == "graph"] == [
        ("graph/mine/v1", True, "(given: --graph)")]
    assert not (store.root / "graph" / "default").exists()  # nothing built from the demo corpus
    runs = [s for s in res.stages if s.stage == "train"]
    assert [s.artifact.split("/")[1] for s in runs] == ["mjolnir-o-no-pr"]
    manifest = store.resolve("mjolnir-o-no-pr", "runs").manifest
    assert manifest["params"]["partial_reward"] is False and manifest["params"]["model"] == "mjolnir-o"
    assert manifest["params"]["graph"] == str(mine.path)
