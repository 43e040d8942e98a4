"""Validation: fixed, seeded episodes on floorplans training never sees, to choose the best checkpoint.

The episodes are drawn once from ``val_seed`` (independent of the training seed) over the validation
floorplans (17-20 of each room type by default; never the test floorplans 21-30). The policy samples its
actions, as in the released evaluation, from a generator seeded with ``val_seed``, so two validations of the
same weights give the same numbers.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import torch

from kgtool.train.refill import act_episodes
from kgtool.train.envs import BatchedEnv, EnvWorld, EpisodeSpec, sample_episode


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
