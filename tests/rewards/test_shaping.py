"""The reward shaping of Algorithm 1: every branch on scripted episodes, batch and per-episode versions."""

from __future__ import annotations

import numpy as np
import pytest

from kgtool.rewards.shaping import (
    EpisodeReward,
    RewardConfig,
    batch_step_reward,
    reset_seen,
    substring_matrix,
    substring_target_visible,
)

TYPES = ["A", "B", "C", "T", "X"]  # T is the target, A/B/C its parents, X a non-parent
PROBS = {"A": 0.5, "B": 0.3, "C": 0.2}
ROW = np.array([0.5, 0.3, 0.2, 0.0, 0.0])


def vis(*names: str) -> np.ndarray:
    return np.array([[t in names for t in TYPES]], dtype=bool)


class Scripted:
    """Drive batch_step_reward for one episode (B = 1) and EpisodeReward side by side."""

    def __init__(self, cfg: RewardConfig = RewardConfig()):
        self.cfg = cfg
        self.seen = np.zeros((1, len(TYPES)), dtype=bool)
        self.ep = EpisodeReward(cfg, PROBS)

    def step(self, *visible: str, done: bool = False, target: bool = False, revisited: bool = False) -> float:
        r, self.seen = batch_step_reward(self.cfg, np.array([done]), np.array([target]), vis(*visible), self.seen,
                                         ROW[None, :], revisited=np.array([revisited]))
        r_ep = self.ep.step(done, target, visible, revisited=revisited)
        assert r_ep == pytest.approx(float(r[0]), abs=1e-12)
        return float(r[0])

    def seen_names(self) -> list[str]:
        return [t for t, s in zip(TYPES, self.seen[0]) if s]


def test_default_episode_every_branch():
    s = Scripted()
    assert s.step() == pytest.approx(-0.01)                 # nothing visible: step penalty
    assert s.step("A") == pytest.approx(0.5 * 5 * 0.1)      # new parent: R_p = M[t][p] * R_t * k, no penalty
    assert s.seen_names() == ["A"]
    assert s.step("A") == pytest.approx(-0.01)              # already seen: nothing again
    assert s.step("B", "C") == pytest.approx(0.15)          # several new: the largest; only it is marked seen
    assert s.seen_names() == ["A", "B"]
    assert s.step("C") == pytest.approx(0.1)                # the other one pays later
    assert s.step("X", "T") == pytest.approx(-0.01)         # a non-parent (and the target, not Done) pays nothing
    assert s.step("B", done=True, target=False) == pytest.approx(-0.01)  # Done without the target: penalty only
    assert s.seen_names() == []                             # any Done ends the episode and empties the list


def test_success_pays_target_plus_new_partial():
    s = Scripted()
    assert s.step("A") == pytest.approx(0.25)
    assert s.step("A", "B", done=True, target=True) == pytest.approx(5.0 + 0.15)   # B new, A seen
    s = Scripted()
    assert s.step("A") == pytest.approx(0.25)
    assert s.step("A", done=True, target=True) == pytest.approx(5.0)               # only a seen parent visible
    s = Scripted()
    assert s.step("T", done=True, target=True) == pytest.approx(5.0)               # no parent at all, no penalty


def test_done_partial_visible_follows_algorithm_line_order():
    s = Scripted(RewardConfig(done_partial="visible"))
    assert s.step("A") == pytest.approx(0.25)
    assert s.step("A", done=True, target=True) == pytest.approx(5.25)  # SeenList emptied before Partial()


def test_penalty_always_and_partial_off():
    s = Scripted(RewardConfig(penalty_always=True))
    assert s.step("A") == pytest.approx(0.25 - 0.01)
    assert s.step("B", done=True, target=True) == pytest.approx(5.15)  # success never pays the penalty
    s = Scripted(RewardConfig(partial=False))
    assert s.step("A") == pytest.approx(-0.01)
    assert s.step("A", done=True, target=True) == pytest.approx(5.0)


def test_seen_marks_visible():
    s = Scripted(RewardConfig(seen_marks="visible"))
    assert s.step("B", "C") == pytest.approx(0.15)
    assert s.seen_names() == ["B", "C"]
    assert s.step("C") == pytest.approx(-0.01)


def test_custom_scales():
    s = Scripted(RewardConfig(target_reward=10.0, step_penalty=-0.5, partial_scale=0.2))
    assert s.step("A") == pytest.approx(0.5 * 10 * 0.2)
    assert s.step() == pytest.approx(-0.5)
    assert s.step(done=True, target=True) == pytest.approx(10.0)


def test_tie_pays_lowest_index_once():
    row = np.array([[0.4, 0.4, 0.2, 0.0, 0.0]])
    r, seen = batch_step_reward(RewardConfig(), np.array([False]), np.array([False]), vis("A", "B"),
                                np.zeros((1, 5), bool), row)
    assert r[0] == pytest.approx(0.2)
    assert seen[0].tolist() == [True, False, False, False, False]


