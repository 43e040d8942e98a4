"""Training throughput of the visual models against MJOLNIR-o, measured in the same process and run.

Every model runs kgtool's worker loop body (``kgtool.train.a3c.run_batch`` with A3C updates through the
shared Adam, ``--envs`` episodes stepped together, one BLAS thread) on the same training floorplans for the
same wall-clock time, alternating in ``--rounds`` slices so that a change of machine load hits all of them.
The visual models read their maps either from the memory-mapped training cache (default) or, with
``--hdf5``, straight from the SAVN-layout HDF5 files per step (the old path), so both can be compared.

    python benchmarks/visual_throughput.py --out /tmp/k14/out --scenes builtin-subset --seconds 30 \\
        --models mjolnir-o,baseline,mjolnir-r,scene-priors,scene-priors:bfloat16,savn \\
        --json benchmarks/_work/visual.json

Frames per second = environment steps per second of wall time; frames per CPU-second = per second of this
process's CPU time (the steadier figure on a busy machine); the ratio columns divide by MJOLNIR-o's.
A model name may carry options after colons: ``scene-priors:bfloat16`` (its GCN's big product in bfloat16),
``scene-priors:reference`` (the plain GCN over all nodes, ``SceneGCN.forward_reference``, for A/B runs).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np
import torch


class Trainer:
    """One model's batched A3C loop (the worker's body) on the given inputs."""

    def __init__(self, name: str, inputs, seed: int, envs: int, lr: float, **extra):
        from kgtool.agents.observation import cosine_matrix
        from kgtool.agents.registry import make_model
        from kgtool.rewards.shaping import RewardConfig
        from kgtool.train.a3c import SharedAdam
        from kgtool.train.envs import BatchedEnv, TaskSampler

        torch.manual_seed(seed)
        self.model = make_model(name, **{**inputs.model_inputs(False, 512, 0.25), **extra})
        self.model.train()
        self.envs = envs
        self.opt = SharedAdam(self.model.parameters(), lr=lr)
        self.env = BatchedEnv(inputs.train_worlds, cosine_matrix(inputs.word_vectors), RewardConfig(),
                              inputs.prob_tables)
        self.sampler = TaskSampler(inputs.train_worlds, [r.name for r in inputs.rooms], 30,
                                   np.random.default_rng(seed))
        self.gen = torch.Generator().manual_seed(seed)

    def _update(self, loss) -> None:
        self.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), 100.0)
        self.opt.step()

    def run(self, seconds: float, cpu: bool = False) -> tuple[int, int, float, float]:
        """(frames, episodes, wall s, CPU s of this process) of whole batches for about ``seconds`` of wall
        time (``cpu``: of this process's CPU time)."""
        from kgtool.train.a3c import LossConfig, run_batch

        steps = episodes = 0
        t0, c0 = time.perf_counter(), time.process_time()
        clock, start = (time.process_time, c0) if cpu else (time.perf_counter, t0)
        while clock() - start < seconds:
            recs, n = run_batch(self.model, self.env, self.sampler.sample_many(self.envs), generator=self.gen,
                                loss_cfg=LossConfig(), update=self._update)
            steps += n
            episodes += len(recs)
        return steps, episodes, time.perf_counter() - t0, time.process_time() - c0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="artifact store with graph, embeddings, m, scenes, features")
    ap.add_argument("--scenes", default=None, help="scene set (default: latest)")
    ap.add_argument("--models", default="mjolnir-o,baseline,mjolnir-r,scene-priors")
    ap.add_argument("--seconds", type=float, default=30.0, help="wall time of each model (--cpu: CPU time)")
    ap.add_argument("--cpu", action="store_true",
                    help="slices end on this process's CPU time, not wall time (a busy machine at nice 19)")
    ap.add_argument("--deadline", type=float, default=None,
                    help="wall seconds after which no new round starts (the rounds done are reported)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--envs", type=int, default=8)
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hdf5", action="store_true", help="visual models read the HDF5 files per step (no cache)")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args()
    torch.set_num_threads(1)

    from kgtool.agents.registry import model_spec
    from kgtool.artifacts import ArtifactStore
    from kgtool.train.inputs import resolve_inputs
    from kgtool.vision.visual_inputs import attach_visual_inputs

    store = ArtifactStore(args.out)
    names = [m.strip() for m in args.models.split(",") if m.strip()]
    base = resolve_inputs(store, graph=None, embeddings=None, scenes=args.scenes,
                          rooms=("kitchen", "living_room", "bedroom", "bathroom"), partial_reward=True,
                          max_episode_steps=30)
    visual = resolve_inputs(store, graph=None, embeddings=None, scenes=args.scenes,
                            rooms=("kitchen", "living_room", "bedroom", "bathroom"), partial_reward=True,
                            max_episode_steps=30)
    if args.hdf5:
        import kgtool.vision.visual_inputs as vf

        orig = vf.load_features

        def no_cache(*a, **kw):
            fs = orig(*a, **kw)
            fs.use_cache = False
            return fs

        vf.load_features = no_cache
    t0 = time.perf_counter()
    attach_visual_inputs(store, visual, None)
    attach_s = time.perf_counter() - t0
    trainers = {}
    for n in names:  # "scene-priors:bfloat16" = that model with that precision; ":reference" its plain GCN
        model, *opts = n.split(":")
        precisions = [o for o in opts if o != "reference"]
        extra = {"precision": precisions[-1]} if precisions else {}  # the last one named wins
        trainers[n] = t = Trainer(model, visual if model_spec(model).needs_features else base, args.seed, args.envs,
                                  args.lr, **extra)
        if "reference" in opts:
            t.model.gcn.forward = t.model.gcn.forward_reference
    totals = {n: [0, 0, 0.0, 0.0] for n in names}
    load = [os.getloadavg()[0]]
    rounds = 0
    for _ in range(args.rounds):
        if args.deadline is not None and time.perf_counter() - t0 > args.deadline:
            break
        for n, t in trainers.items():
            for i, x in enumerate(t.run(args.seconds / args.rounds, cpu=args.cpu)):
                totals[n][i] += x
        load.append(os.getloadavg()[0])
        rounds += 1
        print(f"round {rounds}: " + ", ".join(f"{n} {v[0] / max(v[3], 1e-9):.0f}" for n, v in totals.items())
              + " frames/CPU-s so far", flush=True)
    res = {n: {"frames": s, "episodes": e, "wall_s": round(w, 2), "cpu_s": round(c, 2), "frames_per_s": round(s / w, 1),
               "frames_per_cpu_s": round(s / c, 1), "episodes_per_s": round(e / w, 2)}
           for n, (s, e, w, c) in totals.items()}
    ref = res.get("mjolnir-o", {}).get("frames_per_s")
    ref_cpu = res.get("mjolnir-o", {}).get("frames_per_cpu_s")
    print(f"{rounds} rounds of {args.seconds / args.rounds:g} {'CPU' if args.cpu else 'wall'} s per model; "
          f"{len(visual.train_worlds)} training floorplans, {args.envs} episodes per batch, "
          f"{'HDF5 per step' if args.hdf5 else 'memmap cache'} (attach {attach_s:.1f} s), "
          f"load average {', '.join(f'{x:.2f}' for x in load)}")
    print("| model | frames | episodes | frames/s | ratio to mjolnir-o | frames/CPU-s | ratio (CPU) |")
    print("|---|---|---|---|---|---|---|")
    for n, r in res.items():
        ratio = f"{r['frames_per_s'] / ref:.2f}" if ref else "-"
        ratio_cpu = f"{r['frames_per_cpu_s'] / ref_cpu:.2f}" if ref_cpu else "-"
        print(f"| {n} | {r['frames']:,} | {r['episodes']:,} | {r['frames_per_s']} | {ratio} | "
              f"{r['frames_per_cpu_s']} | {ratio_cpu} |")
    if args.json:
        out = {"results": res, "load_average": load, "hdf5": args.hdf5, "envs": args.envs,
               "seconds": args.seconds, "rounds": rounds, "cpu_clock": args.cpu, "python": platform.python_version(),
               "torch": torch.__version__}
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
