"""Table 3's order judged with paired intervals (kgtool/evaluate/order.py), on hand-made episodes."""

from __future__ import annotations

from types import SimpleNamespace

from kgtool.evaluate.metrics import END_DONE, END_LIMIT, EpisodeResult, Metric
from kgtool.evaluate.order import order_blocks, variant_key, verdict


def _ep(model: str, eid: str, success: bool, optimal: int = 3, length: int = 3) -> EpisodeResult:
    return EpisodeResult(model, 0, eid, "kitchen", 21, "Mug", optimal, success, length, 5.0 if success else -0.3,
                         END_DONE if success else END_LIMIT)


def _model(label: str, name: str, partial: bool = True):
    return SimpleNamespace(label=label, model_name=name, config={"partial_reward": partial})


def test_variant_keys():
    assert variant_key("mjolnir-o", {"partial_reward": True}) == "mjolnir-o"
    assert variant_key("mjolnir-o", {"partial_reward": False}) == "mjolnir-o:no-pr"
    assert variant_key("mjolnir-o-w", None) == "mjolnir-o-w"  # a run without a config: the paper's reward
    assert variant_key("mjolnir-o", {"graph_control": "rewired"}) == "mjolnir-o:graph-rewired"
    assert variant_key("mjolnir-o", {"graph_control": None}) == "mjolnir-o"
    assert variant_key("mjolnir-o", {"partial_reward": False, "graph_control": "empty"}) == "mjolnir-o:no-pr:graph-empty"
    assert variant_key("mjolnir-o", {"graph": "outputs/graph/default/v1"}) == "mjolnir-o"  # the pipeline's record
    assert variant_key("mjolnir-o", {"graph": "outputs/graph/mjolnir/v2"}) == "mjolnir-o@mjolnir"
    assert variant_key("mjolnir-o-w", {"graph": "scenes"}) == "mjolnir-o-w@scenes"


def test_verdicts():
    assert verdict(Metric(0.1, 0.02, 0.2, 0.0, ()), strict=True) == "holds"
    assert verdict(Metric(-0.1, -0.2, -0.01, 0.0, ()), strict=False) == "reversed"
    assert verdict(Metric(0.0, -0.05, 0.05, 0.0, ()), strict=False) == "tie: holds (>=)"
    assert verdict(Metric(0.0, -0.05, 0.05, 0.0, ()), strict=True) == "not shown: the interval contains 0"
    nan = float("nan")
    assert verdict(Metric(nan, nan, nan, nan, ()), strict=True) == "no episodes"


def test_each_claim_on_hand_made_episodes():
    ids = ("e1", "e2", "e3", "e4")
    results = []
    results += [_ep("o", e, True) for e in ids]  # MJOLNIR-o: every episode on the shortest path
    results += [_ep("w", e, True) for e in ids]  # w: the same -> every difference 0
    results += [_ep("g", e, False) for e in ids]  # no-g: none
    results += [_ep("p", e, True, length=6) for e in ids]  # no partial reward: every one, at twice the length
    models = [_model("o", "mjolnir-o"), _model("g", "mjolnir-o-no-g"), _model("w", "mjolnir-o-w"),
              _model("p", "mjolnir-o", partial=False)]
    blocks, rows = order_blocks(models, results, "sampled", n_resamples=200, seed=0)
    assert [r["claim"] for r in rows] == ["mjolnir-o >= mjolnir-o-w", "mjolnir-o-w > mjolnir-o-no-g",
                                          "mjolnir-o > mjolnir-o:no-pr"]
    assert [(r["a"], r["b"]) for r in rows] == [("o", "w"), ("w", "g"), ("o", "p")]
    o_w, w_g, o_p = rows
    assert (o_w["SR L>=1"]["value"], o_w["SR L>=1"]["ci95"]) == (0.0, [0.0, 0.0])
    assert o_w["SR L>=1"]["verdict"] == "tie: holds (>=)"
    assert (w_g["SR L>=1"]["value"], w_g["SR L>=1"]["ci95"], w_g["SR L>=1"]["verdict"]) == (1.0, [1.0, 1.0], "holds")
    assert o_p["SR L>=1"]["value"] == 0.0 and o_p["SR L>=1"]["verdict"] == "not shown: the interval contains 0"
    assert o_p["SPL L>=1"]["value"] == 0.5 and o_p["SPL L>=1"]["verdict"] == "holds"  # SPL 1 against 3/6
    assert o_p["SR L>=5"]["value"] != o_p["SR L>=5"]["value"]  # no episode of optimal length >= 5: nan
    assert blocks[0] == ("h2", "Table 3's order, paired (stop: sampled)")
    table = [b for b in blocks if b[0] == "table"][0]
    assert table[2][1] == ["MJOLNIR-o w > MJOLNIR-o no-g", "w − g", "100.0 [100.0, 100.0]", "100.0 [100.0, 100.0]",
                           "—", "—", "holds"]


