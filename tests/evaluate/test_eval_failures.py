"""Where episodes fail: outcomes, parents, path ratios and the action mix on hand-made corridor episodes."""

from __future__ import annotations

import csv
import json
from types import SimpleNamespace

import pytest

from eval_helpers import DONE, LD, LU, MA, RL, RR, FakeSceneSet, corridor_scene, scripted
from kgtool.evaluate import failures as F
from kgtool.evaluate.episodes import Episode
from kgtool.evaluate.runner import run_episodes

START = "0.00|0.00|0|0"

# (plan, step limit) -> what the corridor makes of it (eval_helpers.corridor_scene: the Mug is first visible
# two MoveAhead from the start, optimal 3 nodes; the CounterTop parent lies to the right of the start cell)
PLANS = {
    "A": ([MA, MA, DONE], 100),  # success, optimal: length 3, first sight at node 3
    "G": ([RL, RR, MA, MA, DONE], 100),  # success after a detour: length 5, first sight at node 5
    "B": ([DONE], 100),  # Done at the start: target never seen, no parent seen
    "C": ([RL], 3),  # turns left (315, 270, 225) to the limit: never seen, no parent
    "D": ([RR], 3),  # turns right (45, 90, 135): never seen, the CounterTop seen
    "E": ([MA, MA, RL, RL, DONE], 100),  # sees the Mug at node 3, turns away to 270, Done: seen, not stopped on
    "F": ([MA, MA, RL, RL], 6),  # the same without Done, to the limit
}


@pytest.fixture(scope="module")
def traces():
    world = FakeSceneSet([corridor_scene()]).world(21)
    out = {}
    for name, (plan, limit) in PLANS.items():
        ep = Episode(f"k-{name}", "kitchen", 21, "Mug", START, 3)
        (t,) = run_episodes(scripted(plan, label="agent"), world, [ep], "sampled", limit, seed=0,
                            parent_types=("CounterTop",))
        out[name] = t
    return out


def test_the_runner_records_actions_and_first_sight(traces):
    assert traces["A"].actions == [MA, MA, DONE] and traces["A"].target_seen_step == 2
    assert traces["G"].actions == [RL, RR, MA, MA, DONE] and traces["G"].target_seen_step == 4
    assert traces["B"].actions == [DONE] and traces["B"].target_seen_step == -1
    assert traces["C"].actions == [RL] * 3 and traces["F"].actions == [MA, MA, RL, RL, RL, RL]
    assert traces["E"].target_seen_step == 2 and traces["F"].target_seen_step == 2
    assert [traces[k].result.parents_seen for k in "BCD"] == [(), (), ("CounterTop",)]
    assert {k: F.outcome(t) for k, t in traces.items()} == {
        "A": F.SUCCESS, "G": F.SUCCESS, "B": F.DONE_UNSEEN, "C": F.LIMIT_UNSEEN, "D": F.LIMIT_UNSEEN,
        "E": F.DONE_SEEN, "F": F.LIMIT_SEEN}


def test_breakdown_exact(traces):
    b = F.breakdown(list(traces.values()))
    assert b["n"] == 7
    assert b["outcomes"] == {F.SUCCESS: 2 / 7, F.DONE_SEEN: 1 / 7, F.DONE_UNSEEN: 1 / 7, F.LIMIT_SEEN: 1 / 7,
                             F.LIMIT_UNSEEN: 2 / 7}
    assert (b["success"], b["done_not_visible"], b["step_limit"]) == (2 / 7, 2 / 7, 3 / 7)
    assert (b["seen_not_stopped"], b["never_seen"]) == (2 / 7, 3 / 7)
    assert (b["never_seen_parent_seen"], b["never_seen_no_parent"]) == (1 / 7, 2 / 7)
    assert b["success_length_ratio"] == pytest.approx((3 / 3 + 5 / 3) / 2)  # A and G
    assert b["first_sight_ratio"] == pytest.approx((1 + 5 / 3 + 1 + 1) / 4)  # A, G, E, F
    empty = F.breakdown([])
    assert empty["n"] == 0 and empty["success_length_ratio"] is None and empty["first_sight_ratio"] is None


