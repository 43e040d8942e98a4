"""Benchmark `kgtool export-glove` on a glove.840B-sized file against bare line iteration and a full load.

Measured in the same run, each in its own process (so that each peak RSS is its own):
  * bare     - `for line in open(path, "rb")`, counting lines: the floor for any Python line reader
  * bare-txt - the same in text mode (utf-8 decoding), what a naive reader does
  * export   - `kgtool export-glove` for the 101-type vocabulary, the whole command (start-up, imports, the
               files and the heatmap included), cold (the file's sha256 computed on the way, as on a first
               run) and warm (`--force` again: sha256 cached, the scan alone)
Wall and CPU seconds are both reported: on a shared machine the CPU time is the steadier comparison.
  * scan     - the reader alone (kgtool.embeddings.reader.scan_glove for the vocabulary's candidate tokens,
               imports excluded), without and with the sha256 computed on the way
  * pandas   - `pandas.read_csv` of the whole first 10% of the file into memory (a full-load baseline;
               its time x10 estimates a full load, which would not fit the 200 MB goal by far)
The exported vectors are checked against the generator's pool, line by line.

    python benchmarks/glove_export.py                          # generates benchmarks/_work/glove_2.2M_300d.txt
    python benchmarks/glove_export.py --words 200000           # a quick run on a smaller file
    python benchmarks/glove_export.py --file path/to/glove.840B.300d.txt --no-check
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
WORK = HERE / "_work"


def child(mode: str, path: str, extra: str) -> None:
    """Run one measurement in this process and print a JSON line (seconds, peak RSS)."""
    t0, c0 = time.perf_counter(), time.process_time()
    info: dict = {}
    if mode == "bare":
        n = 0
        with open(path, "rb") as fh:
            for _line in fh:
                n += 1
        info["lines"] = n
    elif mode == "bare-txt":
        n = 0
        with open(path, encoding="utf-8", errors="replace") as fh:
            for _line in fh:
                n += 1
        info["lines"] = n
    elif mode == "pandas":
        import csv

        import pandas as pd

        df = pd.read_csv(path, sep=" ", header=None, quoting=csv.QUOTE_NONE, on_bad_lines="skip",
                         engine="c", index_col=0, dtype={0: str}, keep_default_na=False)
        info["rows"] = int(df.shape[0])
        info["cols"] = int(df.shape[1])
    elif mode in ("scan", "scan+sha256"):
        from kgtool.embeddings.lookup import candidates_for, tokens_needed
        from kgtool.embeddings.reader import scan_glove
        from kgtool.vocab import DEFAULT_VOCABULARY

        wanted = set().union(*(tokens_needed(candidates_for(t)) for t in DEFAULT_VOCABULARY))
        t0, c0 = time.perf_counter(), time.process_time()  # the reader alone, imports excluded
        r = scan_glove(path, wanted, compute_sha256=mode.endswith("sha256"))
        info.update(lines=r.lines_read, wanted=len(wanted), hits=len(r.hits))
    elif mode == "export":
        sys.argv = ["kgtool", "export-glove", "--glove", path, "--out", extra, "--quiet"] + (
            ["--force"] if os.environ.get("BENCH_FORCE") else [])
        from kgtool.cli import app

        try:
            app(standalone_mode=False)
        except SystemExit as exc:  # pragma: no cover
            if exc.code:
                raise
    info["seconds"] = time.perf_counter() - t0
    ru = resource.getrusage(resource.RUSAGE_SELF)
    # CPU of all threads (the sha256 helper included): the whole process for export, else the measured part
    info["cpu_seconds"] = ru.ru_utime + ru.ru_stime if mode == "export" else time.process_time() - c0
    info["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print("BENCH " + json.dumps(info), flush=True)


def measure(mode: str, path: Path, extra: str = "", env: dict | None = None) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", mode, "--file", str(path), "--extra", extra]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, **(env or {}),
                                                                 "PYTHONPATH": str(REPO)})
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"{mode} failed:\n{p.stdout}\n{p.stderr}")
    line = next(ln for ln in p.stdout.splitlines() if ln.startswith("BENCH "))
    info = json.loads(line[6:])
    info["wall_seconds"] = wall  # process start, imports and all
    return info


def write_slice(src: Path, dst: Path, fraction: float) -> int:
    total = sum(1 for _ in open(src, "rb"))
    keep = int(total * fraction)
    with open(src, "rb") as fin, open(dst, "wb") as fout:
        for i, line in enumerate(fin):
            if i >= keep:
                break
            fout.write(line)
    return keep


def check_vectors(out: Path, dim: int, seed: int) -> int:
    """Every exported single-token vector equals the generator's pool row of its line."""
    sys.path.insert(0, str(HERE))
    import numpy as np
    from glove_generate import POOL, pool_values

    from kgtool.artifacts import ArtifactStore
    from kgtool.embeddings.export import load_embeddings

    a = ArtifactStore(out).latest("embeddings", "glove")
    types, table = load_embeddings(a)
    pool = pool_values(dim, seed)
    checked = 0
    for i, t in enumerate(types):
        rule = a.manifest["rules"][t]
        rows = [int(f.split()[1]) - 1 for f in rule["from"]]
        vecs = [np.array([float(v) for v in pool[r % POOL].split(b" ")]) for r in rows]
        expected = np.mean(vecs, axis=0).astype(np.float32)
        if not np.array_equal(table[i], expected):
            raise SystemExit(f"vector of {t} differs from the generator's values")
        checked += 1
    return checked


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--file", type=Path, help="an existing GloVe file (default: generate one)")
    ap.add_argument("--words", type=int, default=2_196_017, help="lines of the generated file")
    ap.add_argument("--dim", type=int, default=300)
    ap.add_argument("--slice", type=float, default=0.1, help="fraction of the file for the pandas baseline")
    ap.add_argument("--repeat", type=int, default=2, help="bare iterations to run (the best counts)")
    ap.add_argument("--no-check", action="store_true", help="skip checking vectors against the generator")
    ap.add_argument("--json", type=Path, help="also write the results here")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--extra", default="", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child(args.child, str(args.file), args.extra)
        return 0

    WORK.mkdir(parents=True, exist_ok=True)
    path = args.file
    if path is None:
        path = WORK / ("glove_2.2M_300d.txt" if args.words == 2_196_017 and args.dim == 300
                       else f"glove_{args.words}_{args.dim}d.txt")
        if not path.exists():
            print(f"generating {path} ...", file=sys.stderr)
            subprocess.run([sys.executable, str(HERE / "glove_generate.py"), "--out", str(path),
                            "--words", str(args.words), "--dim", str(args.dim)], check=True)
    size = path.stat().st_size
    res: dict = {"file": str(path), "bytes": size, "machine": f"{platform.node()} {platform.machine()}, "
                 f"{os.cpu_count()} cores, python {platform.python_version()}", "runs": {}}
    bare = [measure("bare", path) for _ in range(args.repeat)]
    res["runs"]["bare"] = min(bare, key=lambda r: r["seconds"])
    res["runs"]["bare-txt"] = measure("bare-txt", path)
    res["runs"]["scan"] = min((measure("scan", path) for _ in range(args.repeat)), key=lambda r: r["seconds"])
    res["runs"]["scan+sha256"] = measure("scan+sha256", path)
    store = WORK / "bench_outputs"
    shutil.rmtree(store, ignore_errors=True)
    res["runs"]["export-cold"] = measure("export", path, str(store))
    warm = [measure("export", path, str(store), env={"BENCH_FORCE": "1"}) for _ in range(args.repeat)]
    res["runs"]["export-warm"] = min(warm, key=lambda r: r["wall_seconds"])
    bare_after = measure("bare", path)
    bare.append(bare_after)
    res["runs"]["bare"] = min(bare, key=lambda r: r["seconds"])
    res["bare_all_seconds"] = [round(b["seconds"], 2) for b in bare]
    res["export_warm_all_seconds"] = [round(w["wall_seconds"], 2) for w in warm]
    sl = WORK / "glove_slice.txt"
    res["slice_lines"] = write_slice(path, sl, args.slice)
    res["runs"]["pandas-slice"] = measure("pandas", sl)
    sl.unlink()
    if not args.no_check and args.file is None:
        res["vectors_checked"] = check_vectors(store, args.dim, 0)
    b = res["runs"]["bare"]["seconds"]
    bc = res["runs"]["bare"]["cpu_seconds"]
    load = os.getloadavg()
    print(f"\nfile: {path} ({size / 1e9:.2f} GB); machine: {res['machine']}; load average now "
          f"{load[0]:.1f} / {load[1]:.1f}")
    print("| run | wall s | x bare (wall) | CPU s | x bare (CPU) | peak RSS MB |")
    print("|---|---|---|---|---|---|")
    for k, r in res["runs"].items():
        sec = r["wall_seconds"] if k.startswith("export") else r["seconds"]  # export: the whole command
        print(f"| {k} | {sec:.2f} | {sec / b:.2f} | {r['cpu_seconds']:.2f} | {r['cpu_seconds'] / bc:.2f} "
              f"| {r['peak_rss_mb']:.0f} |")
    pd_full = res["runs"]["pandas-slice"]["seconds"] / args.slice
    print(f"pandas full-load estimate: {pd_full:.1f} s ({pd_full / b:.1f}x bare), "
          f"~{res['runs']['pandas-slice']['peak_rss_mb'] / args.slice / 1024:.1f} GB")
    if "vectors_checked" in res:
        print(f"vectors checked against the generator: {res['vectors_checked']}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
