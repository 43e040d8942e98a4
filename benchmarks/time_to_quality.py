"""Time to quality: validation SR of a training configuration against wall seconds, CPU seconds, episodes and frames.

Trains one configuration for a fixed wall-clock budget (``kgtool.train.runs.train``, the local backend), with
a validation every ``--checkpoint-minutes`` on the validation floorplans (17-20 of each room, never the test
floorplans), then prints the validation curve and the SR reached by 15 and 60 minutes of wall time, with the
machine's load average sampled during the run. Every training change is judged by this figure, not by
frames/s alone; trials and their results go to BENCHMARKS.md ("time to quality").

    python benchmarks/time_to_quality.py --store outputs --name ttq-default --minutes 15
    python benchmarks/time_to_quality.py --store outputs --name ttq-b16 --minutes 15 --set envs_per_worker=16 lr=3e-3

``--set`` takes ``TrainConfig`` fields (``field=value``; numbers, true/false and strings are parsed). A run
stopped by the session can be continued with ``--resume``: the curve then covers every session.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import sys
import threading
import time
from pathlib import Path


def _parse_value(text: str):
    if "," in text:  # a tuple field, e.g. holdout_targets=Mug,CD,Towel,Vase
        return tuple(t.strip() for t in text.split(",") if t.strip())
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


class LoadSampler(threading.Thread):
    """The 1-minute load average every ``every`` seconds while the run trains."""

    def __init__(self, every: float = 30.0):
        super().__init__(daemon=True)
        self.every, self.samples, self._halt = every, [], threading.Event()

    def run(self) -> None:
        while not self._halt.wait(self.every):
            self.samples.append(os.getloadavg()[0])

    def stop(self) -> list[float]:
        self._halt.set()
        return self.samples


def read_curve(run_path: Path) -> list[dict[str, float]]:
    with open(run_path / "validation.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    return [{k: float(r[k]) if r.get(k) not in (None, "") else None
             for k in ("episode", "frames", "wall_s", "cpu_s", "sr", "spl", "episodes")} for r in rows]


def sr_at(curve: list[dict[str, float]], minutes: float) -> dict[str, float] | None:
    """The last validation taken within ``minutes`` of wall time (None if there is none)."""
    within = [c for c in curve if c["wall_s"] is not None and c["wall_s"] <= minutes * 60 + 30]
    return within[-1] if within else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--store", default="outputs", help="artifact store with graph, embeddings, scenes and m")
    ap.add_argument("--name", required=True, help="run name (outputs/runs/<name>)")
    ap.add_argument("--model", default="mjolnir-o")
    ap.add_argument("--minutes", type=float, default=15.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--checkpoint-minutes", type=float, default=2.5)
    ap.add_argument("--val-episodes", type=int, default=100, help="validation episodes per room type")
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="TrainConfig fields")
    ap.add_argument("--resume", action="store_true", help="continue the run named --name")
    ap.add_argument("--json", help="write the result here (default benchmarks/_work/ttq-<name>.json)")
    args = ap.parse_args(argv)

    import torch

    from kgtool.artifacts import ArtifactStore
    from kgtool.train.config import TrainConfig
    from kgtool.train.runs import train

    torch.set_num_threads(1)
    fields = {k: _parse_value(v) for k, v in (s.split("=", 1) for s in args.set)}
    cfg = TrainConfig(model=args.model, name=args.name, minutes=args.minutes, workers=args.workers,
                      checkpoint_minutes=args.checkpoint_minutes, checkpoint_every=10**9,
                      val_episodes_per_room=args.val_episodes, **fields)
    store = ArtifactStore(args.store)
    load0 = os.getloadavg()[0]
    sampler = LoadSampler()
    sampler.start()
    t0 = time.time()
    if args.resume:
        result = train(store, cfg, resume=args.name, progress=False, log=print,
                       overrides={"minutes": args.minutes, "workers": args.workers})
    else:
        result = train(store, cfg, progress=False, log=print, force=True)
    loads = [load0, *sampler.stop(), os.getloadavg()[0]]
    curve = read_curve(Path(result.run_dir))
    print(f"\n{args.name}: {cfg.model}, {', '.join(f'{k}={v}' for k, v in fields.items()) or 'defaults'}; "
          f"{result.episodes:,} episodes, {result.frames:,} frames in {time.time() - t0:.0f} s; "
          f"load average {min(loads):.1f}-{max(loads):.1f} (mean {sum(loads) / len(loads):.1f})")
    print(f"{'episodes':>9} {'frames':>10} {'wall s':>7} {'CPU s':>7} {'val SR':>7} {'val SPL':>7}")
    for c in curve:
        cpu = f"{c['cpu_s']:.0f}" if c["cpu_s"] is not None else "-"
        print(f"{c['episode']:9.0f} {c['frames']:10.0f} {c['wall_s']:7.0f} {cpu:>7} {c['sr']:7.1%} {c['spl']:7.1%}")
    summary = {m: sr_at(curve, m) for m in (15, 30, 60, 120)}
    for m, c in summary.items():
        if c is not None and c["wall_s"] >= 0.8 * m * 60:
            print(f"validation SR by {m} min: {c['sr']:.1%} (SPL {c['spl']:.1%}, {c['episode']:,.0f} episodes)")
    out = Path(args.json or Path(__file__).resolve().parent / "_work" / f"ttq-{args.name}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "name": args.name, "config": cfg.to_dict(), "set": fields, "episodes": result.episodes,
        "frames": result.frames, "artifact": str(result.run_dir), "curve": curve, "load": loads,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "torch": torch.__version__},
    }, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
