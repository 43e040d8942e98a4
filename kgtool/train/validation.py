"""Validation: fixed, seeded episodes on floorplans training never sees, to choose the best checkpoint.

The episodes are drawn once from ``val_seed`` (independent of the training seed) over the validation
floorplans (17-20 of each room type by default; never the test floorplans 21-30). The policy samples its
actions, as in the released evaluation, from a generator seeded with ``val_seed``, so two validations of the
same weights give the same numbers.

With ``train_sr_episodes_per_room`` (``--train-sr-episodes``), :class:`Validator` also plays a fixed list on the
*training* floorplans, drawn and sampled the same way from :func:`train_sr_seed`: its SR beside the validation
SR is the paper's convergence figure (training and held-out SR rising together, or a model that overfits).
"""

from __future__ import annotations

import time
from typing import Any, Sequence

import numpy as np
import torch

from kgtool.agents.graph_activity import has_graph_stages, record_graph_activity
from kgtool.train.envs import BatchedEnv, EnvWorld, EpisodeSpec, sample_episode
from kgtool.train.refill import act_episodes

TRAIN_SR_STREAM = 1  # the training-floorplan list's seed stream beside val_seed (see train_sr_seed)


def train_sr_seed(val_seed: int) -> int:
    """The seed of the training-floorplan list and of its policy sampling: derived from ``(val_seed, 1)``, and
    never ``val_seed`` itself, so the two lists are drawn from different streams."""
    seed = int(np.random.SeedSequence([int(val_seed), TRAIN_SR_STREAM]).generate_state(1, dtype=np.uint32)[0])
    return seed + 1 if seed == int(val_seed) else seed


class Validator:
    """The fixed episodes played at every validation: on the validation floorplans and, when
    ``cfg.train_sr_episodes_per_room`` > 0, on the training floorplans; the CPU seconds they took."""

    def __init__(self, inputs: Any, cosine: torch.Tensor, reward: Any, cfg: Any):
        rooms = [r.name for r in inputs.rooms]
        self.seed = int(cfg.val_seed)
        self.env = BatchedEnv(inputs.val_worlds, cosine, reward, inputs.prob_tables)
        self.episodes = draw_validation_episodes(inputs.val_worlds, rooms, cfg.val_episodes_per_room, self.seed,
                                                 cfg.val_max_steps)
        self.train_seed = train_sr_seed(self.seed)
        self.train_worlds = list(inputs.train_worlds)
        self.train_episodes: list[EpisodeSpec] = []
        self.train_env: BatchedEnv | None = None
        if cfg.train_sr_episodes_per_room > 0:
            self.train_env = BatchedEnv(self.train_worlds, cosine, reward, inputs.prob_tables)
            self.train_episodes = draw_validation_episodes(self.train_worlds, rooms, cfg.train_sr_episodes_per_room,
                                                           self.train_seed, cfg.val_max_steps)
        self.cpu_s = 0.0

    def run(self, model: torch.nn.Module) -> dict[str, Any] | None:
        """:func:`evaluate_policy` on the validation list (None when it is empty), without its records; with a
        training-floorplan list, its ``{"episodes", "sr", "spl"}`` under ``"train_floorplans"``; for a model
        with graph stages, the active fraction of each over the validation states under ``"graph_activity"``
        (kgtool.agents.graph_activity)."""
        if not self.episodes:
            return None
        c0 = time.process_time()
        with record_graph_activity(model) as tally:
            res = evaluate_policy(model, self.env, self.episodes, seed=self.seed)
        res.pop("records", None)
        if has_graph_stages(model):
            res["graph_activity"] = tally.fractions()
        if self.train_env is not None and self.train_episodes:
            tr = evaluate_policy(model, self.train_env, self.train_episodes, seed=self.train_seed)
            res["train_floorplans"] = {k: tr[k] for k in ("episodes", "sr", "spl")}
        self.cpu_s += time.process_time() - c0
        return res


def draw_validation_episodes(worlds: Sequence[EnvWorld], rooms: Sequence[str], per_room: int, seed: int,
                             max_steps: int) -> list[EpisodeSpec]:
    """``per_room`` episodes per room type (living rooms get twice the step limit, as the released eval)."""
    rng = np.random.default_rng(seed)
    out: list[EpisodeSpec] = []
    for room in rooms:
        ids = [i for i, w in enumerate(worlds) if w.room == room and w.goal]
        if not ids:
            continue
        limit = 2 * max_steps if room == "living_room" else max_steps
        out.extend(sample_episode(worlds, ids, rng, limit) for _ in range(per_room))
    return out


def evaluate_policy(model: torch.nn.Module, env: BatchedEnv, episodes: Sequence[EpisodeSpec], seed: int = 0,
                    batch: int = 32) -> dict[str, Any]:
    """Run ``episodes`` with the model (eval mode, sampled actions); SR, SPL, mean length and reward.

    The episodes run through ``batch`` rows, a row starting the next episode as soon as its own ends
    (:func:`kgtool.train.refill.act_episodes`), so that no step runs a nearly empty batch.

    Returns ``{"episodes", "sr", "spl", "length", "reward", "rooms": {room: {"episodes", "sr", "spl"}},
    "records": [...]}``.
    """
    was_training = model.training
    model.eval()
    gen = torch.Generator().manual_seed(int(seed))
    records: list[dict[str, Any]] = []
    try:
        records = act_episodes(model, env, list(episodes), batch, gen)
    finally:
        model.train(was_training)
    return summarize(records)


def summarize(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    def agg(rs):
        if not rs:
            return {"episodes": 0, "sr": 0.0, "spl": 0.0, "length": 0.0, "reward": 0.0}
        return {
            "episodes": len(rs),
            "sr": float(np.mean([r["success"] for r in rs])),
            "spl": float(np.mean([r["spl"] for r in rs])),
            "length": float(np.mean([r["length"] for r in rs])),
            "reward": float(np.mean([r["reward"] for r in rs])),
        }

    out = agg(records)
    rooms: dict[str, Any] = {}
    for room in sorted({r["room"] for r in records}):
        rooms[room] = agg([r for r in records if r["room"] == room])
    out["rooms"] = rooms
    out["records"] = list(records)
    return out
