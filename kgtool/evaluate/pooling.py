"""Pooling eval results files into the page's figures (kgtool.evaluate.verdicts, kgtool.evaluate.budget_rows).

A results file is a ``results.json`` read with the ``episodes.csv`` beside it (:func:`load_results`). A model
"kind" is its variant key (kgtool.evaluate.order.variant_key). A difference a - b is paired episode by
episode: in every file holding both kinds, each episode's outcome averaged over the runs of a kind (its
training seeds) and the evaluation seeds, a minus b; the differences of every such file pooled, with a
percentile bootstrap 95 % interval over episodes.
"""

from __future__ import annotations

import csv
import gzip
import json
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Callable, Sequence

import numpy as np

from kgtool.errors import KgtoolError
from kgtool.evaluate.metrics import bootstrap_ci
from kgtool.evaluate.order import GRAPH_CONTROL, NO_PARTIAL_REWARD
from kgtool.jsonio import load_json

NAMES = {"mjolnir-o": "MJOLNIR-o", "mjolnir-r": "MJOLNIR-r", "savn": "SAVN", "scene-priors": "Scene Priors",
         "baseline": "baseline", "mjolnir-o-no-g": "no-g", "mjolnir-o-w": "w",
         "mjolnir-o" + NO_PARTIAL_REWARD: "MJOLNIR-o without partial rewards",
         "mjolnir-o" + GRAPH_CONTROL + "rewired": "MJOLNIR-o trained on a rewired graph",
         "mjolnir-o" + GRAPH_CONTROL + "empty": "MJOLNIR-o trained on an empty graph"}
TRAIN = "kgtool train --model {model} --seed S --minutes M --name {model}-sS   (two seeds or more)"


@dataclass
class Row:
    """One line of the page."""

    claim: str
    figure: str  # kgtool's figure with its interval, or "not measured: <reason>"
    paper: str
    verdict: str
    command: str


def open_text(path: Path) -> IO[str]:
    """A text file opened for reading, or a gzip-compressed one (``.gz``: how the repository's results/ keeps
    them)."""
    if path.suffix == ".gz":
        return gzip.open(path, "rt", encoding="utf-8", newline="")
    return open(path, encoding="utf-8", newline="")


