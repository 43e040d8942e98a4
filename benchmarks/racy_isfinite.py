"""``torch.isfinite`` on a tensor that another process is writing in shared memory (as A3C's workers write the
shared weights and Adam moments while the main process checks them).

A writer process keeps multiplying a tensor of values in [0.5, 1.5] by 0.999 and adding 0.001 (always finite);
the reader asks ``torch.isfinite(t).all()`` as often as it can, and when that says False, counts the
non-finite elements of a copy taken at once. Prints the looks, the Falses, and what the copies held.

    python benchmarks/racy_isfinite.py --seconds 15
"""

from __future__ import annotations

import argparse
import time

import torch
import torch.multiprocessing as mp


def writer(t: torch.Tensor, stop) -> None:
    torch.set_num_threads(1)
    while not stop.is_set():
        t.mul_(0.999).add_(0.001)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=15.0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    mp.set_start_method("fork")
    t = torch.rand(2048, 1027) + 0.5
    t.share_memory_()
    stop = mp.Event()
    proc = mp.Process(target=writer, args=(t, stop))
    proc.start()
    looks = falses = in_copies = 0
    t0 = time.monotonic()
    while time.monotonic() - t0 < args.seconds:
        looks += 1
        if not bool(torch.isfinite(t).all()):
            falses += 1
            in_copies += int((~torch.isfinite(t.clone())).sum())
    stop.set()
    proc.join()
    print(f"{looks} looks, isfinite(t).all() False {falses} times; non-finite elements in the copies taken then: "
          f"{in_copies}; at the end finite: {bool(torch.isfinite(t).all())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
