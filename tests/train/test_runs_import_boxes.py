"""An imported MJOLNIR-o checkpoint sees several instances of a type as the release does (mean of the box
centres, area of the enclosing box): its logits equal a transcription of the release's ``list_from_raw_obj`` +
forward pass on every state of a release-layout ``objects_bb.json``; ``--box-rule largest`` gives kgtool's rule."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from test_runs_import import release_step
from typer.testing import CliRunner

from _released import S0, H, V, release_folder, released_state_dict, save
from kgtool.artifacts import ArtifactStore
from kgtool.cli import app
from kgtool.scenes.import_savn import import_savn
from kgtool.sim.world import World
from kgtool.train.checkpoints import load_trained_agent
from kgtool.vocab import DEFAULT_VOCABULARY

runner = CliRunner()


def release_objstate(objbb: dict, all_glove: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """models/mjolnir_o.py's list_from_raw_obj, transcribed: (V, 5) [seen, mean x, mean y, union area, cos]."""
    objects = list(DEFAULT_VOCABULARY)
    objstate = torch.zeros(V, 4)
    for k, v in objbb.items():
        if k not in objects:
            continue
        i = objects.index(k)
        x1, y1, x2, y2 = v[0::4], v[1::4], v[2::4], v[3::4]
        objstate[i, 0] = 1
        objstate[i, 1] = np.sum(x1 + x2) / len(x1 + x2) / 300
        objstate[i, 2] = np.sum(y1 + y2) / len(y1 + y2) / 300
        objstate[i, 3] = abs(max(x2) - min(x1)) * abs(max(y2) - min(y1)) / 300 / 300
    cos = F.cosine_similarity(all_glove, target[None, :], dim=1)[:, None]
    return torch.cat([objstate, cos], dim=1)


def _import(tmp_path, *extra):
    ckpt = save(released_state_dict("mjolnir-o"), tmp_path / "mjolnir_o.dat")
    out = tmp_path / "o"
    r = runner.invoke(app, ["runs", "import", str(ckpt), "--format", "mjolnir-o", *extra, "--out", str(out)])
    assert r.exit_code == 0, r.output
    return load_trained_agent(ArtifactStore(out), "mjolnir-o")


@pytest.mark.parametrize("rule", ["release", "largest"])
def test_imported_logits_follow_the_box_rule_on_every_state(tmp_path, rule):
    data = release_folder(tmp_path)
    objbb = json.loads((data / "thor_v1_offline_data" / "FloorPlan1" / "objects_bb.json").read_text())
    world = World(import_savn(data)[0])
    agent = _import(tmp_path, *(["--box-rule", rule] if rule != "release" else []))
    assert agent.observation_builder.box_rule == rule and agent.config["imported"]["box_rule"] == rule
    sd = released_state_dict("mjolnir-o")
    target = DEFAULT_VOCABULARY.index("Toaster")
    differs = []
    for s, key in enumerate(world.states):
        obs = agent.observation_builder.build(world, [s], ["Toaster"])
        with torch.no_grad():
            logits, _, _ = agent.model(obs, None)
            ref, _, _, _ = release_step("mjolnir-o", sd, release_objstate(objbb[key], sd["all_glove"], sd["all_glove"][target]),
                                        None, None, torch.zeros(1, 6), torch.zeros(1, H), torch.zeros(1, H))
        differs.append(float((logits - ref).abs().max()))
    s0 = world.state_index[S0]
    if rule == "release":
        assert max(differs) < 1e-5, differs
    else:  # the two mugs of S0 are summed up differently; every other state has at most one of each type
        assert differs[s0] > 1e-4 and max(d for i, d in enumerate(differs) if i != s0) < 1e-5, differs


def test_box_rule_bad_values(tmp_path):
    ckpt = save(released_state_dict("mjolnir-o"), tmp_path / "m.dat")
    for extra, expect in ((["--format", "mjolnir-o", "--box-rule", "mean"], "--box-rule must be one of largest, release"),
                          (["--format", "nonadaptive-a3c", "--box-rule", "largest"], "has no context vector")):
        r = runner.invoke(app, ["runs", "import", str(ckpt), *extra, "--out", str(tmp_path / "o")])
        assert r.exit_code == 2 and expect in r.output and len(r.output.strip().splitlines()) == 1, r.output


def test_release_state_dict_inverts_the_import(tmp_path):
    from kgtool.train.release_import import release_state_dict

    sd = released_state_dict("mjolnir-o")
    agent = _import(tmp_path)
    back = release_state_dict(agent.model.state_dict())
    assert set(back) == set(sd)
    for k, v in sd.items():
        assert back[k].shape == v.shape and torch.equal(back[k], v.to(torch.float32)), k
    with pytest.raises(Exception, match="--prev-action index"):
        state = dict(agent.model.state_dict())
        state["embed_action.weight"] = torch.zeros(7, 10)  # an nn.Embedding of the previous action index
        release_state_dict(state)
