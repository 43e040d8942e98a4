"""Rendering and feature-extraction speed, and the projection for the whole built-in scene set.

Measures, on a few built-in floorplans (one per room type by default) and a sample of their states:

* rendering frames/s at each --resolutions, with kgtool's renderer (rays tested only inside each box's
  projected rectangle) and with the straightforward renderer (every ray against every box) as the baseline
  measured in the same run, in one process and in --procs processes;
* ResNet-18 feature-extraction frames/s at each --input-sizes, with 1 and --procs torch threads, batched
  (--batch) and one frame at a time (baseline);
* the number of states of all 120 built-in floorplans (counted from the generated scenes), and the
  projected wall time of `kgtool features build` for each (resolution, input size) on 1 and --procs cores.

Example (the figures in BENCHMARKS.md):
    nice -n 10 python benchmarks/vision_speed.py --json benchmarks/_work/vision_speed.json
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import time

import numpy as np


def naive_render(renderer, pose) -> np.ndarray:
    """The baseline: every pixel's ray against every box (no image-rectangle culling), same shading."""
    from kgtool.sim.camera import camera_basis

    basis = camera_basis(pose.rotation, pose.horizon)
    origin = np.array([pose.x, pose.height, pose.z])
    dirs = renderer._cam_dirs_flat.astype(np.float64) @ basis
    safe = np.where(np.abs(dirs) < 1e-12, 1e-12, dirs)
    inv = 1.0 / safe
    t = np.where(dirs > 0, renderer.shell_hi - origin, renderer.shell_lo - origin) * inv
    t[t < 0] = np.inf
    depth = t.min(axis=1)
    material = np.zeros(len(dirs), dtype=np.int64)
    keep = ~renderer._skip & ~renderer._see_through
    lo = (renderer._lo[keep] - origin)[None]  # (1, B, 3)
    hi = (renderer._hi[keep] - origin)[None]
    t1 = lo * inv[:, None, :]
    t2 = hi * inv[:, None, :]
    t_enter = np.minimum(t1, t2).max(axis=2)  # (P, B)
    t_exit = np.maximum(t1, t2).min(axis=2)
    hit = (t_enter <= t_exit) & (t_enter > renderer.camera.near)
    t_enter = np.where(hit, t_enter, np.inf)
    k = t_enter.argmin(axis=1)
    best = t_enter[np.arange(len(dirs)), k]
    closer = best < depth
    depth = np.where(closer, best, depth)
    material[closer] = 5 + 6 * np.flatnonzero(keep)[k[closer]]
    rgb = renderer._palette[material] / (1.0 + 0.06 * depth * renderer._dir_norm)[:, None]
    r = renderer.resolution
    return (rgb * 255 + 0.5).astype(np.uint8).reshape(r, r, 3)


def _worlds(floorplans):
    from kgtool.scenes.generator import generate_scene
    from kgtool.sim.world import World

    return {fp: World(generate_scene(fp)) for fp in floorplans}


def _sample(world, n, seed=0):
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(world.n_states, size=min(n, world.n_states), replace=False))


def _render_job(args):
    """Render ``n`` sampled states of each floorplan; (frames, seconds spent rendering only)."""
    fps, resolution, n, naive = args
    import torch

    torch.set_num_threads(1)
    from kgtool.vision.render import Renderer

    worlds = _worlds(fps)
    frames, secs, cpu = 0, 0.0, 0.0
    for world in worlds.values():
        r = Renderer.for_world(world, resolution)
        states = _sample(world, n)
        t0, c0 = time.perf_counter(), time.process_time()
        for s in states:
            pose = r.pose_of_state(world, int(s))
            naive_render(r, pose) if naive else r.render(pose)
        secs += time.perf_counter() - t0
        cpu += time.process_time() - c0
        frames += len(states)
    return frames, secs, cpu


def bench_render(floorplans, resolutions, n, procs, naive_n):
    out = {}
    for res in resolutions:
        frames, secs, cpu = _render_job((floorplans, res, n, False))
        one = frames / secs
        one_cpu = frames / cpu
        nf, ns, ncpu = _render_job((floorplans, res, naive_n, True))
        naive = nf / ns
        naive_cpu = nf / ncpu
        # the same work split over `procs` processes running at once: frames / slowest process's render time
        shares = [floorplans[i::procs] for i in range(procs)]
        with mp.get_context("spawn").Pool(procs) as pool:
            results = pool.map(_render_job, [(sh, res, n, False) for sh in shares if sh])
        many = sum(r[0] for r in results) / max(max(r[1] for r in results), 1e-9)
        out[res] = {"fps_1proc": round(one, 2), "fps_per_cpu_second": round(one_cpu, 2),
                    "fps_naive_1proc": round(naive, 2), "fps_naive_per_cpu_second": round(naive_cpu, 2),
                    "speedup_vs_naive": round(one_cpu / naive_cpu, 2), f"fps_{procs}proc": round(many, 2),
                    "proc_scaling": round(many / one, 2)}
        print(f"render {res}x{res}: {one:.1f} frames/s wall, {one_cpu:.1f} per CPU-second (naive {naive_cpu:.1f} "
              f"per CPU-second, x{one_cpu / naive_cpu:.1f}); {procs} procs {many:.1f} frames/s wall "
              f"(x{many / one:.2f})", flush=True)
    return out


