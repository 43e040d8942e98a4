"""The convergence figure and numbers of `kgtool eval` (kgtool.evaluate.convergence) on hand-made runs' logs."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from eval_helpers import DONE, MA, FakeSceneSet, corridor_scene, scripted
from kgtool.evaluate.blocks import render_markdown
from kgtool.evaluate.config import EvalConfig
from kgtool.evaluate.convergence import (
    HOW_TO,
    convergence_section,
    difference_interval,
    model_convergence,
    newcombe_interval,
    run_point,
)
from kgtool.evaluate.episodes import Episode
from kgtool.evaluate.plots import seed_band
from kgtool.evaluate.report import write_report
from kgtool.evaluate.runner import run_all
from kgtool.train.curve import convergence_points
from kgtool.vocab import DEFAULT_ROOMS

PNG = b"\x89PNG\r\n\x1a\n"
HEADER = "episode,sr,spl,length,reward,episodes,checkpoint,best,frames,wall_s,cpu_s,train_sr,train_episodes\n"
# two MJOLNIR-o seeds: a stops at 200 episodes, b goes on to 300; their last common validation is at 200
RUN_A = [(100, 0.25, 20, 10.0, 0.5, 20), (200, 0.35, 20, 20.0, 0.9, 20)]
RUN_B = [(100, 0.20, 20, 12.0, 0.4, 20), (200, 0.30, 20, 25.0, 0.8, 20), (300, 0.40, 20, 37.0, 0.95, 20)]
RUN_SP = [(100, 0.30, 50, 9.0, 0.6, 50), (250, 0.36, 50, 30.0, 0.9, 50)]  # one Scene Priors run


def _write_log(folder: Path, rows) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "validation.csv").write_text(HEADER + "".join(
        f"{e},{sr:.4f},0,0,0,{n},c.pt,0,0,1.0,{cpu},{tr:.4f},{tn}\n" for e, sr, n, cpu, tr, tn in rows))
    return folder


def _model(label, kind, folder, config=None):
    return SimpleNamespace(label=label, model_name=kind, config=config or {"model": kind},
                           run=SimpleNamespace(ref=f"runs/{label}/v1", path=folder))


def test_newcombe_interval_matches_newcombes_published_examples():
    # Newcombe (1998), Statistics in Medicine 17:873, Table II, method 10
    d, lo, hi = newcombe_interval(56, 70, 48, 80)
    assert (round(d, 4), round(lo, 4), round(hi, 4)) == (0.2, 0.0524, 0.3339)
    d, lo, hi = newcombe_interval(9, 10, 3, 10)
    assert (round(d, 4), round(lo, 4), round(hi, 4)) == (0.6, 0.1705, 0.8090)


def test_difference_of_two_gaps_by_mover():
    d, lo, hi = difference_interval((0.5, 0.3, 0.7), (0.1, 0.0, 0.25))
    # 0.4 -/+ sqrt(0.2^2 + 0.15^2) = 0.25 below, sqrt(0.2^2 + 0.1^2) = 0.2236 above
    assert (round(d, 4), round(lo, 4), round(hi, 4)) == (0.4, 0.15, 0.6236)


def test_gap_at_the_last_common_validation_pools_the_seeds(tmp_path):
    a, b = _write_log(tmp_path / "a", RUN_A), _write_log(tmp_path / "b", RUN_B)
    old = tmp_path / "old"
    old.mkdir()
    (old / "validation.csv").write_text("episode,sr,episodes\n100,0.5,8\n")  # before the columns: left out
    entry = model_convergence("mjolnir-o", [("a", "runs/a/v1", convergence_points(a)),
                                            ("b", "runs/b/v1", convergence_points(b)),
                                            ("old", "runs/old/v1", convergence_points(old))])
    assert entry["episode"] == 200 and [r["label"] for r in entry["runs"]] == ["a", "b"]
    assert [(r["episode"], r["train_successes"], r["train_episodes"], r["val_successes"], r["val_episodes"])
            for r in entry["runs"]] == [(200, 18, 20, 7, 20), (200, 16, 20, 6, 20)]
    # pooled: 34/40 on training floorplans, 13/40 on validation ones; Wilson 34/40 [0.7093, 0.9294], 13/40
    # [0.2008, 0.4798]: 0.525 - sqrt(0.1407^2 + 0.1548^2), 0.525 + sqrt(0.0794^2 + 0.1242^2)
    assert (entry["train_sr"], entry["val_sr"]) == (0.85, 0.325)
    assert round(entry["gap"], 4) == 0.525 and [round(v, 4) for v in entry["gap_ci95"]] == [0.3158, 0.6724]
    assert (round(entry["gap_min"], 4), round(entry["gap_max"], 4)) == (0.5, 0.55)
    assert entry["paper"].startswith("training and test SR rise together")
    assert model_convergence("mjolnir-o", [("old", "runs/old/v1", [])]) is None


def test_runs_validated_on_different_schedules_take_their_last_validation_before_the_common_end(tmp_path):
    late = _write_log(tmp_path / "late", [(150, 0.5, 10, 1.0, 0.5, 10), (250, 0.6, 10, 2.0, 0.7, 10)])
    a = _write_log(tmp_path / "a", RUN_A)
    entry = model_convergence("m", [("a", "ra", convergence_points(a)), ("late", "rl", convergence_points(late))])
    assert entry["episode"] == 200 and [r["episode"] for r in entry["runs"]] == [200, 150]
    assert run_point(convergence_points(late), 100) is None


def test_seed_band_is_min_max_over_runs_on_their_common_range():
    x, mean, lo, hi = seed_band([([100, 200], [50, 90]), ([100, 200, 300], [40, 80, 95])])
    assert (x.tolist(), mean.tolist(), lo.tolist(), hi.tolist()) == ([100, 200], [45, 85], [40, 80], [50, 90])
    x, mean, lo, hi = seed_band([([100, 200], [50, 90]), ([150, 250], [60, 80])])
    # at 150: a 70 (interpolated), b 60; at 200: a 90, b 70 (interpolated)
    assert x.tolist() == [150, 200] and mean.tolist() == [65, 80] and lo.tolist() == [60, 70]
    assert seed_band([([1, 2], [0, 0]), ([3, 4], [0, 0])]) is None


def test_section_table_figure_and_entries(tmp_path):
    models = [_model("o-s0", "mjolnir-o", _write_log(tmp_path / "a", RUN_A)),
              _model("o-s1", "mjolnir-o", _write_log(tmp_path / "b", RUN_B)),
              _model("sp", "scene-priors", _write_log(tmp_path / "sp", RUN_SP)),
              SimpleNamespace(label="Random", model_name="random", config=None, run=None)]
    figures: dict[str, str] = {}
    (tmp_path / "figs").mkdir()
    blocks, entries = convergence_section(models, tmp_path / "figs", figures)
    assert list(entries) == ["mjolnir-o", "scene-priors"]
    assert figures == {"convergence": "figures/convergence.png"}
    assert (tmp_path / "figs" / "convergence.png").read_bytes()[:8] == PNG
    md = render_markdown(blocks)
    assert md.startswith("## Convergence: SR on training floorplans against validation floorplans\n")
    assert ("| mjolnir-o | 2 | 200 | 85.0 (40) | 32.5 (40) | +52.5 [+31.6, +67.2] | +50.0 to +55.0 | training and "
            "test SR rise together within 5M episodes, then saturate (no overfitting) |") in md
    # Scene Priors: 45/50 against 18/50 at 250 episodes
    assert ("| scene-priors | 1 | 250 | 90.0 (50) | 36.0 (50) | +54.0 [+36.1, +67.1] | — | about 90 % on training "
            "vs 35 % on test floorplans (gap about +55 pp: overfits) |") in md
    assert "Newcombe hybrid score interval" in md and "![" in md


def test_section_without_the_columns_says_how_to_get_them(tmp_path):
    plain = tmp_path / "plain"
    plain.mkdir()
    (plain / "validation.csv").write_text("episode,sr,episodes\n100,0.5,8\n")
    figures: dict[str, str] = {}
    blocks, entries = convergence_section([_model("o", "mjolnir-o", plain)], tmp_path, figures)
    assert entries == {} and figures == {} and not (tmp_path / "convergence.png").exists()
    assert blocks[1] == ("p", HOW_TO) and "`kgtool train --train-sr-episodes N`" in HOW_TO


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("conv")
    sset = FakeSceneSet([corridor_scene(21)])
    eps = [Episode(f"kitchen-{i}", "kitchen", 21, "Mug", "0.00|0.00|0|0", 3) for i in range(2)]
    models = []
    for label, kind, rows in (("o-s0", "mjolnir-o", RUN_A), ("o-s1", "mjolnir-o", RUN_B), ("sp", "scene-priors", RUN_SP)):
        m = scripted([MA, MA, DONE], label=label)
        m.model_name = kind
        m.run = SimpleNamespace(ref=f"runs/{label}/v1", path=_write_log(tmp / label, rows), name=label, version=1)
        models.append(m)
    cfg = EvalConfig(runs=("o-s0", "o-s1", "sp"), random=False, stop=("sampled",), seeds=1, workers=1, max_steps=20,
                     max_steps_living_room=40, bootstrap=50, trajectory_maps=1)
    out = tmp / "out"
    out.mkdir()
    results = write_report(out, cfg=cfg, models=models, episodes=eps, traces=run_all(models, eps, sset, cfg),
                           scene_set=sset, episodes_artifact=SimpleNamespace(ref="episodes/default/v1", path=tmp),
                           m_artifacts={}, rooms=DEFAULT_ROOMS)
    return out, results


def test_report_and_results_json_carry_the_convergence(evaluated):
    out, results = evaluated
    md = (out / "report.md").read_text()
    assert "## Convergence: SR on training floorplans against validation floorplans" in md
    assert "| mjolnir-o | 2 | 200 | 85.0 (40) | 32.5 (40) | +52.5 [+31.6, +67.2] |" in md
    assert "![SR on training floorplans" in md and "(figures/convergence.png)" in md
    assert (out / "figures" / "convergence.png").read_bytes()[:8] == PNG
    js = json.loads((out / "results.json").read_text())
    assert js == json.loads(json.dumps(js)) and set(js["convergence"]) == {"mjolnir-o", "scene-priors"}
    o = js["convergence"]["mjolnir-o"]
    assert (o["episode"], o["train_episodes"], o["val_episodes"]) == (200, 40, 40)
    assert round(o["gap"], 4) == 0.525 and [round(v, 4) for v in o["gap_ci95"]] == [0.3158, 0.6724]
    assert [r["run"] for r in o["runs"]] == ["runs/o-s0/v1", "runs/o-s1/v1"]
    assert js["figures"]["convergence"] == "figures/convergence.png"
    assert results["convergence"]["scene-priors"]["runs"][0]["train_successes"] == 45
    assert np.isclose(js["convergence"]["scene-priors"]["gap"], 0.54)
