"""Benchmark the rewards stage: counting for M, and the per-step reward of a batch of episodes.

1. ``count_near`` (vectorised numpy per floorplan) against a plain-Python double loop over instance pairs
   (the baseline, measured in the same run on the same synthetic floorplans), with the results checked equal.
2. ``batch_step_reward`` for B episodes at once against B calls of the scalar ``EpisodeReward.step``.

Example: nice -n 10 python benchmarks/bench_rewards.py --floorplans 20 --objects 400 --batch 64 --steps 2000
"""

from __future__ import annotations

import argparse
import math
import platform
import time

import numpy as np

from kgtool.rewards.counting import count_near
from kgtool.rewards.shaping import EpisodeReward, RewardConfig, batch_step_reward
from kgtool.scenes.model import Scene, SceneObject, make_object_id
from kgtool.vocab import DEFAULT_ROOMS, MJOLNIR_OBJECT_TYPES


def synthetic_scenes(n: int, objects: int, rng: np.random.Generator) -> list[Scene]:
    room = DEFAULT_ROOMS["kitchen"]
    types = list(room.targets) + list(room.parents) + ["Tomato", "Cup", "Plate", "Pot"]
    scenes = []
    for fp in range(1, n + 1):
        objs = []
        for k in range(objects):
            t = types[int(rng.integers(len(types)))]
            c = (float(rng.uniform(-3, 3)), float(rng.uniform(0, 2)), float(rng.uniform(-3, 3)))
            objs.append(SceneObject(make_object_id(t, c) + f"|{k}", t, c, (0.2, 0.2, 0.2)))
        scenes.append(Scene(fp, "kitchen", np.array([[0.0, 0.0]]), tuple(objs), source="bench"))
    return scenes


def naive_count(scenes, targets, parents, radius):
    """Baseline: every target instance against every parent instance, in Python."""
    out = np.zeros((len(targets), len(parents)), dtype=np.int64)
    for s in scenes:
        for o in s.objects:
            if o.type not in targets:
                continue
            i = targets.index(o.type)
            near = set()
            for p in s.objects:
                if p.type in parents and p.object_id != o.object_id and math.dist(o.center, p.center) <= radius:
                    near.add(parents.index(p.type))
            for j in near:
                out[i, j] += 1
    return out


def best_of(fn, repeat: int) -> tuple[float, object]:
    best, result = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--floorplans", type=int, default=20, help="synthetic floorplans to count over")
    ap.add_argument("--objects", type=int, default=400, help="objects per floorplan")
    ap.add_argument("--batch", type=int, default=64, help="episodes per reward step")
    ap.add_argument("--steps", type=int, default=2000, help="reward steps to time")
    ap.add_argument("--repeat", type=int, default=3, help="timing repeats (best kept)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    room = DEFAULT_ROOMS["kitchen"]
    targets, parents = list(room.targets), list(room.parents)

    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}, "
          f"numpy {np.__version__}")
    scenes = synthetic_scenes(args.floorplans, args.objects, rng)
    t_fast, fast = best_of(lambda: count_near(scenes, targets, parents, 1.0), args.repeat)
    t_slow, slow = best_of(lambda: naive_count(scenes, targets, parents, 1.0), 1)
    assert np.array_equal(fast.total, slow), "vectorised and naive counts differ"
    print(f"count_near: {args.floorplans} floorplans x {args.objects} objects: {t_fast * 1e3:.1f} ms; "
          f"naive Python loop {t_slow * 1e3:.1f} ms; speed-up x{t_slow / t_fast:.1f} (counts identical)")

    V, B = len(MJOLNIR_OBJECT_TYPES), args.batch
    probs = np.zeros((B, V))
    probs[:, :7] = rng.dirichlet(np.ones(7), size=B)
    vis = rng.random((args.steps, B, V)) < 0.05
    done = rng.random((args.steps, B)) < 0.03
    tvis = rng.random((args.steps, B)) < 0.3
    cfg = RewardConfig()

    def run_batch():
        seen = np.zeros((B, V), dtype=bool)
        total = np.zeros(B)
        for k in range(args.steps):
            r, seen = batch_step_reward(cfg, done[k], tvis[k], vis[k], seen, probs)
            total += r
        return total

    names = np.array(MJOLNIR_OBJECT_TYPES)
    dicts = [{names[j]: probs[b, j] for j in range(7)} for b in range(B)]

    def run_scalar():
        eps = [EpisodeReward(cfg, dicts[b]) for b in range(B)]
        total = np.zeros(B)
        for k in range(args.steps):
            for b in range(B):
                total[b] += eps[b].step(bool(done[k, b]), bool(tvis[k, b]), names[vis[k, b]].tolist())
        return total

    t_b, tot_b = best_of(run_batch, args.repeat)
    t_s, tot_s = best_of(run_scalar, 1)
    assert np.allclose(tot_b, tot_s), "batch and scalar rewards differ"
    print(f"batch_step_reward: B={B}, V={V}, {args.steps} steps: {t_b / args.steps * 1e6:.1f} us/step; "
          f"scalar EpisodeReward x B {t_s / args.steps * 1e6:.1f} us/step; speed-up x{t_s / t_b:.1f} "
          f"(returns identical)")


if __name__ == "__main__":
    main()
