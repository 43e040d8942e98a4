"""Run the race and kill scenarios of tests/_stress.py many rounds in a row (the CI test runs a few).

One round: four processes finishing one build at the same instant (distinct versions) and, for each stage, a
SIGKILL at a random moment of a --force build (the store verifies: no partial version, only stale build
folders). Every ``--every`` rounds, and in the last, also two real processes running the same stage into one
fresh store (distinct versions or one reused) and a complete build of each stage, which must remove what the
kills left. The ``train`` stage is killed at a random moment of its training (after its run folder
appeared) and resumed with ``--resume``: the run lost at most one checkpoint interval and the resumed
version counts every episode once. The ``train-race`` scenario leaves such an unfinished run, then starts two
``--resume`` of it together (every other round a ``--resume`` and a fresh ``--force``): exactly one trains it, the
other is refused naming the winner, and the store verifies. Prints one line per round and the totals; exit 1 on
any failure.

Example (the figures in BENCHMARKS.md):
    nice -n 19 python benchmarks/stress_kills.py --rounds 50 --stages build-graph --every 10
    nice -n 19 python benchmarks/stress_kills.py --rounds 50 --stages train-race --race-stage ''
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import sys
import tempfile
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

import _stress as ss


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=50)
    ap.add_argument("--stages", default="build-graph,scenes,export-glove,build-m,eval,features,pipeline,train",
                    help=f"comma-separated, of {', '.join(ss.STAGES)}, train (killed while training, then resumed), "
                         "train-race (two trainings of one unfinished run at once)")
    ap.add_argument("--race-stage", default="build-graph", help="the stage two processes run at once ('' for none)")
    ap.add_argument("--every", type=int, default=1, help="the stage race and the complete builds every N rounds")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    names = [s for s in args.stages.split(",") if s]
    with_train = "train" in names
    with_race = "train-race" in names
    stages = [ss.STAGES[s] for s in names if s not in ("train", "train-race")]
    rng = random.Random(args.seed)
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}", flush=True)
    work = Path(tempfile.mkdtemp(prefix="kgtool-stress-"))
    failures = 0
    try:
        stores = {}
        for st in stages:  # one store per stage, prepared once: v1 and the span kills are drawn in
            out = work / st.name
            stores[st.name] = (out, ss.prepare(out, st))
            print(f"prepared {st.name}: one build {stores[st.name][1]:.1f} s", flush=True)
        if with_train:
            train_span = ss.prepare_train(work / "train")
            print(f"prepared train: {ss.TRAIN_EPISODES} episodes trained in {train_span:.1f} s", flush=True)
        if with_race:
            race_span = ss.prepare_train(work / "train-race")
            print(f"prepared train-race: {ss.TRAIN_EPISODES} episodes trained in {race_span:.1f} s", flush=True)
        lost_counts: list[int] = []
        for r in range(1, args.rounds + 1):
            t0 = time.monotonic()
            notes = []
            try:
                full = r % args.every == 0 or r == args.rounds
                if args.race_stage or stages:
                    ss.race_store(work / f"race{r}", 4)
                    notes.append("race x4 ok")
                if args.race_stage and full:
                    v = ss.race_stage(work / f"stage{r}", ss.STAGES[args.race_stage], 2)
                    notes.append(f"{args.race_stage} x2 -> {len(v)} version{'s' if len(v) > 1 else ''}")
                for st in stages:
                    out, span = stores[st.name]
                    at = ss.kill_once(out, st, span, rng)
                    notes.append(f"{st.name} killed at {at:.1f} s ok")
                    if full:
                        ss.finish_after_kills(out, st)
                        notes.append(f"{st.name} rebuilt, stale folders gone")
                if with_train:
                    at, lost = ss.kill_and_resume_train(work / "train", train_span, rng)
                    if lost is None:
                        notes.append(f"train killed at {at:.1f} s, nothing unfinished")
                    else:
                        lost_counts.append(lost)
                        notes.append(f"train killed at {at:.1f} s, lost {lost} episodes, resumed ok")
                if with_race:
                    notes.append("train-race " + ss.race_train(work / "train-race", race_span, rng, r % 2 == 0))
                status = "ok"
            except Exception as exc:  # count it and go on: the totals are the result
                failures += 1
                status = f"FAILED: {type(exc).__name__}: {str(exc)[:300]}"
                traceback.print_exc()
            finally:
                shutil.rmtree(work / f"race{r}", ignore_errors=True)
                shutil.rmtree(work / f"stage{r}", ignore_errors=True)
                (work / f"race{r}.gate").unlink(missing_ok=True)
            print(f"round {r:3d} {time.monotonic() - t0:6.1f} s  {status}  ({'; '.join(notes)})", flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if with_train and lost_counts:
        print(f"train: {len(lost_counts)} kills left an unfinished run; episodes lost {min(lost_counts)}-"
              f"{max(lost_counts)} (bound {ss.TRAIN_INTERVAL + ss.TRAIN_BATCH})")
    print(f"{args.rounds - failures} of {args.rounds} rounds passed")
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
