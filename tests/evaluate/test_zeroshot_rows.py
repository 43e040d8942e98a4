"""The page's zero-shot rows (kgtool.evaluate.zeroshot_rows) on hand-made results files."""

from __future__ import annotations

from kgtool.evaluate.verdicts import build_rows
from kgtool.evaluate.zeroshot_rows import held_out_kinds, split_name, split_of, zeroshot_rows

SPLIT = ["Laptop", "Pillow", "Toaster", "ToiletPaper"]  # ssnet-18-4


def _row(label, i, success):
    return {"stop": "sampled", "model": label, "seed": 0, "episode_id": f"e{i}", "target": "Toaster",
            "optimal_length": 3, "success": bool(success), "spl": float(success)}


def _file(models, outcomes, controls=None, targets=SPLIT):
    """``models`` [(label, variant, held out?)], ``outcomes`` {label: [success...]}, ``controls`` likewise."""
    return {"models": [{"label": lab, "model": kind.split(":")[0], "variant": kind, "run": f"runs/{lab}/v1",
                        "budget_episodes": 40000, "budget_minutes": None,
                        "holdout_targets": list(targets) if held else [],
                        "evaluated_held_out": list(targets) if held else []} for lab, kind, held in models]
            + [{"label": "Random", "model": "random", "variant": "random", "run": None}],
            "config": {"runs": [lab for lab, _, _ in models], "stop": ["sampled"], "seeds": 1, "random": True,
                       "graph_controls": controls is not None},
            "episodes": "episodes/ssnet-18-4/v1", "scenes": "scenes/builtin/v1", "episode_targets": list(targets),
            "episode_rows": [_row(lab, i, s) for lab, seq in outcomes.items() for i, s in enumerate(seq)],
            "control_rows": [_row(lab, i, s) for lab, seq in (controls or {}).items() for i, s in enumerate(seq)]}


def test_a_split_is_named_by_its_held_out_types():
    assert split_name(["ToiletPaper", "Toaster", "Pillow", "Laptop"]) == "ssnet-18-4"
    assert split_name(["Vase", "CD", "Towel", "Mug"]) == "CD/Mug/Towel/Vase"


def test_only_a_run_that_held_out_every_target_of_the_episodes_is_held_out():
    f = _file([("ho", "mjolnir-zs", True), ("all", "mjolnir-zs", False)], {})
    f["models"].append({**f["models"][0], "label": "part", "evaluated_held_out": ["Laptop"]})
    kinds = [m["variant"] for m in held_out_kinds(f)["models"]]
    assert kinds == ["mjolnir-zs held out", "mjolnir-zs", "random", "mjolnir-zs"]


def test_rows_of_a_split_with_exact_values():
    f = _file([("ho", "mjolnir-zs", True), ("all", "mjolnir-zs", False), ("o", "mjolnir-o", False),
               ("ho-empty", "mjolnir-zs:graph-empty", True)],
              {"ho": [1, 1, 1, 0], "all": [1, 1, 1, 1], "o": [1, 0, 0, 0], "Random": [0, 0, 0, 1],
               "ho-empty": [1, 0, 0, 0]},
              {"ho [empty]": [1, 1, 0, 0], "ho [rewired]": [1, 1, 1, 0]})
    rows = {r.claim: r for r in zeroshot_rows([f])}
    at = "zero-shot, ssnet-18-4"
    assert rows[f"{at} held out: mjolnir-zs SR L>=1"].figure.startswith("75.0 [")  # 3 of 4
    assert rows[f"{at}: mjolnir-zs held out > Random (SR L>=1)"].figure.startswith("+50.0 [")  # (1, 1, 1, -1) / 4
    share = rows[f"{at}: mjolnir-zs held out, share of its SR trained on those targets"]
    assert share.figure == "75.0 / 100.0 = 75 %"
    assert rows[f"{at}: mjolnir-zs held out > MJOLNIR-o trained on those targets (SR L>=1)"].figure.startswith(
        "+50.0 [")
    empty = rows[f"{at}: mjolnir-zs held out relies on its graph: own − empty graph at test time (SR L>=1)"]
    assert empty.figure.startswith("+25.0 [")  # only e2 changes
    rewired = rows[f"{at}: mjolnir-zs held out relies on its graph: own − rewired graph at test time (SR L>=1)"]
    assert rewired.figure.startswith("+0.0 [+0.0, +0.0]") and rewired.verdict == "not shown: interval crosses 0"
    assert rows[f"{at}: mjolnir-zs held out > trained on an empty graph (SR L>=1)"].figure.startswith("+50.0 [")
    assert len(rows) == 7


def test_held_out_files_stay_out_of_the_budget_rows_and_files_without_a_held_out_run_give_none():
    held = _file([("ho", "mjolnir-zs", True), ("o", "mjolnir-o", False)], {"ho": [1, 1], "o": [0, 0]})
    claims = [r.claim for r in build_rows([held])]
    assert "zero-shot, ssnet-18-4 held out: mjolnir-zs SR L>=1" in claims
    assert not any(c.startswith("40,000 episodes") for c in claims)  # MJOLNIR-o here ran on held-out targets only
    assert zeroshot_rows([_file([("o", "mjolnir-o", False)], {"o": [1]})]) == []


def test_a_run_holding_out_every_type_the_episodes_have_is_held_out_when_the_list_lacks_one():
    present = ["Laptop", "Pillow", "ToiletPaper"]  # ALFRED's layouts have no Toaster
    f = _file([("ho", "mjolnir-zs", True)], {})
    f["models"][0]["evaluated_held_out"] = present
    f["evaluated_targets"] = present
    assert [m["variant"] for m in held_out_kinds(f)["models"]] == ["mjolnir-zs held out", "random"]
    del f["evaluated_targets"]  # a file from before the field: every type asked for must be held out
    assert [m["variant"] for m in held_out_kinds(f)["models"]] == ["mjolnir-zs", "random"]


def test_another_scene_set_is_its_own_split_and_never_pools_with_the_builtin_one():
    builtin = _file([("ho", "mjolnir-zs", True)], {"ho": [1, 1, 1, 1]})
    alfred = {**_file([("al", "mjolnir-zs", True)], {"al": [0, 0, 0, 1]}), "scenes": "scenes/alfred/v1"}
    assert [split_of(f) for f in (builtin, alfred)] == ["ssnet-18-4", "ssnet-18-4 on scenes alfred"]
    rows = {r.claim: r.figure for r in zeroshot_rows([builtin, alfred])}
    assert rows["zero-shot, ssnet-18-4 held out: mjolnir-zs SR L>=1"].startswith("100.0 [")
    assert rows["zero-shot, ssnet-18-4 on scenes alfred held out: mjolnir-zs SR L>=1"].startswith("25.0 [")
