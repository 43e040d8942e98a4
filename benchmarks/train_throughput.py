"""Training throughput of MJOLNIR-o: the batched trainer vs a straightforward per-step implementation.

Both run the same model (same weights at the start), the same A3C loss and the same shared Adam on the same
training floorplans, in one process with one BLAS thread, for the same wall-clock time each, alternating in
``--rounds`` slices so that a change of machine load hits both:

* baseline: one episode at a time; each step builds the context matrix from the world's visible objects,
  runs ``MjolnirO.forward_reference`` (node features built and multiplied in full), computes the step's
  reward with ``EpisodeReward``; one update per episode (the released code's structure);
* ours: ``kgtool.train.a3c.run_batch`` over ``--envs`` episodes stepped together (one batched forward per
  step, cached ``(Â Wv) W0b`` per rollout, precomputed per-world type features, vectorised rewards).

Then the real multi-process trainer (``kgtool.train.runs.train``) with 1 and 2 workers for the scaling.

    python benchmarks/train_throughput.py --out benchmarks/_work/out --seconds 60
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


class BaselineTrainer:
    """Per-step, one-episode-at-a-time training of the same model (the released code's structure)."""

    def __init__(self, model, inputs, seed: int):
        from kgtool.agents.observation import cosine_matrix
        from kgtool.train.a3c import SharedAdam
        from kgtool.train.envs import TaskSampler

        self.model, self.inputs = model, inputs
        self.types = inputs.types
        self.cos = cosine_matrix(inputs.word_vectors)
        self.opt = SharedAdam(model.parameters(), lr=1e-4)
        self.gen = torch.Generator().manual_seed(seed)
        self.sampler = TaskSampler(inputs.train_worlds, [r.name for r in inputs.rooms], 30, np.random.default_rng(seed))
        self.index = {t: i for i, t in enumerate(self.types)}

    def episode(self) -> int:
        from kgtool.actions import DONE, NO_ACTION
        from kgtool.agents.base import ObsBatch
        from kgtool.rewards.shaping import EpisodeReward, RewardConfig
        from kgtool.train.a3c import LossConfig, a3c_loss

        model, types = self.model, self.types
        spec = self.sampler.sample()
        ew = self.inputs.train_worlds[spec.world]
        world = self.inputs._raw_worlds[ew.floorplan]  # the simulator World: per-step visibility
        target = types[spec.target]
        table = self.inputs.prob_tables.get(ew.room)
        probs = ({types[j]: float(table[spec.target, j]) for j in np.flatnonzero(table[spec.target])}
                 if table is not None else {})
        er = EpisodeReward(RewardConfig(), probs)
        s, prev = spec.start, NO_ACTION
        state = model.initial_state(1)
        vals, logps, ents, rews = [], [], [], []
        size = float(world.config.image_size)
        for _ in range(30):
            feats = torch.zeros(1, len(types), 4)
            best: dict[int, float] = {}
            for obj, (x1, y1, x2, y2) in world.visible(s):
                i = self.index.get(obj.type)
                if i is None:
                    continue
                area = (x2 - x1) * (y2 - y1)
                if area >= best.get(i, -1.0):
                    best[i] = area
                    feats[0, i] = torch.tensor([1.0, (x1 + x2) / 2 / size, (y1 + y2) / 2 / size, area / size / size])
            ctx = torch.cat([feats, self.cos[:, spec.target].view(1, -1, 1)], dim=-1)
            obs = ObsBatch(ctx, torch.tensor([spec.target]), torch.tensor([prev]))
            logits, value, state = model.forward_reference(obs, state)
            logp = torch.log_softmax(logits, 1)
            a = int(torch.multinomial(logp.exp(), 1, generator=self.gen))
            s = world.step(s, a)
            visible = {o.type for o, _ in world.visible(s)}
            r = er.step(a == DONE, bool(world.goal_mask(target)[s]), visible)
            vals.append(value[0, 0])
            logps.append(logp[0, a])
            ents.append(-(logp * logp.exp()).sum())
            rews.append(r)
            prev = a
            if a == DONE:
                break
        T = len(vals)
        loss, _ = a3c_loss(torch.stack(vals).view(T, 1), torch.stack(logps).view(T, 1), torch.stack(ents).view(T, 1),
                           torch.tensor(rews, dtype=torch.float32).view(T, 1), torch.ones(T, 1, dtype=torch.bool),
                           torch.zeros(1), LossConfig())
        self.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 100.0)
        self.opt.step()
        return T

    def run(self, seconds: float) -> tuple[int, int, float]:
        steps = episodes = 0
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            steps += self.episode()
            episodes += 1
        return steps, episodes, time.perf_counter() - t0


class BatchedTrainer:
    """kgtool's worker loop body: ``run_batch`` over ``envs`` episodes stepped together."""

    def __init__(self, model, inputs, seed: int, envs: int):
        from kgtool.agents.observation import cosine_matrix
        from kgtool.rewards.shaping import RewardConfig
        from kgtool.train.a3c import SharedAdam
        from kgtool.train.envs import BatchedEnv, TaskSampler

        self.model, self.envs = model, envs
        self.opt = SharedAdam(model.parameters(), lr=1e-4)
        self.env = BatchedEnv(inputs.train_worlds, cosine_matrix(inputs.word_vectors), RewardConfig(),
                              inputs.prob_tables)
        self.sampler = TaskSampler(inputs.train_worlds, [r.name for r in inputs.rooms], 30, np.random.default_rng(seed))
        self.gen = torch.Generator().manual_seed(seed)

    def _update(self, loss) -> None:
        self.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), 100.0)
        self.opt.step()

    def run(self, seconds: float) -> tuple[int, int, float]:
        from kgtool.train.a3c import LossConfig, run_batch

        steps = episodes = 0
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            recs, n = run_batch(self.model, self.env, self.sampler.sample_many(self.envs), generator=self.gen,
                                loss_cfg=LossConfig(), update=self._update)
            steps += n
            episodes += len(recs)
        return steps, episodes, time.perf_counter() - t0


