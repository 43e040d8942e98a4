"""When in an episode the partial reward is paid, per room type (issue 13: why partial rewards do not help).

A partial reward can only shape where the agent goes if it depends on what the agent does. This script
runs training episodes of the trainer's own environment (``kgtool.train.envs.BatchedEnv``) and reward
(``kgtool.rewards.shaping``, the defaults) with uniformly random non-Done actions. For each room it
reports:

* the share of episodes whose start frame already shows a parent of the target;
* the mean partial reward per episode;
* the share of it paid by steps 1, 2, 5 and 10 (step 1 is the first action's new frame).

Run it on the built-in scenes and on ALFRED's real layouts to tell whether kgtool's scenes make parents
visible sooner than iTHOR's:

    python benchmarks/partial_reward_timing.py --out STORE --scenes builtin/v1
    python benchmarks/partial_reward_timing.py --out STORE --scenes alfred/v1
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from kgtool.actions import DONE, NUM_ACTIONS
from kgtool.agents.observation import cosine_matrix
from kgtool.artifacts import ArtifactStore
from kgtool.rewards.shaping import RewardConfig
from kgtool.train.envs import BatchedEnv, TaskSampler
from kgtool.train.inputs import resolve_inputs
from kgtool.vocab import DEFAULT_ROOMS

BY_STEP = (1, 2, 5, 10)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="outputs", help="artifact store")
    ap.add_argument("--scenes", default=None, help="scene set reference (default: latest)")
    ap.add_argument("--graph", default=None)
    ap.add_argument("--embeddings", default=None)
    ap.add_argument("--episodes", type=int, default=4000, help="episodes per room type")
    ap.add_argument("--steps", type=int, default=30, help="steps per episode (the training step limit)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    store = ArtifactStore(args.out)
    inputs = resolve_inputs(store, graph=args.graph, embeddings=args.embeddings, scenes=args.scenes,
                            rooms=tuple(DEFAULT_ROOMS), partial_reward=True, max_episode_steps=args.steps)
    cfg = RewardConfig()
    env = BatchedEnv(inputs.train_worlds, cosine_matrix(inputs.word_vectors), cfg, inputs.prob_tables)
    rng = np.random.default_rng(args.seed)
    moves = np.array([a for a in range(NUM_ACTIONS) if a != DONE])
    print(f"scenes {inputs.scenes_ref}: {len(inputs.train_worlds)} training floorplans, {args.episodes:,} "
          f"random-action episodes of {args.steps} steps per room")
    print(f"{'room':<12} {'parent visible at start %':>26} {'partial reward / episode':>25} "
          + " ".join(f"{f'paid by step {k} %':>17}" for k in BY_STEP))
    for room in inputs.rooms:
        sampler = TaskSampler(inputs.train_worlds, [room.name], args.steps, rng)
        paid = np.zeros(args.steps)
        at_start = episodes = 0
        for _ in range(0, args.episodes, 64):
            batch = sampler.sample_many(64)
            env.reset(batch)
            start_visible = np.stack([env.worlds[w].visible[st] for w, st in zip(env.world, env.state)])
            at_start += int((start_visible & (env.parent_probs > 0)).any(axis=1).sum())
            episodes += len(batch)
            rows = np.arange(len(batch))
            for step in range(args.steps):
                reward, _ = env.step(rows, rng.choice(moves, size=len(rows)))
                paid[step] += float(reward[reward > 0].sum())  # non-Done steps: > 0 only for a partial reward
        total = paid.sum()
        shares = [100 * paid[:k].sum() / total if total else 0.0 for k in BY_STEP]
        print(f"{room.name:<12} {100 * at_start / episodes:>26.1f} {total / episodes:>25.3f} "
              + " ".join(f"{s:>17.1f}" for s in shares), flush=True)
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
