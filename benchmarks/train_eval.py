"""Evaluate a trained run against Random on the validation and the test floorplans (the trainer's own code).

Episodes are drawn with a fixed seed per split (``--per-room`` per room type; step limits 100, living rooms
200, as the released evaluation); both agents sample their actions from generators with the same seed. SR and
SPL are reported over all episodes (L >= 1) and over those with an optimal length of at least 5 nodes.

    python benchmarks/train_eval.py --out benchmarks/_work/out --run mjolnir-o --per-room 100
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch


def _metrics(records, min_len: int) -> dict:
    rs = [r for r in records if r["optimal_length"] >= min_len]
    if not rs:
        return {"episodes": 0, "sr": float("nan"), "spl": float("nan")}
    return {"episodes": len(rs), "sr": float(np.mean([r["success"] for r in rs])),
            "spl": float(np.mean([r["spl"] for r in rs]))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="benchmarks/_work/out", help="artifact store")
    ap.add_argument("--run", default="mjolnir-o", help="run reference (name, name/vN)")
    ap.add_argument("--checkpoint", default="best", help="best (on validation), last, or a file name")
    ap.add_argument("--per-room", type=int, default=100, help="episodes per room type and split")
    ap.add_argument("--seed", type=int, default=2026, help="seed of the episode draw and of action sampling")
    ap.add_argument("--json", help="write the results to this JSON file")
    args = ap.parse_args()
    torch.set_num_threads(1)

    from kgtool.agents.base import RandomAgent
    from kgtool.agents.observation import cosine_matrix
    from kgtool.artifacts import ArtifactStore
    from kgtool.rewards.matrix import load_partial_reward_matrix
    from kgtool.rewards.shaping import RewardConfig
    from kgtool.scenes.store import load_scene_set
    from kgtool.train.checkpoints import load_trained_agent
    from kgtool.train.envs import BatchedEnv, prepare_world
    from kgtool.train.validation import draw_validation_episodes, evaluate_policy
    from kgtool.vocab import DEFAULT_ROOMS

    store = ArtifactStore(args.out)
    agent = load_trained_agent(store, args.run, args.checkpoint)
    types = agent.types
    scenes_art = agent.upstream.get("scenes")
    scene_set = load_scene_set(store, str(scenes_art.path) if scenes_art is not None else None)
    rooms = [r for r in agent.config.get("rooms", DEFAULT_ROOMS)]
    tables = {}
    for r in rooms:
        try:
            tables[r] = load_partial_reward_matrix(store, r).prob_table(types)
        except Exception:  # rewards only shape the reported reward, not SR/SPL
            pass
    out = {"run": agent.run.ref, "checkpoint": agent.checkpoint_path.name, "episodes_trained": agent.episodes_trained,
           "per_room": args.per_room, "seed": args.seed, "splits": {}}
    for split in ("val", "test"):
        worlds = []
        for r in rooms:
            room = DEFAULT_ROOMS[r]
            present = set(scene_set.floorplans(r))
            for fp in room.split(split):
                if fp in present:
                    ew = prepare_world(scene_set.world(fp), types, r, fp, [t for t in room.targets if t in types])
                    if ew.goal:
                        worlds.append(ew)
        episodes = draw_validation_episodes(worlds, rooms, args.per_room, args.seed, 100)
        env = BatchedEnv(worlds, cosine_matrix(agent.observation_builder.word_vectors), RewardConfig(), tables)
        res = {}
        for label, model in (("trained", agent.model), ("random", RandomAgent())):
            t0 = time.perf_counter()
            r = evaluate_policy(model, env, episodes, seed=args.seed)
            recs = r["records"]
            res[label] = {"L>=1": _metrics(recs, 1), "L>=5": _metrics(recs, 5),
                          "rooms": {k: {"sr": v["sr"], "spl": v["spl"]} for k, v in r["rooms"].items()},
                          "wall_s": time.perf_counter() - t0}
            m1, m5 = res[label]["L>=1"], res[label]["L>=5"]
            print(f"{split:4s} {label:7s}: SR {100 * m1['sr']:5.1f}%  SPL {100 * m1['spl']:5.1f}%  |  L>=5: "
                  f"SR {100 * m5['sr']:5.1f}%  SPL {100 * m5['spl']:5.1f}%  ({m1['episodes']} episodes, "
                  f"{len(worlds)} floorplans)")
        out["splits"][split] = res
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
