"""The page of verdicts (``docs/reproduction.md``): one row per claim of the paper, judged on eval results.

Input: the ``results.json`` of one or more ``kgtool eval`` artifacts, each with the ``episodes.csv`` beside
it (:func:`load_results` puts its rows under ``"episode_rows"``). A claim that one model beats another is
judged on paired differences: in every results file holding both models, each episode's outcome averaged
over the runs of a model (its training seeds) and the evaluation seeds, a minus b; the differences of every
such file pooled, with a percentile bootstrap 95 % interval over episodes. Verdict: ``holds`` (interval above
0), ``reversed`` (below 0), ``not shown: interval crosses 0``. A figure set against the paper's (Table 2)
reads ``matches`` when the paper's value lies inside the interval, else ``below the paper`` or ``above the
paper``. A row whose models are in no results file given is ``not measured`` with the reason. The convergence
row reads the files' ``convergence`` entries (kgtool.evaluate.convergence): each model's runs (once each)
pooled into a gap with its Newcombe interval, Scene Priors' gap minus MJOLNIR-o's by MOVER.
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
from kgtool.evaluate import paper
from kgtool.evaluate.convergence import difference_interval, pooled_gap
from kgtool.evaluate.metrics import bootstrap_ci
from kgtool.evaluate.order import NO_PARTIAL_REWARD

NAMES = {"mjolnir-o": "MJOLNIR-o", "mjolnir-r": "MJOLNIR-r", "savn": "SAVN", "scene-priors": "Scene Priors",
         "baseline": "baseline", "mjolnir-o-no-g": "no-g", "mjolnir-o-w": "w",
         "mjolnir-o" + NO_PARTIAL_REWARD: "MJOLNIR-o without partial rewards"}
METRICS = (("SR", "success", 1), ("SPL", "spl", 1), ("SR", "success", 5), ("SPL", "spl", 5))
TRAIN = "kgtool train --model {model} --seed S --minutes M --name {model}-sS   (two seeds or more)"


@dataclass
class Row:
    """One line of the page."""

    claim: str
    figure: str  # kgtool's figure with its interval, or "not measured: <reason>"
    paper: str
    verdict: str
    command: str


def _open_text(path: Path) -> IO[str]:
    """A text file opened for reading, or a gzip-compressed one (``.gz``: how the repository's results/ keeps
    them)."""
    if path.suffix == ".gz":
        return gzip.open(path, "rt", encoding="utf-8", newline="")
    return open(path, encoding="utf-8", newline="")


def load_results(path: Path | str) -> dict[str, Any]:
    """A ``results.json`` (or ``results.json.gz``) with the rows of the ``episodes.csv`` (or ``.csv.gz``) beside
    it under ``"episode_rows"``."""
    path = Path(path)
    try:
        with _open_text(path) as fh:
            data = json.load(fh)
    except (OSError, UnicodeDecodeError, EOFError, json.JSONDecodeError) as exc:
        raise KgtoolError(f"{path}: cannot read eval results ({exc})") from None
    rows_path = next((p for p in (path.parent / "episodes.csv", path.parent / "episodes.csv.gz") if p.is_file()),
                     None)
    if not isinstance(data, dict) or "models" not in data or rows_path is None:
        raise KgtoolError(f"{path}: not the results.json of a kgtool eval artifact (with episodes.csv beside it)")
    try:
        with _open_text(rows_path) as fh:
            data["episode_rows"] = [{"stop": r["stop"], "model": r["model"], "seed": int(r["seed"]),
                                     "episode_id": r["episode_id"], "target": r["target"],
                                     "optimal_length": int(r["optimal_length"]), "success": r["success"] == "True",
                                     "spl": float(r["spl"])} for r in csv.DictReader(fh)]
    except (OSError, UnicodeDecodeError, EOFError, KeyError, TypeError, ValueError) as exc:
        raise KgtoolError(f"{rows_path}: cannot read the episode rows ({exc})") from None
    runs_path = path.parent / "runs.json"  # benchmarks/keep_results.py: each run's kgtool train line
    if runs_path.is_file():
        try:
            data["train_commands"] = [r["train"] for r in json.loads(runs_path.read_text())["runs"]]
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as exc:
            raise KgtoolError(f"{runs_path}: cannot read the runs' train commands ({exc})") from None
    data["source"] = str(path)
    return data


def _kind(model: dict[str, Any]) -> str:
    return model.get("variant") or model.get("model", "")


def _labels(results: dict[str, Any], kind: str, held_out_only: bool) -> list[str]:
    out = []
    for m in results.get("models", []):
        if _kind(m) != kind:
            continue
        if held_out_only and not (results.get("episode_targets") and m.get("evaluated_held_out")
                                  and set(m["evaluated_held_out"]) >= set(results["episode_targets"])):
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
    rule, for a model against itself under another rule); None where no file holds both."""
    diffs: list[float] = []
    used = 0
    for f in files:
        la, lb = _labels(f, a, held_out_only), _labels(f, b, held_out_only)
        if not la or not lb:
            continue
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
    model = next((m for m in result.get("models", []) if m.get("label") == label), {})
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


