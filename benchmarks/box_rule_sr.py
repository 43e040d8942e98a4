"""What the box rule does to SR: one trained MJOLNIR-o checkpoint evaluated with kgtool's rule (the largest
visible instance of a type) and with the released MJOLNIR's (mean of the instances' box centres, area of the
box enclosing them), on the same episodes, with the paired difference.

The checkpoint (``--run``: a run ref of ``--out``, or a run version folder elsewhere, read only) is written
twice into ``--out`` as runs ``<name>-largest`` and ``<name>-release``, identical but for the ``box_rule`` of
their ``observation``; then ``kgtool eval`` runs both on ``--episodes`` (at nice 19).

    python benchmarks/box_rule_sr.py --out STORE --run /path/to/runs/mjolnir-o/v1 --episodes test-250 --name box
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from kgtool.jsonio import load_json


def write_run(store, name: str, data: dict, source: Path, rule: str):
    from kgtool.train.checkpoints import CHECKPOINT_DIR, save_checkpoint

    data = dict(data)
    data["observation"] = dict(data.get("observation") or {}) | {"box_rule": rule}
    build = store.begin("runs", name, params={"source": str(source), "box_rule": rule})
    if build.existing is not None:
        return build.existing
    config = load_json(source / "config.json")
    with build as w:
        path = save_checkpoint(w / CHECKPOINT_DIR, data)
        (w / "config.json").write_text(json.dumps(config | {"box_rule": rule}, indent=1) + "\n")
        (w / "best.json").write_text(json.dumps({"checkpoint": path.name, "episodes": data["episodes"]}) + "\n")
    return build.artifact


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--run", required=True)
    ap.add_argument("--episodes", required=True)
    ap.add_argument("--scenes", default=None)
    ap.add_argument("--name", default="box")
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    from kgtool.artifacts import ArtifactStore
    from kgtool.train.checkpoints import load_checkpoint, resolve_checkpoint

    store = ArtifactStore(args.out)
    src = Path(args.run) if Path(args.run).is_dir() else store.resolve(args.run, "runs").path
    ckpt = resolve_checkpoint(src, "best")
    data = load_checkpoint(ckpt)
    names = []
    for rule in ("largest", "release"):
        write_run(store, f"{args.name}-{rule}", data, src, rule)
        names.append(f"{args.name}-{rule}")
    cmd = ["nice", "-n", "19", sys.executable, "-m", "kgtool", "eval", *sum((["--run", n] for n in names), []),
           "--episodes", args.episodes, "--workers", str(args.workers), "--name", args.name, "--out", str(args.out),
           *(["--scenes", args.scenes] if args.scenes else [])]
    load0 = os.getloadavg()[0]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode:
        raise SystemExit(p.stdout + p.stderr)
    rows: dict[str, dict[str, dict]] = {n: {} for n in names}
    with open(store.resolve(args.name, "eval").path / "episodes.csv", newline="") as fh:
        for r in csv.DictReader(fh):
            if r["stop"] == "sampled" and r["model"] in rows:
                rows[r["model"]][r["episode_id"]] = r
    ids = sorted(set(rows[names[0]]) & set(rows[names[1]]))

    def get(n, k):
        return np.array([float(rows[n][i][k] in ("1", "True", "true")) if k == "success" else float(rows[n][i][k])
                         for i in ids])

    rng = np.random.default_rng(0)
    print(f"# {ckpt} ({data['episodes']} episodes trained), {len(ids)} episodes of {args.episodes}; "
          f"load average {load0:.2f} -> {os.getloadavg()[0]:.2f}")
    print("| box rule | SR % | SPL % |\n|---|---|---|")
    for n in names:
        print(f"| {n.rsplit('-', 1)[1]} | {100 * get(n, 'success').mean():.1f} | {100 * get(n, 'spl').mean():.1f} |")
    for k in ("success", "spl"):
        d = get(names[1], k) - get(names[0], k)
        boot = d[rng.integers(0, len(d), size=(4000, len(d)))].mean(axis=1)
        lo, hi = np.quantile(boot, [0.025, 0.975])
        print(f"release - largest, {k}: {100 * d.mean():+.1f} points [{100 * lo:+.1f}, {100 * hi:+.1f}]")


if __name__ == "__main__":
    main()
