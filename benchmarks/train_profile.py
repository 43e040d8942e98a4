"""Where a training worker's CPU goes, per frame: environment, acting forward, learning pass, backward, optimiser.

Runs the worker loop body (``kgtool.train.rollout.run_batch`` with an update, as ``kgtool.train.a3c``'s
workers do) in this process with one BLAS thread on the store's rl-train floorplans, with a timer around each
part (the environment's observe/step, the acting forward, the learning pass's forward, the loss, backward,
the gradient clip, the shared Adam step, the copy of the shared weights), for ``--seconds`` after
``--warmup-batches``. Beside it, the model's own matrix-product FLOPs per frame (``torch.utils.flop_counter``
over one batch) and the core's measured single-thread matrix-product rate for the same shapes and for a
512 x 512 square product, so that each part reads as arithmetic (near the core's rate) or overhead.

    python benchmarks/train_profile.py --store outputs --seconds 30
    python benchmarks/train_profile.py --store outputs --seconds 30 --checkpoint outputs/runs/mjolnir-o/v1/checkpoints/X.pt

Run it with another tree first on ``PYTHONPATH`` (a worktree of an older commit) for the profile before a
change. ``--checkpoint`` profiles a trained policy (its episodes are longer than a fresh one's, so the share of the
acting steps grows). ``--envs`` and ``--set`` (``TrainConfig`` fields) change the configuration. Results go
to BENCHMARKS.md ("the trainer's profile") with the load average the script prints.
"""

from __future__ import annotations

import argparse
import os
import time
from collections import defaultdict
from contextlib import contextmanager


class Timers:
    """Process-CPU and wall seconds accumulated per named part (parts may nest; ``self`` time is reported)."""

    def __init__(self) -> None:
        self.cpu: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self._stack: list[list] = []

    @contextmanager
    def part(self, name: str):
        c0 = time.process_time()
        self._stack.append([name, 0.0])
        try:
            yield
        finally:
            _, inner = self._stack.pop()
            dt = time.process_time() - c0
            self.cpu[name] += dt - inner
            self.calls[name] += 1
            if self._stack:
                self._stack[-1][1] += dt

    def wrap(self, name: str, fn):
        def timed(*a, **k):
            with self.part(name):
                return fn(*a, **k)
        return timed


