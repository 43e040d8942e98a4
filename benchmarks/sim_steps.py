"""Benchmark: raw environment steps per second with random actions, in one process.

Three ways of stepping the same worlds with uniformly random actions:

* BatchNav: B episodes at once over one flat transition table (numpy indexing, resets on Done / limit);
* baseline: a plain Python loop over the transition table, one step at a time;
* NavEnv.step: the Gymnasium environment (observation dict, info with visible objects).

    nice -n 10 python benchmarks/sim_steps.py [--scenes REF] [--out outputs] [--batch 1024] [--seconds 3]

Without a scenes artifact under --out it generates a few built-in floorplans first.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="benchmarks/_work/outputs")
    ap.add_argument("--scenes", default=None, help="scenes artifact (default: latest; generated if none)")
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--seconds", type=float, default=3.0, help="time per method")
    args = ap.parse_args()
    from kgtool.artifacts import ArtifactStore
    from kgtool.scenes.store import ensure_builtin_scenes, load_scene_set
    from kgtool.sim.env import BatchNav, NavEnv
    from kgtool.vocab import DEFAULT_ROOMS

    store = ArtifactStore(args.out)
    if args.scenes is None and not store.names("scenes"):
        ensure_builtin_scenes(store, floorplans=(1, 2, 3, 201, 202, 301, 302, 401, 402))
    ss = load_scene_set(store, args.scenes)
    worlds = [ss.world(fp) for fp in ss.floorplans()]
    targets = sorted({t for r in DEFAULT_ROOMS.values() for t in r.targets})
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, python "
          f"{platform.python_version()}")
    print(f"scenes {ss.artifact.ref}: {len(worlds)} worlds, {sum(w.n_states for w in worlds)} states")
    rng = np.random.default_rng(0)

    # BatchNav
    b = BatchNav(worlds, targets, batch=args.batch, seed=0)
    acts = rng.integers(6, size=(256, args.batch))
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < args.seconds:
        for a in acts:
            b.step(a)
        n += len(acts) * args.batch
    batch_rate = n / (time.perf_counter() - t0)

    # baseline: a plain Python loop over the transition tables, one episode step at a time, with the same
    # episode logic (Done checks the goal, episodes restart at a random start state of a random world)
    T = [w.transitions.tolist() for w in worlds]
    goals = [w.goal_mask(targets[0]).tolist() for w in worlds]
    starts = [w.start_candidates.tolist() for w in worlds]
    a_list = rng.integers(6, size=100_000).tolist()
    r_list = rng.integers(1 << 30, size=100_000).tolist()
    n, t0, wi = 0, time.perf_counter(), 0
    while time.perf_counter() - t0 < args.seconds:
        table, goal, st = T[wi], goals[wi], starts[wi]
        s, steps, successes = st[0], 0, 0
        for a, r in zip(a_list, r_list):
            steps += 1
            if a == 5 or steps >= 100:
                successes += a == 5 and goal[s]
                wi = r % len(T)
                table, goal, st = T[wi], goals[wi], starts[wi]
                s, steps = st[r % len(st)], 0
            else:
                s = table[s][a]
        n += len(a_list)
    loop_rate = n / (time.perf_counter() - t0)

    # Gymnasium env
    env = NavEnv(ss)
    for fp in ss.floorplans():  # warm the per-world caches (features, distances) before timing
        env.reset(seed=0, options={"floorplan": fp})
    env.reset(seed=0)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < args.seconds:
        for a in rng.integers(6, size=1000).tolist():
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        n += 1000
    env_rate = n / (time.perf_counter() - t0)

    print(f"BatchNav (batch {args.batch}): {batch_rate:,.0f} steps/s")
    print(f"baseline plain transition-table loop: {loop_rate:,.0f} steps/s")
    print(f"NavEnv.step (Gymnasium, dict observation + info): {env_rate:,.0f} steps/s")
    print(f"BatchNav / baseline: {batch_rate / loop_rate:.1f}x; NavEnv / baseline: {env_rate / loop_rate:.2f}x")


if __name__ == "__main__":
    main()
