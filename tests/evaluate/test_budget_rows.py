"""The page's rows at fixed episode budgets (kgtool.evaluate.budget_rows) on hand-made results files."""

from __future__ import annotations

import csv
import json

from kgtool.evaluate.budget_rows import budget_rows, episode_budget, with_controls
from kgtool.evaluate.pooling import load_results
from kgtool.evaluate.verdicts import build_rows


def _row(label, i, success):
    return {"stop": "sampled", "model": label, "seed": 0, "episode_id": f"e{i}", "target": "Mug",
            "optimal_length": 3, "success": bool(success), "spl": float(success)}


def _file(models, outcomes, controls=None, episodes=40000, minutes=None):
    """``models`` [(label, variant)], ``outcomes`` {label: [success...]}, ``controls`` {"<label> [c]": [...]}."""
    return {"models": [{"label": lab, "model": kind.split(":")[0].split("@")[0], "variant": kind,
                        "run": f"runs/{lab}/v1",
                        "budget_episodes": episodes, "budget_minutes": minutes} for lab, kind in models]
            + [{"label": "Random", "model": "random", "variant": "random", "run": None}],
            "config": {"runs": [lab for lab, _ in models], "stop": ["sampled"], "seeds": 1, "random": True,
                       "graph_controls": controls is not None},
            "episodes": "episodes/pipeline-250/v1", "scenes": "scenes/builtin/v1",
            "episode_rows": [_row(lab, i, s) for lab, seq in outcomes.items() for i, s in enumerate(seq)],
            "control_rows": [_row(lab, i, s) for lab, seq in (controls or {}).items() for i, s in enumerate(seq)]}


def test_a_files_budget_is_its_runs_one_episode_budget():
    assert episode_budget(_file([("o", "mjolnir-o")], {})) == 40000
    assert episode_budget(_file([("o", "mjolnir-o")], {}, episodes=None, minutes=7.5)) is None  # wall clock
    mixed = _file([("o", "mjolnir-o")], {})
    mixed["models"][0] = {**mixed["models"][0], "budget_episodes": 10000}
    mixed["models"].append({**mixed["models"][0], "label": "o2", "budget_episodes": 20000})
    assert episode_budget(mixed) is None
    old = _file([("o", "mjolnir-o")], {})  # a results file from before the budget fields
    for m in old["models"]:
        m.pop("budget_episodes", None), m.pop("budget_minutes", None)
    assert episode_budget(old) is None


def test_controls_become_models_of_their_own_kind():
    f = with_controls(_file([("o", "mjolnir-o")], {"o": [1, 1]}, {"o [empty]": [0, 1]}))
    assert [(m["label"], m["variant"]) for m in f["models"]][-1] == ("o [empty]", "mjolnir-o [empty]")
    assert len(f["episode_rows"]) == 4


def test_rows_of_one_budget_with_exact_differences():
    f = _file([("o-s0", "mjolnir-o"), ("o-s1", "mjolnir-o"), ("ng", "mjolnir-o-no-g"),
               ("emp", "mjolnir-o:graph-empty")],
              {"o-s0": [1, 1, 1, 0], "o-s1": [1, 1, 0, 0], "ng": [0, 0, 0, 0], "emp": [1, 1, 1, 1]},
              {"o-s0 [empty]": [1, 0, 1, 0], "o-s1 [empty]": [1, 0, 0, 0],
               "o-s0 [rewired]": [1, 1, 1, 0], "o-s1 [rewired]": [1, 1, 0, 0]})
    rows = {r.claim: r for r in budget_rows([f])}
    assert rows["40,000 episodes: MJOLNIR-o SR L>=1"].figure.startswith("62.5 [")  # 5 of 8 (two runs)
    no_g = rows["40,000 episodes: MJOLNIR-o > no-g (SR L>=1)"]
    assert no_g.figure.startswith("+62.5 [") and no_g.paper == "65.3 vs 59.0 (+6.3 pp)"
    empty = rows["40,000 episodes: MJOLNIR-o > MJOLNIR-o trained on an empty graph (SR L>=1)"]
    assert empty.figure.startswith("-37.5 [") and empty.verdict != "holds"
    relies = rows["40,000 episodes: MJOLNIR-o relies on its graph: own − empty graph at test time (SR L>=1)"]
    assert relies.figure.startswith("+25.0 [")  # per episode (0, 1, 0, 0): only e1 changes, by 1, in both runs
    same = rows["40,000 episodes: MJOLNIR-o relies on its graph: own − rewired graph at test time (SR L>=1)"]
    assert same.figure.startswith("+0.0 [+0.0, +0.0]") and same.verdict == "not shown: interval crosses 0"
    assert not any("w (SR" in c or "without partial" in c for c in rows)  # absent kinds give no rows
    assert "--graph-controls" in relies.command


