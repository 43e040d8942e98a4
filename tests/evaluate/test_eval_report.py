"""The report: tables shaped like the paper's, paper rows labelled, figures that exist, machine-readable files."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from eval_helpers import DONE, MA, RL, TYPES, FakeSceneSet, corridor_scene, scripted
from kgtool.evaluate.blocks import fmt, render_html, render_markdown
from kgtool.evaluate.config import EvalConfig
from kgtool.evaluate.episodes import Episode
from kgtool.evaluate.metrics import rate
from kgtool.evaluate.models import EvalModel
from kgtool.evaluate.report import write_report
from kgtool.evaluate.runner import run_all
from kgtool.train.curve import read_run_curves
from kgtool.vocab import DEFAULT_ROOMS

START = "0.00|0.00|0|0"


def _art(ref, path):
    stage, name, v = ref.split("/")
    return SimpleNamespace(ref=ref, path=Path(path), stage=stage, name=name, version=int(v[1:]))


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    from kgtool.agents.base import RandomAgent
    from kgtool.agents.observation import ObservationBuilder

    tmp = tmp_path_factory.mktemp("eval")
    sset = FakeSceneSet([corridor_scene(21), corridor_scene(221, "living_room", target="Painting", parent="Sofa")])
    eps = [Episode(f"kitchen-{i}", "kitchen", 21, "Mug", START, 3) for i in range(4)]
    eps += [Episode(f"living_room-{i}", "living_room", 221, "Painting", START, 3) for i in range(4)]
    run_dir = tmp / "run"
    run_dir.mkdir()
    (run_dir / "validation.csv").write_text("episode,sr,episodes\n100,0.1,40\n200,0.25,40\n300,0.4,40\n")
    good = scripted([MA, MA, DONE], label="mjolnir-o")
    good.model_name = "mjolnir-o"
    good.run = _art("runs/mjolnir-o/v1", run_dir)
    ablation = scripted([MA, MA, RL], label="mjolnir-o-no-g")  # never says Done
    ablation.model_name = "mjolnir-o-no-g"
    ablation.run = _art("runs/mjolnir-o-no-g/v1", tmp)
    rnd = EvalModel("Random", "random", RandomAgent(), ObservationBuilder(TYPES, np.zeros((5, 1), np.float32)), TYPES)
    models = [good, ablation, rnd]
    cfg = EvalConfig(runs=("mjolnir-o", "mjolnir-o-no-g"), random=True, stop=("sampled", "sampled+env"), seeds=2,
                     workers=1, max_steps=20, max_steps_living_room=40, report="html", bootstrap=200,
                     trajectory_maps=2)
    traces = run_all(models, eps, sset, cfg)
    out = tmp / "out"
    out.mkdir()
    results = write_report(out, cfg=cfg, models=models, episodes=eps, traces=traces, scene_set=sset,
                           episodes_artifact=_art("episodes/default/v1", tmp), m_artifacts={},
                           rooms=DEFAULT_ROOMS)
    return out, results


def test_report_tables(report_dir):
    out, results = report_dir
    md = (out / "report.md").read_text()
    for heading in ("Table 1: model comparison", "Table 2: per room type", "Table 3: ablations",
                    "Artifacts used", "The paper's Table 1 in full"):
        assert heading in md
    # our MJOLNIR-o always succeeds optimally: 100 % SR and SPL, a zero-width interval
    row = next(line for line in md.splitlines() if line.startswith("| mjolnir-o |"))
    assert row.split("|")[2].strip() == "100.0 [100.0, 100.0] ±0.0"
    # the paper's figures are beside ours and labelled
    assert "| *paper: MJOLNIR-o (AI2-THOR, not our scenes)* | 65.3 | 21.1 | 50.0 | 20.9 |" in md
    assert "*paper: MJOLNIR-o (no_g) (AI2-THOR, not our scenes)*" in md
    assert "*paper: Random (AI2-THOR, not our scenes)*" in md
    # Table 2 in the paper's room order (bathroom, bedroom, kitchen, living room: only two present here)
    assert "| Model | Kitchen SR / SPL | Living room SR / SPL | Average SR / SPL |" in md
    # the ablation never says Done: 0 under "sampled", 100 under "sampled+env"
    t3 = md.split("Table 3: ablations")[1].split("##")[0]
    assert re.search(r"\| sampled \| mjolnir-o-no-g \| 0\.0 \[0\.0, 0\.0\] ±0\.0 / 0\.0", t3)
    assert re.search(r"\| sampled\+env \| mjolnir-o-no-g \| 100\.0 \[100\.0, 100\.0\] ±0\.0 / ", t3)
    assert results["table1"]["mjolnir-o"]["SR L>=1"] == 100.0
    assert results["table1"]["mjolnir-o-no-g"]["SR L>=1"] == 0.0


def test_report_links_existing_images(report_dir):
    out, _ = report_dir
    md = (out / "report.md").read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert set(links) == {"figures/learning_curves.png", "figures/sr_spl_by_room.png", "figures/trajectories.png",
                          "figures/action_mix.png"}
    for link in links:
        data = (out / link).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    html = (out / "report.html").read_text()
    assert html.count("<table>") == md.count("\n|---|") == 10
    assert all(f'src="{link}"' in html for link in links)


def test_machine_readable_files(report_dir):
    out, results = report_dir
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    assert len(rows) == 2 * 3 * 2 * 8  # stop rules x models x seeds x episodes
    assert {r["stop"] for r in rows} == {"sampled", "sampled+env"}
    js = json.loads((out / "results.json").read_text())
    assert js["results"]["sampled"]["mjolnir-o"]["rooms"]["kitchen"]["L>=1"]["sr"]["value"] == 1.0
    assert js["results"]["sampled"]["mjolnir-o"]["overall"]["L>=5"]["n"] == 0
    traj = json.loads((out / "trajectories.json").read_text())
    assert traj["states"]["mjolnir-o"]["kitchen-0"] == [START, "0.00|0.25|0|0", "0.00|0.50|0|0"]


def test_run_curves_read_from_the_logs(tmp_path):
    assert read_run_curves(tmp_path) is None
    (tmp_path / "validation.csv").write_text("episode,sr,episodes\n20,0.5,8\n10,0.25,8\n")
    assert read_run_curves(tmp_path) == {"val": ([10.0, 20.0], [25.0, 50.0])}
    (tmp_path / "episodes.csv").write_text("episode,success\n" + "".join(f"{i},{i % 2}\n" for i in range(1, 41)))
    curves = read_run_curves(tmp_path)
    assert curves["train"][0][0] == 2.0 and curves["train"][1][0] == 50.0  # window 2: episodes 1 (fail), 2 (success)
    assert "reward" not in curves  # no reward column
    (tmp_path / "episodes.csv").write_text("episode,success,reward\n4,1,5.0\n1,0,-1.0\n3,1,4.0\n2,0,-2.0\n")
    curves = read_run_curves(tmp_path)  # 4 rows: window 1, sorted by episode
    assert curves["train"] == ([1.0, 2.0, 3.0, 4.0], [0.0, 0.0, 100.0, 100.0])
    assert curves["reward"] == ([1.0, 2.0, 3.0, 4.0], [-1.0, -2.0, 4.0, 5.0])


def test_render_and_format():
    blocks = [("h1", "T"), ("p", "a **b** `c`"), ("table", ["x", "y"], [[1, "a|b"]]), ("img", "f.png", "alt")]
    md = render_markdown(blocks)
    assert md == "# T\n\na **b** `c`\n\n| x | y |\n|---|---|\n| 1 | a\\|b |\n\n![alt](f.png)\n"
    html = render_html(blocks, "T")
    assert "<p>a <b>b</b> <code>c</code></p>" in html and '<img src="f.png" alt="alt">' in html
    assert fmt(rate(np.array([1.0, 0.0]))).startswith("50.0 [")


def test_paired_differences_table(report_dir):
    out, results = report_dir
    md = (out / "report.md").read_text()
    assert "## Paired differences against mjolnir-o (stop: sampled)" in md
    # mjolnir-o always succeeds, the ablation never: +100 points on every episode, a zero-width interval
    assert "| mjolnir-o − mjolnir-o-no-g | 100.0 [100.0, 100.0] | 100.0 [100.0, 100.0] | — | — |" in md
    assert results["paired"][0]["SR L>=1"]["value"] == 1.0


def test_per_target_table(report_dir):
    out, _ = report_dir
    md = (out / "report.md").read_text()
    assert "| Room | Target | episodes | mjolnir-o | mjolnir-o-no-g | Random |" in md
    assert "| Kitchen | Mug | 4 | 100.0 | 0.0 |" in md
    html = (out / "report.html").read_text()
    assert "<i>paper: MJOLNIR-o (AI2-THOR, not our scenes)</i>" in html


def test_identical_policies_are_flagged(tmp_path):
    """Two copies of one scripted policy: the paired table says their episodes are identical."""
    sset = FakeSceneSet([corridor_scene(21)])
    eps = [Episode(f"kitchen-{i}", "kitchen", 21, "Mug", START, 3) for i in range(3)]
    a, b = scripted([MA, MA, DONE], label="a"), scripted([MA, MA, DONE], label="b")
    cfg = EvalConfig(runs=("a", "b"), workers=1, bootstrap=50, trajectory_maps=1)
    traces = run_all([a, b], eps, sset, cfg)
    write_report(tmp_path, cfg=cfg, models=[a, b], episodes=eps, traces=traces, scene_set=sset,
                 episodes_artifact=_art("episodes/default/v1", tmp_path), m_artifacts={}, rooms=DEFAULT_ROOMS)
    md = (tmp_path / "report.md").read_text()
    assert "| a − b (identical episodes) | 0.0 [0.0, 0.0] |" in md
    assert "b: every episode ended exactly as for a" in md


def test_savn_layout_file(report_dir):
    out, _ = report_dir
    savn = json.loads((out / "savn_results.json").read_text())
    m = savn["sampled"]["mjolnir-o"]
    assert m["success"] == 1.0 and m["GreaterThan/1/spl"] == 1.0 and m["ep_length"] == 3.0
    assert m["GreaterThan/5/success"] is None  # no episode with l >= 5 here: null, not a made-up 0
    assert m["done_count"] == 1.0 and m["total_time"] > 0
    assert savn["sampled+env"]["mjolnir-o-no-g"]["done_count"] == 0.0


def test_each_model_against_random(report_dir):
    """mjolnir-o always succeeds: better than Random; the ablation never does: not better, and marked so."""
    from kgtool.evaluate.versus_random import not_better_lines

    out, results = report_dir
    md = (out / "report.md").read_text()
    assert "## Against Random (stop: sampled)" in md
    rows = {r["model"]: r for r in results["versus_random"]}
    assert set(rows) == {"mjolnir-o", "mjolnir-o-no-g"}
    assert rows["mjolnir-o"]["better_than_random"] is True and rows["mjolnir-o-no-g"]["better_than_random"] is False
    random_sr = results["table1"]["Random"]["SR L>=1"] / 100
    weak = rows["mjolnir-o-no-g"]["SR L>=1 minus Random"]
    assert weak["value"] == pytest.approx(-random_sr) and weak["ci95"][1] <= 0
    assert rows["mjolnir-o"]["SR L>=1 minus Random"]["value"] == pytest.approx(1 - random_sr)
    assert "**Not better than Random** on the paired interval: mjolnir-o-no-g." in md
    lo, hi = weak["ci95"]
    assert not_better_lines(results["versus_random"]) == [
        f"  not better than Random: mjolnir-o-no-g (SR L>=1 {-100 * random_sr + 0.0:+.1f} points against Random on the same "
        f"episodes, paired 95 % interval [{100 * lo:+.1f}, {100 * hi:+.1f}])"]
