#!/usr/bin/env python
"""Evaluation speed of MJOLNIR-o over 1000 episodes: one process against every core, in the same run.

The same episode list (250 per room type from the built-in test floorplans) is evaluated twice with the
production loop (`kgtool.evaluate.runner.run_all`): once with ``--workers 1`` (the baseline) and once with
all cores; the script checks that both give identical per-episode results and prints episodes/s, agent
steps/s and the speed-up.

The model is the run given with ``--run`` (its chosen checkpoint), or else an untrained MJOLNIR-o built from
the registry over the pipeline's graph and word vectors (the compute per step is the same as a trained one;
episode lengths differ, hence steps/s is the number to compare). ``--no-done`` forbids the Done action, so
every episode runs to its step limit: the worst case, and a length that does not depend on the weights.

    nice -n 10 python benchmarks/eval_speed.py --no-done
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def _untrained_mjolnir(store, seed: int):
    """MJOLNIR-o over the (demo) graph and offline embeddings, built or reused in the benchmark's store."""
    import torch

    from kgtool.agents.observation import ObservationBuilder
    from kgtool.agents.registry import make_model
    from kgtool.embeddings.config import ExportConfig
    from kgtool.embeddings.export import export_embeddings
    from kgtool.evaluate.models import EvalModel
    from kgtool.graph.build import GraphConfig, build_graph
    from kgtool.train.inputs import read_embeddings, read_graph

    g = build_graph(GraphConfig(), store)
    e = export_embeddings(ExportConfig(), store)
    graph = read_graph(g.artifact)
    wv = read_embeddings(e.artifact, graph.types, g.artifact.ref)
    torch.manual_seed(seed)
    model = make_model("mjolnir-o", types=graph.types, adjacency=graph.adjacency,
                       adjacency_weighted=graph.adjacency_weighted if graph.adjacency_weighted is not None
                       else graph.adjacency, word_vectors=wv).eval()
    return EvalModel("mjolnir-o (untrained)", "mjolnir-o", model, ObservationBuilder(graph.types, wv),
                     tuple(graph.types))


class _NoDone:
    """Wraps a model so that Done is never sampled (every episode runs to its step limit)."""

    def __init__(self, model):
        self.model = model

    def initial_state(self, batch):
        return self.model.initial_state(batch)

    def __call__(self, obs, state):
        logits, value, state = self.model(obs, state)
        logits = logits.clone()
        logits[:, 5] = -1e9
        return logits, value, state

    def eval(self):
        return self


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "_work" / "eval_outputs",
                    help="artifact store of the benchmark (scenes, graph, embeddings, episodes are reused)")
    ap.add_argument("--run", default=None, help="a trained run in --out to benchmark (default: untrained MJOLNIR-o)")
    ap.add_argument("--per-room", type=int, default=250, help="episodes per room type (default 250: 1000 in all)")
    ap.add_argument("--workers", type=int, default=0, help="processes of the parallel run (0 = every core)")
    ap.add_argument("--no-done", action="store_true", help="forbid Done: every episode runs to its step limit")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    from kgtool.artifacts import ArtifactStore
    from kgtool.cores import available_cores
    from kgtool.evaluate.config import EpisodesConfig, EvalConfig
    from kgtool.evaluate.episodes import generate_episodes
    from kgtool.evaluate.models import load_models
    from kgtool.evaluate.runner import run_all
    from kgtool.scenes.store import ensure_builtin_scenes, load_scene_set

    store = ArtifactStore(args.out)
    t0 = time.perf_counter()
    scenes = ensure_builtin_scenes(store, seed=0)
    scene_set = load_scene_set(store, str(scenes.path))
    ep = generate_episodes(store, EpisodesConfig(per_room=args.per_room, seed=args.seed, scenes=str(scenes.path)))
    if args.run:
        model = load_models(store, EvalConfig(runs=(args.run,)))[0]
    else:
        model = _untrained_mjolnir(store, args.seed)
    if args.no_done:
        model.model = _NoDone(model.model)
    setup = time.perf_counter() - t0
    episodes = ep.episodes
    cores = args.workers or available_cores()
    print(f"setup {setup:.1f} s: {len(episodes)} episodes from {ep.artifact.ref}, scenes {scenes.ref}; "
          f"model {model.label}; {cores} cores for the parallel run")

    timings = {}
    results = {}
    for workers in (1, cores):
        cfg = EvalConfig(random=True, workers=workers, seed=args.seed)
        t = time.perf_counter()
        traces = run_all([model], episodes, scene_set, cfg)["sampled"]
        timings[workers] = time.perf_counter() - t
        results[workers] = [tr.result for tr in traces]
        steps = sum(r.length for r in results[workers])
        sr = np.mean([r.success for r in results[workers]])
        print(f"workers={workers:2d}: {timings[workers]:7.1f} s  {len(traces) / timings[workers]:7.1f} episodes/s  "
              f"{steps / timings[workers]:8.0f} steps/s  ({steps} steps, SR {100 * sr:.1f} %)")
    same = results[1] == results[cores]
    print(f"identical per-episode results: {same}")
    print(f"speed-up with {cores} workers: {timings[1] / timings[cores]:.2f}x")
    print(f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} CPUs visible, "
          f"{available_cores()} usable, torch {torch.__version__}, python {platform.python_version()}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
