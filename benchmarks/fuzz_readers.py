"""Fuzz every reader of users' files with hypothesis: >= 10,000 cases each (the CI test runs a bounded number).

The targets, their seeds and the property are in ``tests/_fuzz_targets.py``: each case returns or raises a
one-line KgtoolError; another exception or a case over the timeout is a finding. Findings are collected, not
raised, so every reader runs its full count; the script prints, per reader, cases run, results, one-line
errors, findings (type, message, where) and the time, and exits 1 when there is any finding.

Example (the figures in BENCHMARKS.md): nice -n 19 python benchmarks/fuzz_readers.py --cases 10000
One reader: nice -n 19 python benchmarks/fuzz_readers.py --cases 10000 --only glove-gz
Both cores, one reader per process: python benchmarks/fuzz_readers.py --cases 10000 --jobs 2
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import traceback
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

import hypothesis
from hypothesis import HealthCheck, Phase, given, settings

import _fuzz_targets as ft


def run_target(target: ft.Target, cases: int, seed: int | None) -> dict:
    outcomes: Counter = Counter()
    findings: dict[str, int] = {}
    examples: dict[str, object] = {}
    with tempfile.TemporaryDirectory(prefix=f"fuzz-{target.name}-") as tmp:
        counter = [0]

        @settings(max_examples=cases, deadline=None, database=None, phases=[Phase.generate],
                  suppress_health_check=list(HealthCheck), derandomize=False)
        @given(ft.case_strategy(target))
        def one(case):
            counter[0] += 1
            root = Path(tmp) / f"c{counter[0]}"
            root.mkdir()
            try:
                outcomes[ft.check_case(target, root, case)] += 1
            except Exception as exc:  # a finding: collect it, keep fuzzing
                tb = traceback.extract_tb(exc.__traceback__)
                where = next((f"{Path(f.filename).name}:{f.lineno}" for f in reversed(tb)
                              if "/kgtool/" in f.filename), "?")
                key = f"{type(exc).__name__} at {where}: {str(exc).splitlines()[0][:100] if str(exc) else ''}"
                findings[key] = findings.get(key, 0) + 1
                examples.setdefault(key, case)
                outcomes["finding"] += 1
            finally:
                import shutil

                shutil.rmtree(root, ignore_errors=True)

        if seed is not None:
            one = hypothesis.seed(seed)(one)
        t0 = time.perf_counter()
        one()
        wall = time.perf_counter() - t0
    return {"cases": counter[0], "outcomes": outcomes, "findings": findings, "examples": examples, "wall_s": wall}


def _run_named(name: str, cases: int, seed: int | None) -> dict:
    """run_target by reader name, in a worker process (examples kept as text: cases need not pickle)."""
    r = run_target(ft.targets()[name], cases, seed)
    r["examples"] = {k: repr(v)[:600] for k, v in r["examples"].items()}
    return r


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=10_000, help="cases per reader")
    ap.add_argument("--only", action="append", help="reader name (repeatable); default all")
    ap.add_argument("--seed", type=int, default=None, help="hypothesis seed (default: a fresh draw each run)")
    ap.add_argument("--show", action="store_true", help="print one input per finding")
    ap.add_argument("--jobs", type=int, default=1, help="readers fuzzed at once, one process each")
    args = ap.parse_args()
    targets = ft.targets()
    names = args.only or list(targets)
    unknown = [n for n in names if n not in targets]
    if unknown:
        print(f"unknown readers: {', '.join(unknown)}; known: {', '.join(targets)}", file=sys.stderr)
        return 2
    print(f"load average before: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")
    print(f"{'reader':22s} {'cases':>7s} {'results':>8s} {'errors':>7s} {'findings':>8s} {'wall s':>7s} {'ms/case':>7s}")
    total_findings = 0
    if args.jobs > 1:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        pool = ProcessPoolExecutor(max_workers=args.jobs)
        futures = {pool.submit(_run_named, n, args.cases, args.seed): n for n in names}
        results = ((futures[f], f.result()) for f in as_completed(futures))
    else:
        results = ((n, run_target(targets[n], args.cases, args.seed)) for n in names)
    for name, r in results:
        o = r["outcomes"]
        total_findings += o["finding"]
        print(f"{name:22s} {r['cases']:7d} {o['ok']:8d} {o['error']:7d} {o['finding']:8d} {r['wall_s']:7.1f} "
              f"{1000 * r['wall_s'] / max(1, r['cases']):7.2f}", flush=True)
        for key, n in sorted(r["findings"].items(), key=lambda kv: -kv[1]):
            print(f"    {n:5d} x {key}")
            if args.show:
                ex = r["examples"][key]
                print(f"          e.g. {ex if isinstance(ex, str) else repr(ex)}"[:600])
    print(f"load average after: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")
    print(f"total findings: {total_findings}")
    return 1 if total_findings else 0


if __name__ == "__main__":
    raise SystemExit(main())
