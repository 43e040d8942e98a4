"""Benchmark: `kgtool scenes scrape` through the simulator double, against `scenes export --format savn`.

Both write the same SAVN files for the same floorplans (the scrape also builds the scene artifact and, with
state metadata, SAVN's raw per-state metadata). The export is the baseline measured in the same run: the
ratio is what the controller protocol (one TeleportFull and one metadata event per state) costs. With a real
AI2-THOR the per-state time is Unity's rendering instead, which this machine cannot measure.

    nice -n 19 python benchmarks/scrape_double.py [--floorplans 1,401] [--state-metadata]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--floorplans", default="1,401")
    ap.add_argument("--state-metadata", action="store_true")
    args = ap.parse_args()
    from kgtool.artifacts import ArtifactStore
    from kgtool.scenes.savn import export_savn
    from kgtool.scenes.store import ensure_builtin_scenes, load_scene_set
    from kgtool.thor.controller import DoubleSource
    from kgtool.thor.scrape import ScrapeConfig, scrape_scenes

    plans = tuple(int(x) for x in args.floorplans.split(","))
    with tempfile.TemporaryDirectory() as tmp:
        store = ArtifactStore(Path(tmp) / "outputs")
        ensure_builtin_scenes(store, floorplans=plans)
        ss = load_scene_set(store, "builtin-subset")
        for fp in plans:
            ss.world(fp)  # loaded once for both
        t0, c0 = time.perf_counter(), time.process_time()
        export_savn(store, ss, floorplans=plans)
        t_exp, c_exp = time.perf_counter() - t0, time.process_time() - c0
        cfg = ScrapeConfig(floorplans=plans, fov=90.0, state_metadata=args.state_metadata)
        t0, c0 = time.perf_counter(), time.process_time()
        res = scrape_scenes(store, cfg, DoubleSource(ss))
        t_scr, c_scr = time.perf_counter() - t0, time.process_time() - c0
    states = sum(c["states"] for c in res.counts.values())
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
          f"load average {os.getloadavg()[0]:.1f}")
    print(f"floorplans {args.floorplans}: {states} states; state metadata {'on' if args.state_metadata else 'off'}")
    print(f"export --format savn: {t_exp:.2f} s wall, {c_exp:.2f} s CPU")
    print(f"scrape (double, + scene artifact): {t_scr:.2f} s wall, {c_scr:.2f} s CPU, "
          f"{states / max(c_scr, 1e-9):.0f} states per CPU-second; "
          f"CPU ratio {c_scr / max(c_exp, 1e-9):.1f}x the export")


if __name__ == "__main__":
    main()
