"""Training throughput of MJOLNIR-o: the batched learning pass against autograd through the acting steps.

Both run the worker loop body (``kgtool.train.a3c.run_batch``) in one process with one BLAS thread, on the
same training floorplans, with the same model (same initial weights), loss and fused shared Adam; they
differ only in ``sequence=`` (True: act without a graph, then one ``forward_sequence`` per rollout; False:
autograd through every acting step). They alternate in ``--rounds`` slices of ``--seconds`` each, so that a
change of machine load hits both, and the figure is frames per CPU-second of this process.

    python benchmarks/learning_pass.py --store outputs --envs 8 16 32 --seconds 10 --rounds 3
"""

from __future__ import annotations

import argparse
import os
import sys
import time


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--store", default="outputs", help="artifact store with graph, embeddings, scenes and m")
    ap.add_argument("--envs", type=int, nargs="+", default=[8, 16, 32], help="episodes stepped together")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)

    import torch
    from torch import nn

    from kgtool.agents.observation import cosine_matrix
    from kgtool.artifacts import ArtifactStore
    from kgtool.rewards.shaping import RewardConfig
    from kgtool.train.a3c import LossConfig, SharedAdam, WorkerSpec, run_batch, worker_parts
    from kgtool.train.config import TrainConfig
    from kgtool.train.inputs import resolve_inputs

    torch.set_num_threads(1)
    cfg = TrainConfig()
    inputs = resolve_inputs(ArtifactStore(args.store), graph=None, embeddings=None, scenes=None, rooms=cfg.rooms,
                            partial_reward=True, max_episode_steps=cfg.max_episode_steps)
    model_inputs = inputs.model_inputs(False, cfg.hidden_size, cfg.dropout)

    def parts(envs: int):
        spec = WorkerSpec("mjolnir-o", model_inputs, inputs.train_worlds, cosine_matrix(inputs.word_vectors),
                          inputs.prob_tables, RewardConfig(), tuple(r.name for r in inputs.rooms),
                          cfg.max_episode_steps, envs, cfg.rollout_steps, LossConfig(), cfg.grad_clip, [1])
        torch.manual_seed(0)
        local, env, sampler, gen = worker_parts(0, spec)
        opt = SharedAdam(local.parameters(), lr=cfg.lr)
        params = list(local.parameters())

        def update(loss):
            local.zero_grad(set_to_none=True)
            loss.backward()
            nn.utils.clip_grad_norm_(params, cfg.grad_clip)
            opt.step()

        return local, env, sampler, gen, update

    print(f"load average at start {os.getloadavg()[0]:.1f}; {os.cpu_count()} cpus; torch {torch.__version__}")
    print(f"{'envs':>5} {'step loop':>12} {'learning pass':>14} {'ratio':>6}   (frames per CPU-second)")
    for envs in args.envs:
        runners = {seq: parts(envs) for seq in (False, True)}
        frames = {False: 0, True: 0}
        cpu = {False: 0.0, True: 0.0}
        for _ in range(args.rounds):
            for seq in (False, True):
                local, env, sampler, gen, update = runners[seq]
                t0, c0 = time.perf_counter(), time.process_time()
                while time.perf_counter() - t0 < args.seconds:
                    _, steps = run_batch(local, env, sampler.sample_many(envs), generator=gen, update=update,
                                         sequence=seq)
                    frames[seq] += steps
                cpu[seq] += time.process_time() - c0
        old, new = frames[False] / cpu[False], frames[True] / cpu[True]
        print(f"{envs:5d} {old:12.0f} {new:14.0f} {new / old:5.2f}x")
    print(f"load average at end {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
