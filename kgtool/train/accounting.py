"""What a run has cost and how sure its validation is: CPU seconds of its processes, Wilson intervals."""

from __future__ import annotations

import math
import os
import resource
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