def _pct(m: float, lo: float, hi: float, signed: bool = False) -> str:
    sign = "+" if signed else ""
    return f"{100 * m:{sign}.1f} [{100 * lo:{sign}.1f}, {100 * hi:{sign}.1f}]"


def eval_command(result: dict[str, Any]) -> str:
    """The ``kgtool eval`` line of one results file (from its recorded config)."""
    cfg = result.get("config", {})
    runs = " ".join(f"--run {r}" for r in cfg.get("runs", []))
    stops = " ".join(f"--stop {s}" for s in cfg.get("stop", ["sampled"]))
    random = " --random" if cfg.get("random") else ""
    return (f"kgtool eval {runs}{random} --episodes {result.get('episodes', 'default')} {stops} "
            f"--seeds {cfg.get('seeds', 1)}")


def _eval_command(files: Sequence[dict[str, Any]], kinds: Sequence[str]) -> str:
    for f in files:
        if all(any(_kind(m) == k for m in f.get("models", [])) for k in kinds):
            return eval_command(f)
    return ""


def _missing(files: Sequence[dict[str, Any]], kinds: Sequence[str], what: str = "") -> str:
    absent = [k for k in kinds if not any(_kind(m) == k for f in files for m in f.get("models", []))]
    if absent:
        return f"not measured: no results file with {', '.join(absent)}{what}"
    return f"not measured: no results file holds {' and '.join(kinds)} together{what}"


def _order_row(files, a, b, paper_text, stop="sampled", held_out_only=False, claim=None, how="") -> Row:
    d = pooled_difference(files, a, b, stop, held_out_only=held_out_only)
    claim = claim or f"{NAMES.get(a, a)} > {NAMES.get(b, b)} (SR L>=1, {stop})"
    template = f"{TRAIN.format(model=a)}; same for {b}; then kgtool eval --run ... {how}".strip()
    if d is None:
        what = " on held-out targets (runs that held them out, episodes made with --targets)" if held_out_only else ""
        return Row(claim, _missing(files, (a, b), what), paper_text, "not measured", template)
    m, lo, hi, n, used = d
    return Row(claim, f"{_pct(m, lo, hi, True)} pp ({n} episodes, {used} file(s))", paper_text,
               order_verdict(lo, hi), _eval_command(files, (a, b)) or template)


def _paper_diff(a: str, b: str) -> str:
    pa, pb = paper.TABLE1.get(a), paper.TABLE1.get(b)
    if pa is None or pb is None:
        return "—"
    return f"{pa[0]} vs {pb[0]} ({pa[0] - pb[0]:+.1f} pp)"


def on_alfred(result: dict[str, Any]) -> bool:
    """True for a results file evaluated on ALFRED's layouts (its own rows; the others never pool it)."""
    return str(result.get("scenes", "")).startswith("scenes/alfred")


def build_rows(files: Sequence[dict[str, Any]]) -> list[Row]:
    """Every row of the page, in order: Table 1's order, Table 2's figures, Table 3's order, convergence,
    sampled+env, held-out targets, ALFRED (the rows before ALFRED's are built from the other files)."""
    alfred = [f for f in files if on_alfred(f)]
    rows = build_builtin_rows([f for f in files if not on_alfred(f)])
    o, no_g = (paper.TABLE3[("sampled", k)][0][0] for k in ("mjolnir-o", "mjolnir-o-no-g"))
    rows.append(_alfred_row(alfred, o))
    rows.append(_order_row(alfred, "mjolnir-o", "mjolnir-o-no-g", f"{o} vs {no_g} (on AI2-THOR)",
                           claim="ALFRED's layouts: MJOLNIR-o > no-g (SR L>=1, sampled)",
                           how="(--scenes alfred)"))
    return rows


def on_target_subset(result: dict[str, Any]) -> bool:
    """True for a results file whose episodes were drawn for some targets only (``kgtool episodes --targets``):
    it fills the held-out-target rows, never the paper's, whose episodes cover every target."""
    return bool(result.get("episode_targets"))


