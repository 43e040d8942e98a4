"""How often the released code's revisit rule lets a partial reward be paid (issue 13's reward question).

MJOLNIR's release (``episodes/basic_episode.py``, ``judge``) pays a partial reward only on a step whose new
pose is already in ``self.scene_states``; a pose not in it is appended and pays the step penalty. That list
belongs to the worker's episode object, which every episode reuses (``new_episode`` never clears it), so it
fills over the worker's whole life, not over one episode. This script measures the share of steps that
land on a pose already in such a list, for one worker over the training floorplans.

The worker runs 30-step episodes cycling over the room types (as kgtool's TaskSampler), on a random training
floorplan of the room, from a random start, with uniformly random non-Done actions. Poses are keyed per
floorplan, (floorplan, state). The release compares the agent's pose only, so a pose of one scene also
matches the same coordinates in another. Keying per floorplan therefore gives the lowest share the release
could have. "per episode" is the same share with the list cleared at every episode's start, which is
kgtool's ``revisit-only`` quirk as ``docs/rewards.md`` first described it.

    python benchmarks/release_revisits.py --out STORE --scenes builtin/v1 --episodes 20000
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from kgtool.actions import DONE, NUM_ACTIONS
from kgtool.artifacts import ArtifactStore
from kgtool.scenes.store import load_scene_set
from kgtool.vocab import DEFAULT_ROOMS

CHECKPOINTS = (100, 1_000, 5_000, 10_000, 20_000, 50_000, 100_000)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="outputs", help="artifact store")
    ap.add_argument("--scenes", default=None, help="scene set reference (default: latest)")
    ap.add_argument("--episodes", type=int, default=20_000)
    ap.add_argument("--steps", type=int, default=30, help="steps per episode (the training step limit)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    scene_set = load_scene_set(ArtifactStore(args.out), args.scenes)
    rooms = []
    for room in DEFAULT_ROOMS.values():
        present = set(scene_set.floorplans(room.name))
        fps = [fp for fp in room.split("rl-train") if fp in present]
        if fps:
            rooms.append([(fp, scene_set.world(fp)) for fp in fps])
    rng = np.random.default_rng(args.seed)
    moves = np.array([a for a in range(NUM_ACTIONS) if a != DONE])
    lifetime: set[tuple[int, int]] = set()
    window_steps = window_lifetime = window_episode = 0
    print(f"{'episodes':>9} {'steps':>9} {'revisited, worker life %':>25} {'revisited, per episode %':>25}")
    for ep in range(1, args.episodes + 1):
        room = rooms[(ep - 1) % len(rooms)]
        fp, world = room[int(rng.integers(len(room)))]
        starts = np.asarray(getattr(world, "start_candidates", np.arange(len(world.transitions))))
        state = int(starts[int(rng.integers(len(starts)))])
        episode = {state}
        lifetime.add((fp, state))  # the release appends the start pose on its first judged step at the latest
        for a in rng.choice(moves, size=args.steps):
            state = int(world.transitions[state, int(a)])
            window_steps += 1
            window_lifetime += (fp, state) in lifetime
            window_episode += state in episode
            lifetime.add((fp, state))
            episode.add(state)
        if ep in CHECKPOINTS or ep == args.episodes:
            print(f"{ep:>9,} {window_steps:>9,} {100 * window_lifetime / window_steps:>25.1f} "
                  f"{100 * window_episode / window_steps:>25.1f}", flush=True)
            window_steps = window_lifetime = window_episode = 0
    print(f"poses in the list at the end: {len(lifetime):,}")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