def test_budgets_in_order_and_graph_sources():
    small = _file([("o", "mjolnir-o"), ("np", "mjolnir-o:no-pr")], {"o": [1, 1], "np": [0, 1]}, episodes=10000)
    big = _file([("m", "mjolnir-o@mjolnir"), ("emp", "mjolnir-o:graph-empty")], {"m": [1, 1], "emp": [0, 0]},
                {"m [empty]": [1, 0]})
    claims = [r.claim for r in budget_rows([big, small])]
    assert claims == [
        "10,000 episodes: MJOLNIR-o SR L>=1",
        "10,000 episodes: MJOLNIR-o > MJOLNIR-o without partial rewards (SR L>=1)",
        "40,000 episodes: MJOLNIR-o > MJOLNIR-o trained on an empty graph (SR L>=1)",
        "40,000 episodes: MJOLNIR-o on graph mjolnir, SR L>=1",
        "40,000 episodes: MJOLNIR-o on graph mjolnir > trained on an empty graph (SR L>=1)",
        "40,000 episodes: MJOLNIR-o relies on graph mjolnir: own − empty graph at test time (SR L>=1)",
    ]
    rows = {r.claim: r for r in budget_rows([big, small])}
    assert rows[claims[1]].figure.startswith("+50.0 [")
    assert rows[claims[2]].figure.startswith("not measured")  # the default graph's MJOLNIR-o is not in that file
    assert rows[claims[4]].figure.startswith("+100.0 [")


def test_budget_files_leave_the_papers_rows_as_they_were():
    old = _file([("o", "mjolnir-o"), ("ng", "mjolnir-o-no-g")], {"o": [1, 1], "ng": [0, 1]}, episodes=None, minutes=7.5)
    new = _file([("o", "mjolnir-o"), ("ng", "mjolnir-o-no-g")], {"o": [0, 0], "ng": [1, 1]})
    alone = {r.claim: r.figure for r in build_rows([old])}
    both = {r.claim: r.figure for r in build_rows([old, new])}
    assert {c: both[c] for c in alone} == alone
    assert both["40,000 episodes: MJOLNIR-o > no-g (SR L>=1)"].startswith("-100.0 [")


def test_control_rows_are_read_beside_the_results(tmp_path):
    (tmp_path / "results.json").write_text(json.dumps({"models": []}))
    fields = ["stop", "model", "seed", "episode_id", "target", "optimal_length", "success", "spl"]
    for name, label in (("episodes.csv", "o"), ("graph_controls.csv", "o [empty]")):
        with open(tmp_path / name, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=fields)
            w.writeheader()
            w.writerow({"stop": "sampled", "model": label, "seed": 0, "episode_id": "e0", "target": "Mug",
                        "optimal_length": 2, "success": "True", "spl": 0.5})
    data = load_results(tmp_path / "results.json")
    assert [r["model"] for r in data["control_rows"]] == ["o [empty]"]
    assert data["control_rows"][0]["spl"] == 0.5
    (tmp_path / "graph_controls.csv").unlink()
    assert "control_rows" not in load_results(tmp_path / "results.json")


def test_mjolnir_zs_beside_mjolnir_o_at_a_budget():
    f = _file([("z", "mjolnir-zs"), ("o", "mjolnir-o")], {"z": [1, 1, 1, 0], "o": [1, 0, 1, 0]},
              {"z [empty]": [0, 1, 1, 0], "z [rewired]": [1, 1, 1, 0]})
    rows = {r.claim: r for r in budget_rows([f])}
    assert rows["40,000 episodes: mjolnir-zs > MJOLNIR-o (SR L>=1)"].figure.startswith("+25.0 [")  # e1 only
    relies = rows["40,000 episodes: mjolnir-zs relies on its graph: own − empty graph at test time (SR L>=1)"]
    assert relies.figure.startswith("+25.0 [")  # e0 only
    assert rows["40,000 episodes: mjolnir-zs relies on its graph: own − rewired graph at test time (SR L>=1)"
                ].figure.startswith("+0.0 [+0.0, +0.0]")


def test_the_same_runs_in_two_files_are_compared_once():
    f = _file([("o", "mjolnir-o")], {"o": [1, 1, 0, 0]}, {"o [empty]": [0, 1, 0, 0]})
    again = _file([("o", "mjolnir-o"), ("z", "mjolnir-zs")], {"o": [1, 1, 0, 0], "z": [1, 1, 1, 1]},
                  {"o [empty]": [0, 1, 0, 0]})
    rows = {r.claim: r for r in budget_rows([f, again])}
    relies = rows["40,000 episodes: MJOLNIR-o relies on its graph: own − empty graph at test time (SR L>=1)"]
    assert "(4 episodes, 1 file(s))" in relies.figure  # not 8 episodes from 2 files