def build_builtin_rows(files: Sequence[dict[str, Any]]) -> list[Row]:
    """The rows of the paper's claims on one scene set (every row but ALFRED's); the held-out-target rows from
    the files ``on_target_subset``, the others from the rest."""
    subset = [f for f in files if on_target_subset(f)]
    files = [f for f in files if not on_target_subset(f)]
    rows: list[Row] = []
    order = ("mjolnir-o", "mjolnir-r", "savn", "scene-priors", "baseline")
    for a, b in zip(order, order[1:]):
        rows.append(_order_row(files, a, b, _paper_diff(a, b)))
    for kind in order:
        p = paper.TABLE1.get(kind)
        for (name, metric, thr), pv in zip(METRICS, p or (None,) * 4):
            claim = f"{NAMES[kind]} {name} L>={thr} (Tables 1-2)"
            v = pooled_value(files, kind, metric=metric, thr=thr)
            if v is None:
                present = any(_kind(m) == kind for f in files for m in f.get("models", []))
                reason = f"not measured: no episode of optimal length >= {thr}" if present else _missing(files, (kind,))
                rows.append(Row(claim, reason, f"{pv}" if pv is not None else "—",
                                "not measured", TRAIN.format(model=kind) + "; kgtool eval --run ..."))
                continue
            m, lo, hi, n, runs = v
            rows.append(Row(claim, f"{_pct(m, lo, hi)} ({n} episodes, {runs} run(s))", f"{pv}",
                            figure_verdict(100 * lo, 100 * hi, pv) if pv is not None else "—",
                            _eval_command(files, (kind,))))
    t3 = {"mjolnir-o-no-g": paper.TABLE3[("sampled", "mjolnir-o-no-g")][0][0],
          "mjolnir-o-w": paper.TABLE3[("sampled", "mjolnir-o-w")][0][0]}
    o = paper.TABLE3[("sampled", "mjolnir-o")][0][0]
    for b in ("mjolnir-o-no-g", "mjolnir-o-w", "mjolnir-o" + NO_PARTIAL_REWARD):
        text = f"{o} vs {t3[b]} ({o - t3[b]:+.1f} pp)" if b in t3 else "claimed (section 5); no figure typed in"
        rows.append(_order_row(files, "mjolnir-o", b, text, how="(--no-partial-reward for the last)"))
    rows.append(convergence_row(files))
    env_paper = paper.TABLE3[("sampled+env", "mjolnir-o")][0][0]
    rows.append(_stop_row(files, env_paper, o))
    rows.append(_order_row(files, "mjolnir-o", "savn",
                           f"{env_paper} vs {paper.TABLE3[('sampled+env', 'savn')][0][0]}", stop="sampled+env",
                           how="--stop sampled+env"))
    for b in ("mjolnir-o-no-g", "mjolnir-o-w"):
        rows.append(_order_row(subset, "mjolnir-o", b, "— (beyond the paper)", held_out_only=True,
                               claim=f"held-out targets: MJOLNIR-o > {NAMES[b]} (SR L>=1)",
                               how="(runs trained with --holdout-targets; kgtool episodes --targets)"))
    return rows


def convergence_runs(files: Sequence[dict[str, Any]], kind: str) -> list[dict[str, Any]]:
    """The runs of ``kind`` in the files' ``convergence`` entries (kgtool.evaluate.convergence), each run once
    (a run evaluated in several files: its latest validation)."""
    by_run: dict[str, dict[str, Any]] = {}
    for f in files:
        entry = (f.get("convergence") or {}).get(kind)
        for r in (entry or {}).get("runs", []) if isinstance(entry, dict) else []:
            key = str(r.get("run") or r.get("label"))
            if key not in by_run or r["episode"] > by_run[key]["episode"]:
                by_run[key] = r
    return list(by_run.values())


def convergence_row(files: Sequence[dict[str, Any]]) -> Row:
    """The convergence claim: Scene Priors' gap (SR on training minus validation floorplans) above
    MJOLNIR-o's, judged on the interval of the difference of the two gaps (MOVER of their Newcombe intervals)."""
    claim = "convergence: training and validation SR rise together (MJOLNIR); Scene Priors overfits"
    paper_text = "Scene Priors about 90 % train vs 35 % test; MJOLNIR's gap small"
    kinds = ("mjolnir-o", "scene-priors")
    command = ("kgtool train --model {m} --train-sr-episodes 250 --seed S --minutes M --name {m}-sS, for "
               "mjolnir-o and scene-priors; then kgtool eval --run ... --run ...")
    runs = {k: convergence_runs(files, k) for k in kinds}
    missing = [k for k in kinds if not runs[k]]
    if missing:
        return Row(claim, f"not measured: no results file has SR on training floorplans for {' or '.join(missing)} "
                          "(runs trained with --train-sr-episodes N)", paper_text, "not measured", command)
    gaps = {k: pooled_gap(runs[k]) for k in kinds}
    o, sp = ((g["gap"], *g["gap_ci95"]) for g in (gaps["mjolnir-o"], gaps["scene-priors"]))
    m, lo, hi = difference_interval(sp, o)
    figure = (f"gap (training − validation floorplans SR): MJOLNIR-o {_pct(*o, True)} pp ({len(runs['mjolnir-o'])} "
              f"run(s)), Scene Priors {_pct(*sp, True)} pp ({len(runs['scene-priors'])} run(s)); Scene Priors − "
              f"MJOLNIR-o {_pct(m, lo, hi, True)} pp")
    return Row(claim, figure, paper_text, order_verdict(lo, hi), _eval_command(files, kinds) or command)


