"""SAVN / MJOLNIR result layout: our writer against the released evaluation outputs (real data)."""

from __future__ import annotations

import pytest

from conftest import shared_path
from kgtool.errors import KgtoolError
from kgtool.evaluate import paper
from kgtool.evaluate.metrics import END_DONE, END_DONE_EARLY, END_LIMIT, EpisodeResult
from kgtool.evaluate.savn_format import SAVN_KEYS, read_savn_results, savn_summary


def ep(eid, optimal, length, success, ended, reward=1.0):
    return EpisodeResult("m", 0, eid, "kitchen", 21, "Mug", optimal, success, length, reward, ended)


def test_summary_hand_computed():
    rows = [ep("a", 5, 5, True, END_DONE, 5.0), ep("b", 5, 10, True, END_DONE, 4.0),
            ep("c", 2, 1, False, END_DONE_EARLY, -0.01), ep("d", 7, 100, False, END_LIMIT, -1.0)]
    s = savn_summary(rows, seconds=2.0)
    assert s["success"] == pytest.approx(0.5)
    assert s["spl"] == pytest.approx((1 + 0.5) / 4)
    assert s["GreaterThan/5/success"] == pytest.approx(2 / 3)
    assert s["GreaterThan/5/spl"] == pytest.approx(1.5 / 3)
    assert s["done_count"] == pytest.approx(0.75)
    assert s["ep_length"] == pytest.approx(29.0)
    assert s["total_reward"] == pytest.approx((5 + 4 - 0.01 - 1) / 4)
    assert s["total_time"] == pytest.approx(0.5)


def test_released_mjolnir_results_layout_and_paper_numbers():
    recs = read_savn_results(shared_path("mjolnir", "final_result_mjolnir_o.txt"))
    assert len(recs) == 55 and {split for _, split, _ in recs} == {"test_val"}
    # our writer produces exactly the released keys
    assert set(recs[0][2]) == set(SAVN_KEYS)
    assert set(savn_summary([ep("a", 5, 5, True, END_DONE)], seconds=1.0)) == set(SAVN_KEYS)
    # the best released checkpoint is the paper's Table 1 row, which the report prints beside ours
    name, _, best = max(recs, key=lambda r: r[2]["success"])
    assert "_5000000_" in name  # 5.0M training episodes, as mjolnir-facts.md says
    sr1, spl1, sr5, spl5 = paper.TABLE1["mjolnir-o"]
    assert round(100 * best["GreaterThan/1/success"], 1) == sr1
    assert round(100 * best["GreaterThan/1/spl"], 1) == spl1
    assert round(100 * best["GreaterThan/5/success"], 1) == sr5
    assert round(100 * best["GreaterThan/5/spl"], 1) == spl5
    # MJOLNIR-r: the released file evaluates the 1.9M checkpoint twice (the policy samples): 56.1 % and
    # 54.8 % SR; the paper printed the second. One evaluation is one draw: hence kgtool's --seeds.
    r = read_savn_results(shared_path("mjolnir", "final_result_mjolnir_r.txt"))
    runs_19m = [m for n, _, m in r if "_1900000_" in n]
    assert sorted(round(100 * m["success"], 1) for m in runs_19m) == [54.8, 56.1]
    printed = next(m for m in runs_19m if round(100 * m["success"], 1) == 54.8)
    got = [100 * printed[k] for k in ("GreaterThan/1/success", "GreaterThan/1/spl", "GreaterThan/5/success",
                                      "GreaterThan/5/spl")]
    assert got == pytest.approx(paper.TABLE1["mjolnir-r"], abs=0.1)  # the paper truncates 41.79 to 41.7


def test_bad_results_file(tmp_path):
    p = tmp_path / "r.txt"
    p.write_text('"a.dat""test"{"success": 1}\n{oops')
    with pytest.raises(KgtoolError, match=r"r.txt: not SAVN evaluation output \(line 2"):
        read_savn_results(p)
    p.write_text('"a.dat"{"success": 1}')
    with pytest.raises(KgtoolError, match="expected"):
        read_savn_results(p)


def test_the_paper_rows_are_keyed_by_registered_model_names():
    """The report looks the paper's rows up by the model's registry name (a 'scene-prior' key never matched)."""
    from kgtool.agents.registry import MODELS, model_spec

    model_spec("mjolnir-o")  # the registry's visual models are registered on first lookup
    known = set(MODELS) | {"random"}
    assert set(paper.TABLE1) <= known and set(paper.TABLE2) <= known and set(paper.PAPER_NAMES) <= known
    assert paper.TABLE1["scene-priors"] == (35.4, 10.9, 23.8, 10.7)