def interleaved(trainers: dict, seconds: float, rounds: int) -> dict:
    """Alternate the trainers in ``rounds`` slices of ``seconds / rounds`` each, so machine load hits both."""
    totals = {k: [0, 0, 0.0] for k in trainers}
    for _ in range(rounds):
        for k, t in trainers.items():
            s, e, w = t.run(seconds / rounds)
            totals[k][0] += s
            totals[k][1] += e
            totals[k][2] += w
    return {k: {"steps": s, "episodes": e, "wall_s": w, "steps_per_s": s / w, "episodes_per_s": e / w}
            for k, (s, e, w) in totals.items()}


def scaling_run(store, inputs, workers: int, seconds: float, envs: int) -> dict:
    from kgtool.artifacts import ArtifactStore
    from kgtool.train.config import TrainConfig
    from kgtool.train.runs import train

    with tempfile.TemporaryDirectory(dir=str(store.root.parent)) as tmp:
        cfg = TrainConfig(model="mjolnir-o", minutes=seconds / 60, workers=workers, envs_per_worker=envs,
                          val_episodes_per_room=0, checkpoint_every=10**9, checkpoint_minutes=10**6, name="bench")
        r = train(ArtifactStore(Path(tmp) / "out"), cfg, inputs=inputs, progress=False)
        return {"workers": workers, "episodes": r.session_episodes, "frames": r.frames, "wall_s": r.wall_s,
                "episodes_per_s": r.session_episodes / r.wall_s, "frames_per_s": r.frames / r.wall_s}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="benchmarks/_work/out", help="artifact store holding graph, embeddings, "
                    "m and scenes (kgtool build-graph, export-glove, scenes generate, build-m --room ...)")
    ap.add_argument("--seconds", type=float, default=60.0, help="wall time of each implementation (and of each "
                    "scaling run)")
    ap.add_argument("--rounds", type=int, default=3, help="alternate baseline and batched this many times")
    ap.add_argument("--envs", type=int, default=8, help="episodes per worker stepped together")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-scaling", action="store_true", help="skip the 1 vs 2 worker runs")
    ap.add_argument("--json", help="also write the results to this JSON file")
    args = ap.parse_args()
    torch.set_num_threads(1)

    from kgtool.agents.registry import make_model
    from kgtool.artifacts import ArtifactStore
    from kgtool.scenes.store import load_scene_set
    from kgtool.train.inputs import resolve_inputs

    store = ArtifactStore(args.out)
    t0 = time.perf_counter()
    inputs = resolve_inputs(store, graph=None, embeddings=None, scenes=None,
                            rooms=("kitchen", "living_room", "bedroom", "bathroom"), partial_reward=True,
                            max_episode_steps=30)
    scene_set = load_scene_set(store, None)
    inputs._raw_worlds = {w.floorplan: scene_set.world(w.floorplan) for w in inputs.train_worlds}
    prep = time.perf_counter() - t0
    print(f"inputs: {len(inputs.train_worlds)} training floorplans, V={len(inputs.types)}, "
          f"D={inputs.word_vectors.shape[1]} (prepared in {prep:.1f} s)")
    torch.manual_seed(args.seed)
    proto = make_model("mjolnir-o", **inputs.model_inputs(False, 512, 0.25))
    state = {k: v.clone() for k, v in proto.state_dict().items()}

    def fresh():
        m = make_model("mjolnir-o", **inputs.model_inputs(False, 512, 0.25))
        m.load_state_dict(state)
        return m.train()

    res = interleaved({"baseline": BaselineTrainer(fresh(), inputs, args.seed),
                       "batched": BatchedTrainer(fresh(), inputs, args.seed, args.envs)}, args.seconds, args.rounds)
    base, ours = res["baseline"], res["batched"]
    print(f"baseline (per step, 1 episode): {base['steps_per_s']:.1f} steps/s, {base['episodes_per_s']:.2f} ep/s")
    print(f"batched ({args.envs} episodes):     {ours['steps_per_s']:.1f} steps/s, {ours['episodes_per_s']:.2f} ep/s")
    print(f"speed-up: {ours['steps_per_s'] / base['steps_per_s']:.2f}x steps/s, "
          f"{ours['episodes_per_s'] / base['episodes_per_s']:.2f}x episodes/s")
    result = {"machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                          "python": sys.version.split()[0],
                          "torch": torch.__version__}, "seconds": args.seconds, "envs": args.envs,
              "baseline": base, "batched": ours}
    if not args.no_scaling:
        scale = [scaling_run(store, inputs, w, args.seconds, args.envs) for w in (1, 2)]
        for s in scale:
            print(f"trainer, {s['workers']} worker(s): {s['episodes_per_s']:.2f} ep/s, "
                  f"{s['frames_per_s']:.1f} frames/s")
        print(f"scaling 1 -> 2 workers: {scale[1]['episodes_per_s'] / scale[0]['episodes_per_s']:.2f}x")
        result["scaling"] = scale
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
