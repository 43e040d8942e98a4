#!/usr/bin/env python
"""Benchmark build-graph against the naive baseline on one VG-schema relationships file, in one run.

Each contender runs in its own child process; its peak RSS and CPU time come from ``os.wait4`` (that child
only) and its wall time from the parent:

* ``build-graph``  the full command, ``python -m kgtool build-graph --relationships FILE --force`` into a
                   fresh store (includes hashing the input, writing every output and the heatmap)
* ``count pass``   kgtool's streaming reader + counting loop alone (``count_relationships``)
* ``ijson``        the streaming alternative: ``ijson.items`` (backend reported) + the baseline's loop
* ``naive``        the original approach: ``json.load`` of the whole file + a Python counting loop

    python benchmarks/vg_generate.py --size-mb 700 --out benchmarks/_work/vg_700mb.json   # once
    nice -n 10 python benchmarks/vg_benchmark.py --file benchmarks/_work/vg_700mb.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

COUNT_PASS = """
import sys
from pathlib import Path
from kgtool.graph.aliases import EMPTY
from kgtool.graph.counting import PredicateCanon, count_relationships
from kgtool.graph.names import NameMapper
from kgtool.vocab import MJOLNIR_OBJECT_TYPES
c = count_relationships(Path(sys.argv[1]), NameMapper(MJOLNIR_OBJECT_TYPES), PredicateCanon(EMPTY), None)
print(c.relationships, c.matched)
"""

# the baseline's counting loop: lower-case name lookup, (subject, predicate, object) counter
BASELINE_LOOP = """
import re
from kgtool.vocab import MJOLNIR_OBJECT_TYPES
lookup = {}
for t in MJOLNIR_OBJECT_TYPES:
    lookup[t.lower()] = t
    lookup[re.sub(r"(?<=[a-z])(?=[A-Z])", " ", t).lower()] = t
counts = {}
n = matched = 0
for image in images:
    for r in image["relationships"]:
        s = r["subject"].get("name") or r["subject"]["names"][0]
        o = r["object"].get("name") or r["object"]["names"][0]
        n += 1
        s = lookup.get(s.strip().lower())
        o = lookup.get(o.strip().lower())
        if s is None or o is None:
            continue
        key = (s, r["predicate"].strip().lower(), o)
        counts[key] = counts.get(key, 0) + 1
        matched += 1
print(n, matched)
"""

NAIVE = "import json, sys\nimages = json.load(open(sys.argv[1], encoding='utf-8'))\n" + BASELINE_LOOP
IJSON = ("import ijson, sys\nprint('backend', ijson.backend, file=sys.stderr)\n"
         "images = ijson.items(open(sys.argv[1], 'rb'), 'item')\n" + BASELINE_LOOP)


def run_child(argv: list[str], env: dict | None = None) -> dict:
    """Run one contender; wall seconds, CPU seconds and peak RSS (MiB) of that child alone."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=REPO)
    out, err = b"", b""
    # read the pipes to the end, then reap with wait4 to get this child's rusage
    out = proc.stdout.read()
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{argv[:4]} failed ({proc.returncode}): {err.decode()[-2000:]}")
    return {
        "wall_s": wall, "cpu_s": usage.ru_utime + usage.ru_stime, "peak_rss_mib": usage.ru_maxrss / 1024,
        "stdout": out.decode().strip()[-300:], "stderr": err.decode().strip()[-300:],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--file", type=Path, default=REPO / "benchmarks/_work/vg_700mb.json",
                    help="VG-schema relationships file (generated with --size-mb if missing)")
    ap.add_argument("--size-mb", type=float, default=700.0, help="size to generate when --file is missing")
    ap.add_argument("--skip", nargs="*", default=[], choices=["naive", "ijson", "count", "build"],
                    help="contenders to leave out")
    ap.add_argument("--json-out", type=Path, help="also write the results as JSON here")
    args = ap.parse_args()

    if not args.file.exists():
        print(f"generating {args.file} ({args.size_mb:.0f} MiB) ...", file=sys.stderr)
        subprocess.run([sys.executable, str(REPO / "benchmarks/vg_generate.py"), "--size-mb", str(args.size_mb),
                        "--out", str(args.file)], check=True)
    size = args.file.stat().st_size
    mib = size / (1 << 20)
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""),
           "OMP_NUM_THREADS": "1"}
    results: dict[str, dict] = {}
    work = Path(tempfile.mkdtemp(prefix="kgtool-bench-"))
    try:
        if "build" not in args.skip:
            results["build-graph"] = run_child(
                [sys.executable, "-m", "kgtool", "build-graph", "--relationships", str(args.file), "--out",
                 str(work / "outputs"), "--force", "-q", "--data-dir", str(work)], env)
        if "count" not in args.skip:
            results["count pass"] = run_child([sys.executable, "-c", COUNT_PASS, str(args.file)], env)
        if "ijson" not in args.skip:
            results["ijson"] = run_child([sys.executable, "-c", IJSON, str(args.file)], env)
        if "naive" not in args.skip:
            results["naive"] = run_child([sys.executable, "-c", NAIVE, str(args.file)], env)
    finally:
        shutil.rmtree(work, ignore_errors=True)

    base = results.get("naive")
    try:
        load = os.getloadavg()
    except OSError:
        load = (float("nan"),) * 3
    print(f"file {args.file} ({mib:.0f} MiB); {platform.machine()}, {os.cpu_count()} CPUs, "
          f"Python {platform.python_version()}, load average before/after {load[0]:.1f}")
    print(f"{'contender':14s} {'wall s':>8s} {'MiB/s':>7s} {'CPU s':>7s} {'MiB/CPU-s':>9s} {'peak RSS':>9s}"
          f" {'speed vs naive':>15s}")
    for name, r in results.items():
        ratio = f"{base['wall_s'] / r['wall_s']:.2f}x" if base else "-"
        print(f"{name:14s} {r['wall_s']:8.1f} {mib / r['wall_s']:7.1f} {r['cpu_s']:7.1f} {mib / r['cpu_s']:9.1f}"
              f" {r['peak_rss_mib']:7.0f} MiB {ratio:>15s}")
    if args.json_out:
        args.json_out.write_text(json.dumps({"file": str(args.file), "bytes": size, "results": results}, indent=2))


if __name__ == "__main__":
    main()