def bench_encode(input_sizes, batch, procs, frames_n, reps):
    import torch

    from kgtool.vision.features import encode_frames
    from kgtool.vision.resnet import ResNet18

    model = ResNet18(num_classes=101).eval()
    rng = np.random.default_rng(0)
    out = {}
    for size in input_sizes:
        frames = rng.integers(0, 256, size=(batch, size, size, 3), dtype=np.uint8)
        rec = {}
        for threads in sorted({1, procs}):
            torch.set_num_threads(threads)
            encode_frames(model, frames[:2], size)  # warm-up
            best = best_cpu = 0.0
            for _ in range(reps):
                t0, c0 = time.perf_counter(), time.process_time()
                encode_frames(model, frames, size)
                best = max(best, batch / (time.perf_counter() - t0))
                best_cpu = max(best_cpu, batch / (time.process_time() - c0))
            rec[f"fps_{threads}thread"] = round(best, 2)
            rec[f"fps_per_cpu_second_{threads}thread"] = round(best_cpu, 2)
        torch.set_num_threads(1)
        t0 = time.perf_counter()
        for i in range(frames_n):
            encode_frames(model, frames[i % batch:i % batch + 1], size)
        rec["fps_batch1_1thread"] = round(frames_n / (time.perf_counter() - t0), 2)
        rec["batch_speedup"] = round(rec["fps_1thread"] / rec["fps_batch1_1thread"], 2)
        rec["thread_scaling"] = round(rec[f"fps_{procs}thread"] / rec["fps_1thread"], 2)
        out[size] = rec
        print(f"encode {size}x{size}: {rec}", flush=True)
    return out


def count_builtin_states(horizons=(0, 30)):
    """States of all 120 built-in floorplans: reachable cells x 8 rotations x horizons (no World needed)."""
    from kgtool.scenes.generator import GeneratorConfig, generate_scenes

    t0 = time.perf_counter()
    scenes = generate_scenes(GeneratorConfig())
    cells = sum(len(np.unique(np.round(s.reachable / s.grid_size).astype(np.int64), axis=0)) for s in scenes)
    return {"floorplans": len(scenes), "cells": int(cells), "states": int(cells * 8 * len(horizons)),
            "generate_seconds": round(time.perf_counter() - t0, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--floorplans", default="1,201,301,401", help="built-in floorplans to sample (comma-separated)")
    ap.add_argument("--states", type=int, default=48, help="states rendered per floorplan and resolution")
    ap.add_argument("--naive-states", type=int, default=6, help="states per floorplan for the naive baseline")
    ap.add_argument("--resolutions", default="300,112", help="render resolutions")
    ap.add_argument("--input-sizes", default="224,112", help="encoder input sizes")
    ap.add_argument("--batch", type=int, default=32, help="encoder batch size")
    ap.add_argument("--reps", type=int, default=2, help="timed encoder repetitions (best is kept)")
    ap.add_argument("--procs", type=int, default=2, help="processes / threads for the parallel figures")
    ap.add_argument("--no-count", action="store_true", help="skip counting the 120 floorplans' states")
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    args = ap.parse_args()
    fps = [int(x) for x in args.floorplans.split(",")]
    resolutions = [int(x) for x in args.resolutions.split(",")]
    sizes = [int(x) for x in args.input_sizes.split(",")]
    result = {"machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
                          "load_average": os.getloadavg()}, "args": vars(args)}
    result["render"] = bench_render(fps, resolutions, args.states, args.procs, args.naive_states)
    result["encode"] = bench_encode(sizes, args.batch, args.procs, 2 * args.batch, args.reps)
    if not args.no_count:
        result["builtin"] = count_builtin_states()
        states = result["builtin"]["states"]
        proj = {}
        for res in resolutions:
            for size in sizes:
                # per state, seconds of one free core (CPU time: independent of the other users' load)
                per_frame = 1 / result["render"][res]["fps_per_cpu_second"] + \
                    1 / result["encode"][size]["fps_per_cpu_second_1thread"]
                wall_frame = 1 / result["render"][res]["fps_1proc"] + 1 / result["encode"][size]["fps_1thread"]
                one = states * per_frame
                proj[f"{res}->{size}"] = {"hours_1free_core": round(one / 3600, 2),
                                         f"hours_{args.procs}free_cores": round(one / args.procs / 3600, 2),
                                         "hours_2free_cores_horizon0_only": round(one / 2 / 2 / 3600, 2),
                                         "hours_1core_at_measured_load": round(states * wall_frame / 3600, 2)}
        result["projection"] = proj
        print(f"built-in set: {result['builtin']}")
        for k, v in proj.items():
            print(f"projection {k}: {v}")
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=2)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