def matmul_rate(m: int, k: int, n: int, seconds: float = 0.5) -> float:
    """GFLOP/s of one-thread (m, k) @ (k, n) products, best of a repeated loop."""
    import torch

    a, b = torch.randn(m, k), torch.randn(k, n)
    for _ in range(3):
        a @ b
    count, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        a @ b
        count += 1
    return 2.0 * m * k * n * count / (time.perf_counter() - t0) / 1e9


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--store", default="outputs", help="artifact store with graph, embeddings, scenes and m")
    ap.add_argument("--model", default="mjolnir-o")
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--warmup-batches", type=int, default=20)
    ap.add_argument("--checkpoint", default=None, help="start from this checkpoint's weights (a trained policy)")
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="TrainConfig fields")
    args = ap.parse_args(argv)

    import torch
    from torch import nn
    from torch.utils.flop_counter import FlopCounterMode

    from kgtool.agents.observation import cosine_matrix
    from kgtool.artifacts import ArtifactStore
    from kgtool.rewards.shaping import RewardConfig
    from kgtool.train import rollout
    from kgtool.train.a3c import LossConfig, SharedAdam, WorkerSpec, worker_parts
    from kgtool.train.config import TrainConfig

    try:
        from kgtool.train import refill
    except ImportError:  # a tree from before rows were refilled (the baseline of a before/after profile)
        refill = None
    from kgtool.train.inputs import resolve_inputs

    torch.set_num_threads(1)
    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        default = getattr(TrainConfig(), key)
        if isinstance(default, bool):
            overrides[key] = value.lower() == "true"
        else:
            overrides[key] = type(default)(value) if default is not None else value
    cfg = TrainConfig(model=args.model, **overrides)
    inputs = resolve_inputs(ArtifactStore(args.store), graph=None, embeddings=None, scenes=None, rooms=cfg.rooms,
                            partial_reward=cfg.partial_reward, max_episode_steps=cfg.max_episode_steps)
    model_inputs = inputs.model_inputs(cfg.train_adjacency, cfg.hidden_size, cfg.dropout, cfg.prev_action)
    spec = WorkerSpec(cfg.model, model_inputs, inputs.train_worlds, cosine_matrix(inputs.word_vectors),
                      inputs.prob_tables, RewardConfig(cfg.target_reward, cfg.step_penalty, cfg.partial_scale),
                      tuple(r.name for r in inputs.rooms), cfg.max_episode_steps, cfg.envs_per_worker,
                      cfg.rollout_steps, LossConfig(cfg.gamma, cfg.tau, cfg.entropy_coef, cfg.value_loss_coef),
                      cfg.grad_clip, [1], sequence_learning=cfg.sequence_learning)
    torch.manual_seed(0)
    local, env, sampler, gen = worker_parts(0, spec)
    shared = worker_parts(0, spec)[0]
    if args.checkpoint:
        from kgtool.train.checkpoints import load_checkpoint

        shared.load_state_dict(load_checkpoint(args.checkpoint)["model_state"])
    local.load_state_dict(shared.state_dict())
    opt = SharedAdam(shared.parameters(), lr=cfg.lr, amsgrad=cfg.amsgrad)
    local_params, shared_params = list(local.parameters()), list(shared.parameters())
    timers = Timers()

    def update(loss):
        with timers.part("backward"):
            local.zero_grad(set_to_none=True)
            loss.backward()
        with timers.part("clip + hand-over"):
            nn.utils.clip_grad_norm_(local_params, cfg.grad_clip)
            for lp, sp in zip(local_params, shared_params):
                sp.grad = lp.grad
        with timers.part("optimiser"):
            opt.step()

    def sync():
        with timers.part("weight copy"):
            local.load_state_dict(shared.state_dict())

    env.observe = timers.wrap("env observe", env.observe)
    env.step = timers.wrap("env step", env.step)
    env.reset = timers.wrap("env reset + results", env.reset)
    env.results = timers.wrap("env reset + results", env.results)
    sampler.sample_many = timers.wrap("episode sampling", sampler.sample_many)
    if hasattr(local, "forward_sequence"):
        local.forward_sequence = timers.wrap("learning forward", local.forward_sequence)
    acting_forward = local.forward
    local.forward = timers.wrap("acting forward", acting_forward)
    loss_fn = rollout.a3c_loss
    rollout.a3c_loss = timers.wrap("loss", loss_fn)

    use_refill = refill is not None and getattr(cfg, "refill", False) and refill.can_refill(local, cfg.sequence_learning)
    if use_refill:
        refill.a3c_loss = timers.wrap("loss", refill.a3c_loss)
        stepper = refill.RefillStepper(local, env, cfg.envs_per_worker, generator=gen, loss_cfg=spec.loss,
                                       rollout_steps=cfg.rollout_steps, update=update, before_rollout=sync)

        def one_batch():  # one rollout of every row (rows refilled as episodes end)
            return stepper.rollout(sampler.sample_many)
    else:
        def one_batch():
            return rollout.run_batch(local, env, sampler.sample_many(cfg.envs_per_worker), generator=gen,
                                     loss_cfg=spec.loss, rollout_steps=cfg.rollout_steps, update=update,
                                     before_rollout=sync, sequence=cfg.sequence_learning)

    for _ in range(args.warmup_batches):
        one_batch()
    timers.cpu.clear()
    timers.calls.clear()

    # FLOPs of one batch, by phase
    flops: dict[str, float] = {}
    with FlopCounterMode(display=False) as counter:
        _, f_steps = one_batch()
    flops["all"] = counter.get_total_flops() / max(1, f_steps)

    load0 = os.getloadavg()
    frames = batches = episodes = 0
    t0, c0 = time.perf_counter(), time.process_time()
    while time.perf_counter() - t0 < args.seconds:
        with timers.part("glue (Python, sampling, state bookkeeping)"):
            records, steps = one_batch()
        frames += steps
        batches += 1
        episodes += len(records)
    cpu = time.process_time() - c0
    load1 = os.getloadavg()

    print(f"model {cfg.model}, {cfg.envs_per_worker} rows, refill {use_refill}, rollout {cfg.rollout_steps} steps, "
          f"torch {torch.__version__}, "
          f"{os.cpu_count()} cpus; load average {load0[0]:.2f} before, {load1[0]:.2f} after")
    print(f"{frames} frames, {episodes} episodes ({frames / max(1, episodes):.1f} frames per episode), "
          f"{batches} batches in {cpu:.1f} CPU-s: {frames / cpu:.0f} frames per CPU-second")
    print(f"\n{'part':45s} {'ms/batch':>9s} {'us/frame':>9s} {'share':>6s}")
    for name, sec in sorted(timers.cpu.items(), key=lambda kv: -kv[1]):
        print(f"{name:45s} {1e3 * sec / batches:9.2f} {1e6 * sec / frames:9.1f} {100 * sec / cpu:5.1f}%")
    gflop_frame = flops["all"] / 1e9
    print(f"\nmatrix-product FLOPs (flop_counter, one batch): {1e3 * gflop_frame:.1f} MFLOP per frame; "
          f"at {frames / cpu:.0f} frames/CPU-s that is {gflop_frame * frames / cpu:.1f} GFLOP/s")
    h = cfg.hidden_size
    lstm_in = getattr(local, "lstm_input_size", 0)
    # the square reference, the acting LSTM's product, the learning pass's input projection, and the GCN's
    # first product at the node-feature width 151 and padded to 152 (MKL's kernels differ a lot between them)
    shapes = [(512, 512, 512), (cfg.envs_per_worker, lstm_in + h, 4 * h), (30 * cfg.envs_per_worker, lstm_in, 4 * h),
              (8080, 151, 151), (8080, 152, 152)]
    for m, k, n in shapes:
        if k > 0:
            print(f"core's one-thread rate, ({m} x {k}) @ ({k} x {n}): {matmul_rate(m, k, n):.1f} GFLOP/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