def read_episode_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of an eval's ``episodes.csv`` (or ``graph_controls.csv``, either gzip-compressed) with the
    fields the page reads, typed; an unreadable file is one KgtoolError line."""
    try:
        with open_text(path) as fh:
            return [{"stop": r["stop"], "model": r["model"], "seed": int(r["seed"]), "episode_id": r["episode_id"],
                     "target": r["target"], "optimal_length": int(r["optimal_length"]),
                     "success": r["success"] == "True", "spl": float(r["spl"])} for r in csv.DictReader(fh)]
    except (OSError, UnicodeDecodeError, EOFError, KeyError, TypeError, ValueError) as exc:
        raise KgtoolError(f"{path}: cannot read the episode rows ({exc})") from None


def load_results(path: Path | str) -> dict[str, Any]:
    """A ``results.json`` (or ``results.json.gz``) with the rows of the ``episodes.csv`` (or ``.csv.gz``) beside
    it under ``"episode_rows"``, and those of a ``graph_controls.csv`` (``eval --graph-controls``) under
    ``"control_rows"``."""
    path = Path(path)
    try:
        with open_text(path) as fh:
            data = json.load(fh)
    except (OSError, UnicodeDecodeError, EOFError, json.JSONDecodeError) as exc:
        raise KgtoolError(f"{path}: cannot read eval results ({exc})") from None
    rows_path = next((p for p in (path.parent / "episodes.csv", path.parent / "episodes.csv.gz") if p.is_file()),
                     None)
    if not isinstance(data, dict) or "models" not in data or rows_path is None:
        raise KgtoolError(f"{path}: not the results.json of a kgtool eval artifact (with episodes.csv beside it)")
    data["episode_rows"] = read_episode_rows(rows_path)
    controls_path = next((p for p in (path.parent / "graph_controls.csv", path.parent / "graph_controls.csv.gz")
                          if p.is_file()), None)
    if controls_path is not None:  # eval --graph-controls: each run's episodes with a control graph
        data["control_rows"] = read_episode_rows(controls_path)
    runs_path = path.parent / "runs.json"  # tools/keep_results.py: each run's kgtool train line
    if runs_path.is_file():
        try:
            data["train_commands"] = [r["train"] for r in load_json(runs_path)["runs"]]
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as exc:
            raise KgtoolError(f"{runs_path}: cannot read the runs' train commands ({exc})") from None
    data["source"] = str(path)
    return data


def kind_of(model: dict[str, Any]) -> str:
    return model.get("variant") or model.get("model", "")


def held_out_everything(results: dict[str, Any], model: dict[str, Any]) -> bool:
    """True when ``model`` (one of ``results``' models) held out every target type its episodes have.

    The types are those the episodes have (``evaluated_targets``), not those the list was asked for: ALFRED's
    list for ssnet-18-4 has no Toaster. Files written before ``evaluated_targets`` use ``episode_targets``.
    """
    targets = set(results.get("evaluated_targets") or results.get("episode_targets") or ())
    return bool(targets) and set(model.get("evaluated_held_out") or ()) >= targets


def _labels(results: dict[str, Any], kind: str, held_out_only: bool) -> list[str]:
    out = []
    for m in results.get("models", []):
        if kind_of(m) != kind:
            continue
        if held_out_only and not held_out_everything(results, m):
            continue
        out.append(m["label"])
    return out


def _per_episode(results: dict[str, Any], labels: Sequence[str], stop: str, metric: str, thr: int
                 ) -> dict[str, float]:
    """Episode id -> the metric averaged over ``labels`` (runs) and evaluation seeds."""
    sums: dict[str, list[float]] = {}
    for r in results.get("episode_rows", []):
        if r["stop"] == stop and r["model"] in labels and r["optimal_length"] >= thr:
            sums.setdefault(r["episode_id"], []).append(float(r[metric]))
    return {e: float(np.mean(v)) for e, v in sums.items()}


def _interval(values: list[float], seed: int = 0) -> tuple[float, float, float]:
    v = np.asarray(values, dtype=np.float64)
    lo, hi = bootstrap_ci(v, n_resamples=2000, seed=seed) if v.size > 1 else (float(v.mean()), float(v.mean()))
    return float(v.mean()), lo, hi


def pooled_difference(files: Sequence[dict[str, Any]], a: str, b: str, stop: str = "sampled",
                      metric: str = "success", thr: int = 1, held_out_only: bool = False,
                      stop_b: str | None = None) -> tuple[float, float, float, int, int] | None:
    """(mean, low, high, episodes, files) of a - b over the files holding both (``stop_b``: b's stopping
    rule, for a model against itself under another rule); None where no file holds both. A file whose runs
    of a and of b were both already compared on the same episodes in an earlier file is skipped."""
    diffs: list[float] = []
    used = 0
    seen: set[tuple[tuple[tuple[str, str, str], ...], ...]] = set()
    for f in files:
        la, lb = _labels(f, a, held_out_only), _labels(f, b, held_out_only)
        if not la or not lb:
            continue
        pair = tuple(tuple(sorted(_evaluated_once(f, lab) for lab in labels)) for labels in (la, lb))
        if pair in seen:  # the same runs on the same episodes in an earlier file: count them once
            continue
        seen.add(pair)
        ea, eb = _per_episode(f, la, stop, metric, thr), _per_episode(f, lb, stop_b or stop, metric, thr)
        common = sorted(set(ea) & set(eb))
        if common:
            diffs += [ea[e] - eb[e] for e in common]
            used += 1
    if not diffs:
        return None
    return (*_interval(diffs), len(diffs), used)


def pooled_value(files: Sequence[dict[str, Any]], kind: str, stop: str = "sampled", metric: str = "success",
                 thr: int = 1, where: Callable[[dict[str, Any]], bool] = lambda f: True
                 ) -> tuple[float, float, float, int, int] | None:
    """(mean, low, high, episodes, runs) of one model's metric over the files that hold it. A run's checkpoint
    evaluated on the same episode list in several files (Table 1's MJOLNIR-o beside Table 3's variants, say)
    counts once: in the first file that holds it."""
    values: list[float] = []
    runs = 0
    seen: set[tuple[str, str, str]] = set()
    for f in files:
        labels = []
        for label in _labels(f, kind, False) if where(f) else []:
            key = _evaluated_once(f, label)
            if key not in seen:
                seen.add(key)
                labels.append(label)
        if labels:
            values += list(_per_episode(f, labels, stop, metric, thr).values())
            runs += len(labels)
    if not values:
        return None
    return (*_interval(values), len(values), runs)


def _evaluated_once(result: dict[str, Any], label: str) -> tuple[str, str, str]:
    """What makes one evaluation of a model: its run (the label where none is recorded), its checkpoint and the
    episode list."""
    model: dict[str, Any] = next((m for m in result.get("models", []) if m.get("label") == label), {})
    return (str(model.get("run") or label), str(model.get("checkpoint", "")), str(result.get("episodes", "")))


def order_verdict(low: float, high: float) -> str:
    """holds / reversed / not shown, from the interval of a - b."""
    if low > 0:
        return "holds"
    if high < 0:
        return "reversed"
    return "not shown: interval crosses 0"


def figure_verdict(low: float, high: float, paper_value: float) -> str:
    """Where the paper's value lies against kgtool's interval (both in %)."""
    if low <= paper_value <= high:
        return "matches"
    return "below the paper" if high < paper_value else "above the paper"


def pct(m: float, lo: float, hi: float, signed: bool = False) -> str:
    sign = "+" if signed else ""
    return f"{100 * m:{sign}.1f} [{100 * lo:{sign}.1f}, {100 * hi:{sign}.1f}]"


def eval_command(result: dict[str, Any]) -> str:
    """The ``kgtool eval`` line of one results file (from its recorded config)."""
    cfg = result.get("config", {})
    runs = " ".join(f"--run {r}" for r in cfg.get("runs", []))
    stops = " ".join(f"--stop {s}" for s in cfg.get("stop", ["sampled"]))
    random = " --random" if cfg.get("random") else ""
    controls = " --graph-controls" if cfg.get("graph_controls") else ""
    return (f"kgtool eval {runs}{random} --episodes {result.get('episodes', 'default')} {stops} "
            f"--seeds {cfg.get('seeds', 1)}{controls}")


def eval_command_for(files: Sequence[dict[str, Any]], kinds: Sequence[str]) -> str:
    for f in files:
        if all(any(kind_of(m) == k for m in f.get("models", [])) for k in kinds):
            return eval_command(f)
    return ""


def missing(files: Sequence[dict[str, Any]], kinds: Sequence[str], what: str = "") -> str:
    absent = [k for k in kinds if not any(kind_of(m) == k for f in files for m in f.get("models", []))]
    if absent:
        return f"not measured: no results file with {', '.join(absent)}{what}"
    return f"not measured: no results file holds {' and '.join(kinds)} together{what}"


def order_row(files, a, b, paper_text, stop="sampled", held_out_only=False, claim=None, how="") -> Row:
    d = pooled_difference(files, a, b, stop, held_out_only=held_out_only)
    claim = claim or f"{NAMES.get(a, a)} > {NAMES.get(b, b)} (SR L>=1, {stop})"
    template = f"{TRAIN.format(model=a)}; same for {b}; then kgtool eval --run ... {how}".strip()
    if d is None:
        what = " on held-out targets (runs that held them out, episodes made with --targets)" if held_out_only else ""
        return Row(claim, missing(files, (a, b), what), paper_text, "not measured", template)
    m, lo, hi, n, used = d
    return Row(claim, f"{pct(m, lo, hi, True)} pp ({n} episodes, {used} file(s))", paper_text,
               order_verdict(lo, hi), eval_command_for(files, (a, b)) or template)
