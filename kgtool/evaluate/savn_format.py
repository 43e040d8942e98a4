"""Results in the layout of SAVN / MJOLNIR's released evaluation (``full_eval.py`` / ``final_result_*.txt``).

Their evaluation prints, per checkpoint, the checkpoint file name, the split, and one JSON object of means
over the episodes::

    "KGVN3_newr_rest/KGVN3_..._5000000_....dat""test_val"{
        "GreaterThan/1/spl": 0.211, "GreaterThan/1/success": 0.653,
        "GreaterThan/5/spl": 0.2088, "GreaterThan/5/success": 0.5,
        "done_count": 0.997, "ep_length": 20.579, "spl": 0.211, "success": 0.653,
        "total_reward": 3.669, "total_time": 0.2519}

:func:`savn_summary` writes kgtool's per-episode results in that layout (so scripts written for the released
code read ours), :func:`read_savn_results` reads such a file (several concatenated JSON values).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from kgtool.errors import KgtoolError
from kgtool.evaluate.metrics import END_DONE, END_DONE_EARLY, EpisodeResult
from kgtool.jsonio import read_text

SAVN_KEYS = ("GreaterThan/1/spl", "GreaterThan/1/success", "GreaterThan/5/spl", "GreaterThan/5/success",
             "done_count", "ep_length", "spl", "success", "total_reward", "total_time")


def savn_summary(results: Sequence[EpisodeResult], seconds: float | None = None) -> dict[str, float]:
    """Means over the episodes (and seeds) of one model, keyed as SAVN / MJOLNIR's evaluation does.

    ``done_count`` is the fraction of episodes the agent ended with Done (successful or not);
    ``total_time`` the mean wall-clock seconds per episode when ``seconds`` (for all of them) is given.
    """
    rows = [r for r in results if r.optimal_length >= 1]
    if not rows:
        raise KgtoolError("no episodes to summarise")
    out: dict[str, float] = {}
    for t in (1, 5):
        sub = [r for r in rows if r.optimal_length >= t]
        out[f"GreaterThan/{t}/spl"] = float(np.mean([r.spl for r in sub])) if sub else float("nan")
        out[f"GreaterThan/{t}/success"] = float(np.mean([r.success for r in sub])) if sub else float("nan")
    out["done_count"] = float(np.mean([r.ended_by in (END_DONE, END_DONE_EARLY) for r in rows]))
    out["ep_length"] = float(np.mean([r.length for r in rows]))
    out["spl"] = float(np.mean([r.spl for r in rows]))
    out["success"] = float(np.mean([r.success for r in rows]))
    out["total_reward"] = float(np.mean([r.reward for r in rows]))
    out["total_time"] = float(seconds / len(rows)) if seconds is not None else float("nan")
    return out


def read_savn_results(path: Path | str) -> list[tuple[str, str, dict[str, Any]]]:
    """(checkpoint, split, metrics) triples of a released ``final_result_*.txt`` (concatenated JSON values)."""
    path = Path(path)
    text = read_text(path, "results file")
    decoder = json.JSONDecoder()
    values: list[Any] = []
    i = 0
    while True:
        while i < len(text) and text[i].isspace():
            i += 1
        if i >= len(text):
            break
        try:
            value, i = decoder.raw_decode(text, i)
        except json.JSONDecodeError as exc:
            line = text.count("\n", 0, i) + 1
            raise KgtoolError(f"{path}: not SAVN evaluation output (line {line}: {exc.msg})") from None
        values.append(value)
    out = []
    for k in range(0, len(values) - 2, 3):
        name, split, metrics = values[k], values[k + 1], values[k + 2]
        if not (isinstance(name, str) and isinstance(split, str) and isinstance(metrics, dict)):
            raise KgtoolError(f"{path}: record {k // 3 + 1} is not (checkpoint, split, {{metrics}})")
        out.append((name, split, metrics))
    if not out or len(values) % 3:
        raise KgtoolError(f"{path}: expected (checkpoint, split, {{metrics}}) triples, found {len(values)} values")
    return out