def test_new_episode_resets_seen_list():
    s = Scripted()
    s.step("A")
    s.seen = reset_seen(s.cfg, s.seen, np.array([True]))   # episode ended by the step limit
    s.ep.new_episode()
    assert s.step("A") == pytest.approx(0.25)


def test_batch_rows_are_independent():
    cfg = RewardConfig()
    done = np.array([False, True, True, False])
    target = np.array([False, True, False, True])
    visible = np.array([[1, 0, 0, 0, 0], [0, 1, 0, 1, 0], [1, 0, 0, 0, 0], [0, 0, 0, 1, 1]], dtype=bool)
    seen = np.array([[0, 0, 0, 0, 0], [0, 0, 0, 0, 0], [0, 0, 0, 0, 0], [1, 1, 1, 0, 0]], dtype=bool)
    r, new_seen = batch_step_reward(cfg, done, target, visible, seen, np.tile(ROW, (4, 1)))
    assert r.tolist() == pytest.approx([0.25, 5.15, -0.01, -0.01])
    assert new_seen.tolist() == [[True, False, False, False, False], [False] * 5, [False] * 5,
                                 [True, True, True, False, False]]
    assert seen[0].sum() == 0  # inputs are not modified


def test_batch_matches_episode_tracker_on_random_episodes():
    rng = np.random.default_rng(3)
    for cfg in (RewardConfig(), RewardConfig(done_partial="visible", penalty_always=True),
                RewardConfig(seen_marks="visible")):
        s = Scripted(cfg)
        for _step in range(300):
            names = [t for t in TYPES if rng.random() < 0.3]
            done = rng.random() < 0.1
            s.step(*names, done=done, target=bool(rng.random() < 0.5))
            if done:
                s.seen = reset_seen(cfg, s.seen, np.array([True]))
                s.ep.new_episode()


def test_quirk_revisit_only():
    s = Scripted(RewardConfig(quirks=frozenset({"revisit-only"})))
    assert s.step("A", revisited=False) == pytest.approx(-0.01)
    assert s.seen_names() == []
    assert s.step("A", revisited=True) == pytest.approx(0.25)
    with pytest.raises(ValueError, match="revisited"):
        batch_step_reward(s.cfg, np.array([False]), np.array([False]), vis("A"), np.zeros((1, 5), bool), ROW[None])


def test_quirk_no_reset_carries_seen_list_over_step_limit_episodes():
    cfg = RewardConfig(quirks=frozenset({"no-reset"}))
    seen = np.array([[True, False, False, False, False]] * 2)
    kept = reset_seen(cfg, seen, np.array([True, True]), ended_by_done=np.array([False, True]))
    assert kept.tolist() == [[True, False, False, False, False], [False] * 5]
    assert not reset_seen(RewardConfig(), seen, np.array([True, True])).any()
    ep = EpisodeReward(cfg, PROBS)
    ep.step(False, False, ["A"])
    ep.new_episode()
    assert ep.step(False, False, ["A"]) == pytest.approx(-0.01)   # A still "seen" from the last episode


def test_quirk_substring_matching():
    types = ["Pot", "Potato", "Sink", "SinkBasin"]
    probs = np.array([[0.0, 0.0, 0.6, 0.0]])
    visible = np.array([[False, False, False, True]])
    cfg = RewardConfig(quirks=frozenset({"substring"}))
    r, _ = batch_step_reward(RewardConfig(), np.array([False]), np.array([False]), visible, np.zeros((1, 4), bool), probs)
    assert r[0] == pytest.approx(-0.01)
    r, seen = batch_step_reward(cfg, np.array([False]), np.array([False]), visible, np.zeros((1, 4), bool), probs,
                                types=types)
    assert r[0] == pytest.approx(0.3) and seen[0, 2]
    assert substring_matrix(types)[1].tolist() == [True, True, False, False]  # "Potato" contains "Pot"
    assert substring_target_visible(np.array([[False, True, False, False]]), np.array([0]), types).tolist() == [True]
    ep = EpisodeReward(cfg, {"Sink": 0.6})
    assert ep.step(False, False, ["SinkBasin"]) == pytest.approx(0.3)


def test_bad_configs_and_shapes():
    with pytest.raises(ValueError, match="quirk"):
        RewardConfig(quirks=frozenset({"typo"}))
    with pytest.raises(ValueError, match="done_partial"):
        RewardConfig(done_partial="all")
    with pytest.raises(ValueError, match="shapes"):
        batch_step_reward(RewardConfig(), np.array([False]), np.array([False]), np.zeros((1, 3), bool),
                          np.zeros((1, 4), bool), np.zeros((1, 3)))
