"""Evaluation cost of SAVN's test-time adaptation on an imported release-layout checkpoint.

One process, one BLAS thread, the evaluator's call (``model(obs, state)`` under ``torch.no_grad``) on a batch
of ``--batch`` episodes for ``--steps`` steps, with random (512, 7, 7) maps; three models built from the same
random SAVN state dict (the release's names and shapes) through ``kgtool runs import``:

* ``savn``: the release's evaluation (an inner SGD step after every 6 actions, at most 4 per episode);
* ``savn (gradient limit 0)``: the same weights, never adapting (SAVN's policy alone);
* ``nonadaptive-a3c``: SAVN's base A3C on ``baseline-release`` (the same network without the learned loss).

The three alternate in ``--rounds`` slices so that a change of machine load hits all of them; the ratio
column divides by the non-adaptive A3C's steps per second.

    python benchmarks/savn_release_eval.py --rounds 3 --steps 30 --batch 16
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))  # the tests' released state dicts


def _models(tmp: Path):
    from _released import D, V, glove_text, released_state_dict, save
    from kgtool.artifacts import ArtifactStore
    from kgtool.train.checkpoints import load_trained_agent
    from kgtool.train.release_import import ImportConfig, import_release

    store = ArtifactStore(tmp / "outputs")
    glove = glove_text(tmp / "glove.txt", np.random.default_rng(1).normal(size=(V, D)).astype(np.float32))
    savn = save(released_state_dict("savn"), tmp / "savn.dat")
    a3c = save(released_state_dict("nonadaptive-a3c"), tmp / "a3c.dat")
    out = {}
    for label, path, cfg in (("savn", savn, ImportConfig(format="savn")),
                             ("savn (gradient limit 0)", savn, ImportConfig(format="savn", name="s0", gradient_limit=0)),
                             ("nonadaptive-a3c", a3c, ImportConfig(format="nonadaptive-a3c"))):
        res = import_release(store, cfg, path, glove=glove)
        out[label] = load_trained_agent(store, res.artifact.name).model
    return out, V


def _episode(model, v: int, batch: int, steps: int, feats: torch.Tensor) -> float:
    from kgtool.agents.base import ObsBatch

    state = None
    targets = torch.arange(batch) % v
    t0 = time.perf_counter()
    with torch.no_grad():
        for t in range(steps):
            obs = ObsBatch(torch.zeros(batch, v, 5), targets, torch.full((batch,), 6), feats[t % len(feats)])
            _, _, state = model(obs, state)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=30, help="steps per episode (the inner steps fall in the first 24)")
    ap.add_argument("--batch", type=int, default=16)
    args = ap.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        models, v = _models(Path(tmp))
        feats = torch.rand(8, args.batch, 512, 7, 7, generator=torch.Generator().manual_seed(0))
        seconds = {k: 0.0 for k in models}
        for _ in range(args.rounds):
            for label, model in models.items():
                seconds[label] += _episode(model, v, args.batch, args.steps, feats)
    steps = args.rounds * args.steps * args.batch
    base = steps / seconds["nonadaptive-a3c"]
    print(f"# {platform.node()} {platform.processor() or platform.machine()}, torch {torch.__version__}, 1 thread, "
          f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"# batch {args.batch}, {args.steps} steps per episode, {args.rounds} rounds")
    print("| model | steps/s | ratio to nonadaptive-a3c |")
    print("|---|---|---|")
    for label, s in seconds.items():
        print(f"| {label} | {steps / s:.1f} | {steps / s / base:.2f} |")


if __name__ == "__main__":
    main()
