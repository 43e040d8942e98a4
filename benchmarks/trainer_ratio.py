"""Frames per CPU-second of ``kgtool train`` from two source trees, alternating, in one run on one machine.

Each round trains MJOLNIR-o with each tree's own defaults for ``--minutes`` (``kgtool train --minutes M
--workers W``, validation included: the trainer's checkpoints and its final validation count), one tree
after the other, and reads frames and CPU seconds (the main process and its workers) from the finished
run: its manifest, or its last validation.csv row where that is later (it is taken after the final
validation, which the manifests of older trees leave out). The trees alternate so that a change of machine
load hits both; the ratio is of the sums.

    git worktree add /tmp/kgtool-old cc7152f
    python benchmarks/trainer_ratio.py --old /tmp/kgtool-old --new . --store outputs --minutes 2.5 --rounds 2

The store needs graph, embeddings, scenes and m artifacts (the pipeline's first stages); the runs are
written under it as ``runs/ratio-<old|new>-<round>``.
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
from pathlib import Path

from kgtool.jsonio import load_json


def train_once(tree: Path, store: Path, name: str, minutes: float, workers: int, extra: list[str]) -> dict:
    """One ``kgtool train`` with ``tree`` first on the import path; its manifest's cost figures."""
    env = {**os.environ, "PYTHONPATH": str(tree.resolve())}
    # run from the tree itself: ``python -m`` puts the working directory first on the import path
    cmd = [sys.executable, "-m", "kgtool", "train", "--model", "mjolnir-o", "--minutes", str(minutes),
           "--workers", str(workers), "--name", name, "--out", str(store), "--quiet", "--force", *extra]
    load0 = os.getloadavg()[0]
    subprocess.run(cmd, env=env, cwd=tree.resolve(), check=True, stdout=subprocess.DEVNULL)
    versions = sorted((store / "runs" / name).glob("v*"), key=lambda p: int(p.name[1:]))
    manifest = load_json(versions[-1] / "manifest.json")
    cpu_s = float(manifest["cpu_s"])
    with open(versions[-1] / "validation.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    if rows and rows[-1].get("cpu_s"):  # taken after the final validation (older manifests stop before it)
        cpu_s = max(cpu_s, float(rows[-1]["cpu_s"]))
    return {"commit": manifest.get("git_commit", "")[:7], "frames": int(manifest["frames"]), "cpu_s": cpu_s,
            "episodes": int(manifest["episodes_trained"]), "wall_s": float(manifest["wall_s"]),
            "best_sr": (manifest.get("best") or {}).get("sr"), "load": (load0, os.getloadavg()[0])}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--old", required=True, type=Path, help="source tree of the baseline (a git worktree)")
    ap.add_argument("--new", default=Path("."), type=Path, help="source tree to compare (default: this one)")
    ap.add_argument("--store", default=Path("outputs").resolve(), type=lambda t: Path(t).resolve())
    ap.add_argument("--minutes", type=float, default=2.5, help="training minutes per run")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--train-arg", action="append", default=[], help="extra kgtool train argument (both trees)")
    args = ap.parse_args(argv)
    totals = {"old": [0, 0.0], "new": [0, 0.0]}
    print(f"{os.cpu_count()} cpus; {args.rounds} rounds of {args.minutes:g} min per tree")
    for rnd in range(args.rounds):
        order = (("old", args.old), ("new", args.new)) if rnd % 2 == 0 else (("new", args.new), ("old", args.old))
        for tag, tree in order:
            r = train_once(tree, args.store, f"ratio-{tag}-{rnd}", args.minutes, args.workers, args.train_arg)
            totals[tag][0] += r["frames"]
            totals[tag][1] += r["cpu_s"]
            sr = "-" if r["best_sr"] is None else f"{100 * r['best_sr']:.1f}"
            print(f"round {rnd} {tag} ({r['commit']}): {r['frames']:,} frames, {r['episodes']:,} episodes in "
                  f"{r['cpu_s']:.0f} CPU-s "
                  f"({r['frames'] / r['cpu_s']:.0f} frames/CPU-s), wall {r['wall_s']:.0f} s, best val SR {sr} %, "
                  f"load {r['load'][0]:.2f} -> {r['load'][1]:.2f}", flush=True)
    old = totals["old"][0] / totals["old"][1]
    new = totals["new"][0] / totals["new"][1]
    print(f"old {old:.0f} frames/CPU-s, new {new:.0f} frames/CPU-s: ratio {new / old:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
