"""The released MJOLNIR's own ``objects_bb.json`` layout (type keys, one flat list of boxes per type, every
state): imported, summed up by both box rules with hand-computed values, and its bad inputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from _released import MUG_A, MUG_B, S0, S45, TOASTER, release_folder
from kgtool.artifacts import ArtifactStore
from kgtool.cli import app
from kgtool.scenes.import_savn import import_savn
from kgtool.scenes.store import load_scene_set
from kgtool.sim.world import World

runner = CliRunner()
def test_type_keyed_boxes_and_both_box_rules(tmp_path):
    [scene] = import_savn(release_folder(tmp_path))
    w = World(scene)
    s0, s45 = w.state_index[S0], w.state_index[S45]
    boxes = {w.objects[int(o)].object_id: w.visible_box[j].tolist()
             for j, o in enumerate(w.visible_obj[w.visible_ptr[s0]:w.visible_ptr[s0 + 1]], w.visible_ptr[s0])}
    assert boxes == {MUG_A: [0, 0, 30, 60], MUG_B: [150, 30, 210, 90], TOASTER: [100, 100, 160, 130]}
    types = ("Mug", "Toaster", "Apple")
    largest, release = w.type_features(types), w.type_features(types, box_rule="release")
    # largest: the 60x60 mug; release: mean of the centres (15, 30) and (180, 60), the union box 210 x 90
    np.testing.assert_allclose(largest[s0, 0], [1, 180 / 300, 60 / 300, 3600 / 90000], rtol=1e-6)
    np.testing.assert_allclose(release[s0, 0], [1, 97.5 / 300, 45 / 300, 18900 / 90000], rtol=1e-6)
    # the release's own arithmetic on its flat list, for the record: np.sum(x1 + x2) / len(x1 + x2) / 300
    v = [0, 0, 30, 60, 150, 30, 210, 90]
    assert release[s0, 0, 1] == pytest.approx(sum(v[0::4] + v[2::4]) / 4 / 300)
    assert release[s0, 0, 3] == pytest.approx((max(v[2::4]) - min(v[0::4])) * (max(v[3::4]) - min(v[1::4])) / 300 / 300)
    for feats in (largest, release):  # one instance: the rules agree
        np.testing.assert_allclose(feats[s0, 1], [1, 130 / 300, 115 / 300, 1800 / 90000], rtol=1e-6)
        np.testing.assert_allclose(feats[s45, 0], [1, 60 / 300, 45 / 300, 1800 / 90000], rtol=1e-6)
        assert not feats[:, 2].any() and not feats[w.state_index["0.00|0.00|90|0"]].any()
    with pytest.raises(Exception, match="unknown box rule 'mean'"):
        w.type_features(types, box_rule="mean")


def test_box_count_not_matching_instances_is_projected(tmp_path):
    warnings: list[str] = []
    [scene] = import_savn(release_folder(tmp_path, {"Mug": [0, 0, 30, 60], "Toaster": [100, 100, 160, 130]}),
                          warnings=warnings)
    assert any("1 (state, type) box lists do not match" in x for x in warnings), warnings
    stored = scene.extras["offline"]["boxes"][S0]
    assert set(stored) == {TOASTER}


def _bad(args, out: Path) -> str:
    r = runner.invoke(app, [*args, "--out", str(out)])
    assert r.exit_code == 2, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.output
    assert not list(out.rglob("manifest.json")) and not list(out.rglob(".building-*"))
    return lines[0]


@pytest.mark.parametrize("boxes, expect", [
    ({"Mug": [0, 0, 30, 60, 150, 30]}, "state 0.00|0.00|0|0, Mug: 6 numbers; expected 4 numbers per instance"),
    ({"kitchen-corner": [0, 0, 1, 1]}, "state 0.00|0.00|0|0: key 'kitchen-corner' is neither an object type nor an objectId"),
    ({"Mug|x|y": [0, 0, 1, 1]}, "state 0.00|0.00|0|0: objectId 'Mug|x|y' does not parse"),
    ({"Mug": [0, 0, "a", 1]}, "state 0.00|0.00|0|0, Mug: 'a' is not a finite number"),
])
def test_bad_release_boxes(tmp_path, boxes, expect):
    src = release_folder(tmp_path, boxes)
    line = _bad(["scenes", "import", "--from", "savn", str(src)], tmp_path / "o")
    assert "FloorPlan1/objects_bb.json" in line and expect in line, line


def test_cli_imports_the_release_layout(tmp_path):
    out = tmp_path / "o"
    r = runner.invoke(app, ["scenes", "import", "--from", "savn", str(release_folder(tmp_path)), "--out", str(out)])
    assert r.exit_code == 0, r.output
    ss = load_scene_set(ArtifactStore(out), "savn")
    assert sorted(o.object_id for o in ss.scenes[1].objects) == sorted([MUG_A, MUG_B, TOASTER])