def _stop_row(files, env_paper: float, sampled_paper: float) -> Row:
    claim = "sampled+env raises MJOLNIR-o's SR over sampled (L>=1)"
    d = pooled_difference(files, "mjolnir-o", "mjolnir-o", "sampled+env", stop_b="sampled")
    paper_text = f"{env_paper} vs {sampled_paper} ({env_paper - sampled_paper:+.1f} pp)"
    if d is None:
        return Row(claim, "not measured: no results file evaluates mjolnir-o under both sampled and sampled+env",
                   paper_text, "not measured", "kgtool eval --run mjolnir-o --stop sampled --stop sampled+env")
    m, lo, hi, n, used = d
    return Row(claim, f"{_pct(m, lo, hi, True)} pp ({n} episodes, {used} file(s))", paper_text,
               order_verdict(lo, hi), _eval_command(files, ("mjolnir-o",)))


def _alfred_row(files, paper_value: float) -> Row:
    """MJOLNIR-o's SR on ALFRED's layouts from ``files``, the results files evaluated there (``on_alfred``)."""
    claim = "MJOLNIR-o on real iTHOR layouts (ALFRED test floorplans), SR L>=1"
    v = pooled_value(files, "mjolnir-o")
    if v is None:
        return Row(claim, "not measured: no results file evaluates mjolnir-o on scenes/alfred", f"{paper_value}",
                   "not measured", "kgtool scenes import --from alfred; kgtool train --scenes alfred ...; "
                                   "kgtool eval --episodes alfred --run ...")
    m, lo, hi, n, runs = v
    return Row(claim, f"{_pct(m, lo, hi)} ({n} episodes, {runs} run(s))", f"{paper_value}",
               figure_verdict(100 * lo, 100 * hi, paper_value),
               _eval_command(files, ("mjolnir-o",)))


def render_page(rows: Sequence[Row], sources: Sequence[str], notes: Sequence[str] = (),
                files: Sequence[dict[str, Any]] = (), command: str | None = None) -> str:
    """``docs/reproduction.md`` from the rows (``notes``: paragraphs written under the heading, as given). With
    the results ``files`` the rows built, a row's command is a reference [n] to a section under the table that
    gives file n's eval line and the train line of each run in it (where its runs.json records them).
    ``command``: the whole command line that wrote the page, named in it so that the page can be rebuilt as it
    is; None names the script and the ``sources``."""
    refs = {}
    for i, f in enumerate(files, 1):
        refs.setdefault(eval_command(f), i)
    generated = (f"Generated by `{command}`" if command else
                 "Generated by `python benchmarks/reproduction_page.py` from the eval results "
                 + (", ".join(f"`{s}`" for s in sources) or "(none)"))
    lines = ["# Reproducing MJOLNIR's claims", "", *[line for note in notes for line in (note, "")],
             generated + "; do not edit by hand.",
             "Orders are paired differences in percentage points (pooled over the runs and results files given) "
             "with bootstrap 95 % intervals over episodes; the paper's figures were measured on AI2-THOR, not "
             "on kgtool's scenes.", "",
             "| Claim | kgtool | Paper | Verdict | Command |", "|---|---|---|---|---|"]
    for r in rows:
        command = f"[{refs[r.command]}](#commands)" if r.command in refs else f"`{r.command}`" if r.command else ""
        cells = [r.claim, r.figure, r.paper, r.verdict, command]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    if files:
        lines += ["", "## Commands", ""]
        for i, (f, source) in enumerate(zip(files, sources), 1):
            train = f.get("train_commands") or ["# the runs' train lines are not recorded beside this file"]
            lines += [f"[{i}] `{source}`:", "", "```bash", *train, eval_command(f), "```", ""]
    return "\n".join(lines).rstrip("\n") + "\n"
