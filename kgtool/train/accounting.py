"""What a run has cost and how sure its validation is: wall and CPU seconds (:class:`RunCost`), Wilson intervals."""

from __future__ import annotations

import math
import os
import resource
import time
from pathlib import Path
from typing import Any


def wilson_interval(rate: float, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval (95 % by default) of a success rate measured on ``n`` episodes."""
    if n <= 0:
        return 0.0, 1.0
    centre = (rate + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(rate * (1 - rate) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def collapse_warning(best: dict[str, Any] | None, val: dict[str, Any], episodes: int) -> str | None:
    """A warning when a validation's SR interval lies wholly below the best one's (a fall, not noise)."""
    if best is None or best.get("episodes") == episodes or not val.get("episodes"):
        return None
    _, hi = wilson_interval(val["sr"], val["episodes"])
    best_lo, _ = wilson_interval(best["sr"], best.get("val_episodes") or val["episodes"])
    if hi >= best_lo:
        return None
    return (f"warning: validation SR fell to {val['sr']:.1%} at {episodes:,} episodes from {best['sr']:.1%} at "
            f"{best['episodes']:,} (95 % intervals apart): the policy may be collapsing; the best checkpoint "
            f"{best['checkpoint']} is kept for evaluation; a lower --lr may help")


def children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def process_cpu_seconds(pid: int) -> float | None:
    """User + system CPU seconds of a live process (Linux /proc), None where it cannot be read."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


class RunCost:
    """The wall and CPU seconds of a run, all its sessions: those before this process (from its ``state.json``)
    and this session's, of this process and of the local backend's worker processes (:attr:`worker_pids`).

    Made when the run is opened: this process's CPU seconds count from then.
    """

    def __init__(self, prior_wall_s: float, prior_cpu_s: float):
        self.worker_pids: list[int] = []  # the local backend's worker processes
        self.session_t0: float | None = None  # time.monotonic() at the start of the session's loop
        self._prior_wall, self._prior_cpu = prior_wall_s, prior_cpu_s
        self._worker_cpu: dict[int, float] = {}  # the last figure read of each worker
        self._cpu0 = time.process_time()
        self._children0 = children_cpu()

    def so_far(self, count_cpu: bool) -> tuple[float, float | None]:
        """(wall seconds, CPU seconds) so far; CPU None unless ``count_cpu`` (the Ray backend's workers' time is
        not known here)."""
        now = time.monotonic()
        wall = self._prior_wall + (now - self.session_t0 if self.session_t0 is not None else 0.0)
        if not count_cpu:
            return wall, None
        for pid in self.worker_pids:
            c = process_cpu_seconds(pid)
            if c is not None:
                self._worker_cpu[pid] = c
        workers = self._workers()
        return wall, self._prior_cpu + time.process_time() - self._cpu0 + workers

    def split(self, validation_cpu_s: float) -> dict[str, float]:
        """Where this session's CPU went: the main process (logs, validation), validation, the workers."""
        return {"main_cpu_s": round(time.process_time() - self._cpu0, 2),
                "validation_cpu_s": round(validation_cpu_s, 2), "workers_cpu_s": round(self._workers(), 2)}

    def _workers(self) -> float:
        reaped = children_cpu() - self._children0  # workers that were joined
        return max(sum(self._worker_cpu.values()), reaped)