def test_action_mix_exact(traces):
    mix = F.action_mix([traces["A"], traces["G"], traces["F"]], buckets=((1, 2), (3, 4), (5, 6), (7, 9)))
    rows = mix["buckets"]
    assert [r["steps"] for r in rows] == [[1, 2], [3, 4], [5, 6]]  # no episode took a 7th action
    assert [(r["episodes"], r["actions"]) for r in rows] == [(3, 6), (3, 5), (2, 3)]
    # steps 1-2: A MA MA, G RL RR, F MA MA; steps 3-4: A Done, G MA MA, F RL RL; steps 5-6: G Done, F RL RL
    assert rows[0]["shares"] == {"MoveAhead": 4 / 6, "RotateLeft": 1 / 6, "RotateRight": 1 / 6, "LookUp": 0.0,
                                 "LookDown": 0.0, "Done": 0.0}
    assert rows[1]["shares"]["MoveAhead"] == 2 / 5 and rows[1]["shares"]["Done"] == 1 / 5
    assert rows[2]["shares"]["RotateLeft"] == 2 / 3 and rows[2]["shares"]["Done"] == 1 / 3
    # the default buckets: everything here falls in steps 1-5 and 6-10
    assert [r["steps"] for r in F.action_mix(list(traces.values()))["buckets"]] == [[1, 5], [6, 10]]


def test_look_actions_counted():
    t = SimpleNamespace(actions=[LU, LD, LD, LU, DONE])
    (row,) = F.action_mix([t], buckets=((1, 5),))["buckets"]
    assert row["shares"]["LookUp"] == 0.4 and row["shares"]["LookDown"] == 0.4 and row["shares"]["Done"] == 0.2


def test_summary_per_room_and_target(traces):
    living = SimpleNamespace(result=SimpleNamespace(**{**vars(traces["B"].result), "room": "living_room",
                                                      "target": "Painting", "episode_id": "l-B"}),
                             actions=[DONE], target_seen_step=-1)
    s = F.failure_summary(list(traces.values()) + [living], ["bathroom", "kitchen", "living_room"])
    assert list(s) == ["agent"]
    parts = s["agent"]
    assert list(parts["rooms"]) == ["kitchen", "living_room"]  # rooms without episodes are left out
    assert parts["overall"]["n"] == 8 and parts["rooms"]["kitchen"]["n"] == 7
    assert parts["targets"]["living_room"]["Painting"]["never_seen_no_parent"] == 1.0
    assert parts["targets"]["kitchen"]["Mug"] == parts["rooms"]["kitchen"]


def test_report_section_csv_and_json(traces, tmp_path):
    s = F.failure_summary(list(traces.values()), ["kitchen"])
    blocks = F.failure_blocks(s, "sampled", lambda r: r.capitalize(), "figures/action_mix.png")
    from kgtool.evaluate.blocks import render_markdown

    md = render_markdown(blocks)
    assert md.startswith("## Where episodes fail (stop: sampled)")
    # n, SR, Done not visible, step limit, seen not stopped, never seen + parent, never seen no parent, ratios
    assert "| agent | Kitchen | Mug | 7 | 28.6 | 28.6 | 42.9 | 28.6 | 14.3 | 28.6 | 1.33 | 1.17 |" in md
    # steps 1-5: 3 + 5 + 1 + 3 + 3 + 5 + 5 = 25 actions (A G B C D E F); MoveAhead 8, RotateLeft 9 (G 1, C 3,
    # E 2, F 3), RotateRight 4 (G 1, D 3), Done 4 (A, G, B, E); steps 6-10: F's sixth action, RotateLeft
    assert "| agent | 1-5 | 7 | 25 | 32.0 | 36.0 | 16.0 | 0.0 | 0.0 | 16.0 |" in md
    assert "| agent | 6-10 | 1 | 1 | 0.0 | 100.0 | 0.0 | 0.0 | 0.0 | 0.0 |" in md
    assert "![Share of each action per step range, per model](figures/action_mix.png)" in md
    F.write_failures_csv(tmp_path / "failures.csv", {"sampled": list(traces.values())})
    rows = {r["episode_id"]: r for r in csv.DictReader(open(tmp_path / "failures.csv"))}
    assert rows["k-E"]["outcome"] == "done, target seen" and rows["k-E"]["actions"] == "00115"
    assert rows["k-E"]["target_seen_step"] == "2" and rows["k-D"]["parents_seen"] == "1"
    assert rows["k-B"]["outcome"] == "done, target never seen" and rows["k-C"]["ended_by"] == "step-limit"
    path = F.plot_action_mix(s, tmp_path / "mix.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    json.dumps(s)  # results.json carries it as is
