"""Scene Priors' GCN alone, per training frame: the plain computation (``SceneGCN.forward_reference``) against
``SceneGCN.forward`` (same function, less arithmetic), in CPU seconds of this process, interleaved.

One "rollout" is what the trainer asks of the GCN: ``--steps`` acting steps of ``--envs`` frames each without
gradient (inside ``rollout_cache``), then the learning pass's forward and backward over all the rollout's
frames at once. Frames are drawn from a pool so that a share ``--revisit`` of them repeats an earlier frame
of the rollout (an agent turning back to a state it saw; about 0.4 for an untrained policy, measured in
BENCHMARKS.md); ``--revisit 0`` measures the restructured products alone.

    python benchmarks/scene_gcn_speed.py --adjacency outputs/graph/default/v1/adjacency.npy --rounds 3
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch


def rollout_frames(envs: int, steps: int, revisit: float, rng: np.random.Generator) -> torch.Tensor:
    """(steps, envs, 512, 7, 7) maps where about ``revisit`` of the frames repeat an earlier one of their row."""
    out = torch.empty(steps, envs, 512, 7, 7)
    for e in range(envs):
        seen: list[torch.Tensor] = []
        for t in range(steps):
            if seen and rng.random() < revisit:
                out[t, e] = seen[int(rng.integers(len(seen)))]
            else:
                seen.append(torch.from_numpy(rng.random((512, 7, 7), dtype=np.float32)))
                out[t, e] = seen[-1]
    return out


def one_rollout(gcn, frames: torch.Tensor, forward) -> None:
    with torch.no_grad(), gcn.rollout_cache():
        for t in range(frames.shape[0]):
            forward(frames[t])
    gcn.zero_grad(set_to_none=True)
    with gcn.rollout_cache():
        forward(frames.flatten(0, 1)).sum().backward()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--adjacency", required=True, help="a graph artifact's adjacency.npy (raw counts or 0/1)")
    ap.add_argument("--envs", type=int, default=8)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--revisit", type=float, nargs="+", default=[0.0, 0.4])
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)

    from kgtool.agents.graph_plan import plan_adjacency
    from kgtool.agents.mjolnir import normalize_adjacency
    from kgtool.agents.scene_gcn import SceneGCN

    a = torch.from_numpy(normalize_adjacency(np.load(args.adjacency)))
    v = a.shape[0]
    torch.manual_seed(0)
    gcn = SceneGCN(torch.randn(v, 300), a, torch.randn(v, 512) / 20, torch.zeros(v), "sigmoid")
    plan = plan_adjacency(a)
    print(f"load average at start {os.getloadavg()[0]:.2f}; {v} nodes, {plan.distinct} distinct rows, rank "
          f"{plan.rank}; {args.envs} x {args.steps} frames per rollout; torch {torch.__version__}")
    print("| revisit | plain ms/frame (CPU) | restructured ms/frame (CPU) | speed-up |")
    print("|---|---|---|---|")
    rng = np.random.default_rng(0)
    for revisit in args.revisit:
        cpu = {"plain": 0.0, "new": 0.0}
        frames_done = 0
        for _ in range(args.rounds):
            frames = rollout_frames(args.envs, args.steps, revisit, rng)
            for name, fwd in (("plain", gcn.forward_reference), ("new", gcn.forward)):
                c0 = time.process_time()
                one_rollout(gcn, frames, fwd)
                cpu[name] += time.process_time() - c0
            frames_done += args.envs * args.steps
        old, new = 1000 * cpu["plain"] / frames_done, 1000 * cpu["new"] / frames_done
        print(f"| {revisit:g} | {old:.2f} | {new:.2f} | {old / new:.2f}x |", flush=True)
    print(f"load average at end {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