def test_claims_need_both_models():
    results = [_ep("o", "e1", True), _ep("g", "e1", False)]
    blocks, rows = order_blocks([_model("o", "mjolnir-o"), _model("g", "mjolnir-o-no-g")], results, "sampled",
                                n_resamples=50, seed=0)
    assert (blocks, rows) == ([], [])  # no claim compares MJOLNIR-o with no-g directly


def test_the_report_judges_table3_order(tmp_path):
    """Through write_report: scripted MJOLNIR-o and w reach the target, no-g never says Done."""
    import json
    from pathlib import Path

    from eval_helpers import DONE, MA, RL, FakeSceneSet, corridor_scene, scripted
    from kgtool.evaluate.config import EvalConfig
    from kgtool.evaluate.episodes import Episode
    from kgtool.evaluate.report import write_report
    from kgtool.evaluate.runner import run_all
    from kgtool.vocab import DEFAULT_ROOMS

    def art(ref):
        stage, name, v = ref.split("/")
        return SimpleNamespace(ref=ref, path=Path(tmp_path), stage=stage, name=name, version=int(v[1:]))

    sset = FakeSceneSet([corridor_scene(21)])
    eps = [Episode(f"kitchen-{i}", "kitchen", 21, "Mug", "0.00|0.00|0|0", 3) for i in range(6)]
    models = []
    for name, actions in (("mjolnir-o", [MA, MA, DONE]), ("mjolnir-o-w", [MA, MA, DONE]),
                          ("mjolnir-o-no-g", [MA, MA, RL])):
        m = scripted(actions, label=name)
        m.model_name, m.run, m.config = name, art(f"runs/{name}/v1"), {"partial_reward": True}
        models.append(m)
    cfg = EvalConfig(runs=tuple(m.label for m in models), random=False, stop=("sampled", "sampled+env"), seeds=1,
                     workers=1, max_steps=10, max_steps_living_room=20, bootstrap=100, trajectory_maps=0)
    traces = run_all(models, eps, sset, cfg)
    results = write_report(tmp_path, cfg=cfg, models=models, episodes=eps, traces=traces, scene_set=sset,
                           episodes_artifact=art("episodes/default/v1"), m_artifacts={}, rooms=DEFAULT_ROOMS)
    md = (tmp_path / "report.md").read_text()
    assert "## Table 3's order, paired (stop: sampled)" in md
    assert "| MJOLNIR-o w > MJOLNIR-o no-g | mjolnir-o-w − mjolnir-o-no-g | 100.0 [100.0, 100.0] |" in md
    saved = json.loads((tmp_path / "results.json").read_text())["table3_order"]
    assert [(r["stop"], r["claim"], r["SR L>=1"]["verdict"]) for r in saved] == [
        ("sampled", "mjolnir-o >= mjolnir-o-w", "tie: holds (>=)"),
        ("sampled", "mjolnir-o-w > mjolnir-o-no-g", "holds"),
        ("sampled+env", "mjolnir-o >= mjolnir-o-w", "tie: holds (>=)"),
        ("sampled+env", "mjolnir-o-w > mjolnir-o-no-g", "not shown: the interval contains 0"),
    ]
    assert [r["claim"] for r in results["table3_order"]] == [r["claim"] for r in saved]
    assert saved[0]["SR L>=5"]["verdict"] == "no episodes"  # every optimal path here is 3 steps
