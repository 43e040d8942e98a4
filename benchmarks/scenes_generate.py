"""Benchmark: generate and precompute all 120 built-in floorplans, beside a naive per-state baseline.

The baseline computes the same visibility one state at a time (line of sight re-tested for every one of the
16 orientations of a cell, frustum and boxes per state) on a few floorplans; the ratio is measured on those
floorplans in the same run, and both results are checked to be identical.

    nice -n 10 python benchmarks/scenes_generate.py [--baseline-floorplans 1,201,301,401] [--skip-full]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np


def naive_visibility(world):
    """Per-state visibility: the straightforward loop (the baseline)."""
    from kgtool.sim import camera as cam
    from kgtool.sim.world import CLOSED_CONTAINERS, SEE_THROUGH

    cfg, camera = world.config, world.config.camera
    objs = world.objects
    centers = np.array([o.center for o in objs])
    sizes = np.array([o.size for o in objs])
    lo, hi = centers - sizes / 2, centers + sizes / 2
    occ = [i for i, o in enumerate(objs) if o.type not in SEE_THROUGH and max(o.size) >= cfg.occluder_min_size]
    walls = world.scene.extras.get("occluders") or []
    occ_lo = np.concatenate([lo[occ]] + [np.array([w["center"]]) - np.array([w["size"]]) / 2 for w in walls])
    occ_hi = np.concatenate([hi[occ]] + [np.array([w["center"]]) + np.array([w["size"]]) / 2 for w in walls])
    occ_id = np.array(occ + [-1] * len(walls))
    pts = [cam.sample_points(centers[i], sizes[i], spacing=cfg.sample_spacing) for i in range(len(objs))]
    hidden = set()
    for j, o in enumerate(objs):
        if o.type in CLOSED_CONTAINERS:
            for i in range(len(objs)):
                if i != j and objs[i].type not in CLOSED_CONTAINERS and np.all((centers[i] >= lo[j]) & (centers[i] <= hi[j])) \
                        and sizes[i].prod() < sizes[j].prod():
                    hidden.add((i, j))
    out = []
    for s in range(world.n_states):
        x, y, z, r, h = world.pose(s)
        origin = np.array([x, y, z])
        d = cam.horizontal_distance_to_boxes(np.array([[x, z]]), lo, hi)[0]
        for i in np.flatnonzero(d <= cfg.visibility_distance):
            if any((i, j) in hidden and not np.all((origin >= lo[j]) & (origin <= hi[j])) for j in range(len(objs))):
                continue
            p = pts[i]
            campts = cam.world_to_camera(p, origin, r, h)
            inview = cam.in_frustum(campts, camera)
            if not inview.any():
                continue
            blocked = cam.segments_blocked(origin, p[inview], occ_lo, occ_hi) & (occ_id[None, :] != i)
            if (~blocked.any(axis=1)).any():
                out.append((s, int(i)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--baseline-floorplans", default="1,201,301,401")
    ap.add_argument("--skip-full", action="store_true", help="only the baseline comparison")
    args = ap.parse_args()
    import torch  # keeps thread settings comparable with the rest of kgtool

    torch.set_num_threads(1)
    from kgtool.scenes.generator import GeneratorConfig, generate_scene, generate_scenes
    from kgtool.sim.world import World

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}")
    plans = [int(x) for x in args.baseline_floorplans.split(",")]
    scenes = [generate_scene(fp, args.seed) for fp in plans]
    t_fast = t_naive = 0.0
    for sc in scenes:
        t0 = time.perf_counter()
        w = World(sc)
        t_fast += time.perf_counter() - t0
        t0 = time.perf_counter()
        pairs = naive_visibility(w)
        t_naive += time.perf_counter() - t0
        ours = sorted(zip(np.repeat(np.arange(w.n_states), np.diff(w.visible_ptr)).tolist(), w.visible_obj.tolist()))
        assert ours == sorted(pairs), f"{sc.scene_id}: baseline and World disagree"
        print(f"  {sc.scene_id}: {w.n_states} states, {len(pairs)} visible pairs (identical)")
    print(f"precompute on {len(plans)} floorplans: World {t_fast:.2f} s, naive per-state baseline {t_naive:.2f} s "
          f"-> {t_naive / t_fast:.1f}x faster")
    if not args.skip_full:
        t0 = time.perf_counter()
        pairs = generate_scenes(GeneratorConfig(seed=args.seed), with_worlds=True)
        t_gen = time.perf_counter() - t0
        n_states = sum(w.n_states for _, w in pairs)
        print(f"generate + precompute all {len(pairs)} floorplans: {t_gen:.1f} s "
              f"({n_states} states; goal < 60 s)")


if __name__ == "__main__":
    main()
