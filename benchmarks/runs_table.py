"""What finished training runs cost and reached: one row per run, from its manifest and validation.csv.

For each run: model, learning rate, episodes, frames, wall and CPU seconds of training (every process of the
run), frames per CPU-second and its ratio to the first run given (the runs of one pipeline share the machine
and its load, so the ratio is the throughput comparison of the real trainer on the whole scene set), the best
validation SR and where it was reached, and the validation curve (SR at each validation, with the CPU seconds
spent by then: validation quality per CPU-second).

    python benchmarks/runs_table.py --store outputs mjolnir-o/v4 baseline/v1 savn/v1 [--md]
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from kgtool.jsonio import load_json


def run_row(folder: Path) -> dict:
    """The figures of one finished run folder (``runs/<name>/vN``)."""
    m = load_json(folder / "manifest.json")
    cfg = load_json(folder / "config.json")
    curve = []
    val = folder / "validation.csv"
    if val.is_file():
        with val.open(newline="") as fh:
            for r in csv.DictReader(fh):
                curve.append((int(r["episode"]), float(r["sr"]), float(r.get("cpu_s") or "nan")))
    best = m.get("best") or {}
    cpu = float(m.get("cpu_s") or 0.0)
    frames = int(m.get("frames") or 0)
    return {"run": f"{m['name']}/v{m['version']}", "model": m.get("model", cfg.get("model")), "lr": cfg.get("lr"),
            "episodes": int(m.get("episodes_trained") or 0), "frames": frames, "wall_s": float(m.get("wall_s") or 0),
            "cpu_s": cpu, "fpcs": frames / cpu if cpu else float("nan"), "best_sr": best.get("sr"),
            "best_at": best.get("episodes"), "curve": curve}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", type=Path, default=Path("outputs"), help="root of the artifact store")
    ap.add_argument("runs", nargs="+", help="run refs name/vN (the first is the throughput reference)")
    ap.add_argument("--md", action="store_true", help="print a Markdown table")
    args = ap.parse_args(argv)
    rows = []
    for ref in args.runs:
        folder = args.store / "runs" / ref
        if not (folder / "manifest.json").is_file():
            print(f"error: {folder} is not a finished run", file=sys.stderr)
            return 2
        rows.append(run_row(folder))
    ref_fpcs = rows[0]["fpcs"]
    if args.md:
        print("| run | lr | episodes | frames | wall s | CPU s | frames / CPU-s | ratio | best val SR (episodes) |"
              " validation SR by CPU-s |")
        print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        curve = ", ".join(f"{sr:.0%} @{cpu:,.0f}" for _, sr, cpu in r["curve"])
        best = "" if r["best_sr"] is None else f"{r['best_sr']:.0%} ({r['best_at']:,})"
        cells = [r["run"], f"{r['lr']:g}" if r["lr"] else "", f"{r['episodes']:,}", f"{r['frames']:,}",
                 f"{r['wall_s']:,.0f}", f"{r['cpu_s']:,.0f}", f"{r['fpcs']:.0f}", f"{r['fpcs'] / ref_fpcs:.2f}", best,
                 curve]
        print(("| " + " | ".join(cells) + " |") if args.md else "  ".join(cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
