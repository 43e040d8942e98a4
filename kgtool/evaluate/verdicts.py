"""The page of verdicts (``docs/reproduction.md``): one row per claim of the paper, judged on eval results.

Input: the ``results.json`` of one or more ``kgtool eval`` artifacts, each with the ``episodes.csv`` beside
it (kgtool.evaluate.pooling.load_results). A claim that one model beats another is judged on paired
differences pooled over the files holding both (kgtool.evaluate.pooling). Verdict: ``holds`` (interval above
0), ``reversed`` (below 0), ``not shown: interval crosses 0``. A figure set against the paper's (Table 2)
reads ``matches`` when the paper's value lies inside the interval, else ``below the paper`` or ``above the
paper``. A row whose models are in no results file given is ``not measured`` with the reason. The convergence
row reads the files' ``convergence`` entries (kgtool.evaluate.convergence): each model's runs (once each)
pooled into a gap with its Newcombe interval, Scene Priors' gap minus MJOLNIR-o's by MOVER. Files whose runs
trained for a fixed number of episodes give the rows of kgtool.evaluate.budget_rows instead.
"""

from __future__ import annotations

from typing import Any, Sequence

from kgtool.evaluate import paper
from kgtool.evaluate.budget_rows import budget_rows, episode_budget
from kgtool.evaluate.convergence import difference_interval, pooled_gap
from kgtool.evaluate.order import NO_PARTIAL_REWARD
from kgtool.evaluate.pooling import (
    NAMES,
    TRAIN,
    Row,
    eval_command,
    eval_command_for,
    figure_verdict,
    kind_of,
    missing,
    order_row,
    order_verdict,
    pct,
    pooled_difference,
    pooled_value,
)
from kgtool.evaluate.zeroshot_rows import zeroshot_rows

METRICS = (("SR", "success", 1), ("SPL", "spl", 1), ("SR", "success", 5), ("SPL", "spl", 5))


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
    sampled+env, held-out targets, ALFRED (the rows before ALFRED's are built from the other files), then the
    rows at fixed episode budgets (from the files whose runs all trained for one number of episodes), then the
    zero-shot rows (from those of them whose episodes are for some targets only: kgtool.evaluate.zeroshot_rows)."""
    fixed = [f for f in files if episode_budget(f) is not None and not on_target_subset(f)]
    zero_shot = [f for f in files if episode_budget(f) is not None and on_target_subset(f)]
    files = [f for f in files if episode_budget(f) is None]
    alfred = [f for f in files if on_alfred(f)]
    rows = build_builtin_rows([f for f in files if not on_alfred(f)])
    o, no_g = (paper.TABLE3[("sampled", k)][0][0] for k in ("mjolnir-o", "mjolnir-o-no-g"))
    rows.append(_alfred_row(alfred, o))
    rows.append(order_row(alfred, "mjolnir-o", "mjolnir-o-no-g", f"{o} vs {no_g} (on AI2-THOR)",
                           claim="ALFRED's layouts: MJOLNIR-o > no-g (SR L>=1, sampled)",
                           how="(--scenes alfred)"))
    return rows + budget_rows(fixed) + zeroshot_rows(zero_shot)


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
        rows.append(order_row(files, a, b, _paper_diff(a, b)))
    for kind in order:
        p = paper.TABLE1.get(kind)
        for (name, metric, thr), pv in zip(METRICS, p or (None,) * 4):
            claim = f"{NAMES[kind]} {name} L>={thr} (Tables 1-2)"
            v = pooled_value(files, kind, metric=metric, thr=thr)
            if v is None:
                present = any(kind_of(m) == kind for f in files for m in f.get("models", []))
                reason = f"not measured: no episode of optimal length >= {thr}" if present else missing(files, (kind,))
                rows.append(Row(claim, reason, f"{pv}" if pv is not None else "—",
                                "not measured", TRAIN.format(model=kind) + "; kgtool eval --run ..."))
                continue
            m, lo, hi, n, runs = v
            rows.append(Row(claim, f"{pct(m, lo, hi)} ({n} episodes, {runs} run(s))", f"{pv}",
                            figure_verdict(100 * lo, 100 * hi, pv) if pv is not None else "—",
                            eval_command_for(files, (kind,))))
    t3 = {"mjolnir-o-no-g": paper.TABLE3[("sampled", "mjolnir-o-no-g")][0][0],
          "mjolnir-o-w": paper.TABLE3[("sampled", "mjolnir-o-w")][0][0]}
    o = paper.TABLE3[("sampled", "mjolnir-o")][0][0]
    for b in ("mjolnir-o-no-g", "mjolnir-o-w", "mjolnir-o" + NO_PARTIAL_REWARD):
        text = f"{o} vs {t3[b]} ({o - t3[b]:+.1f} pp)" if b in t3 else "claimed (section 5); no figure typed in"
        rows.append(order_row(files, "mjolnir-o", b, text, how="(--no-partial-reward for the last)"))
    rows.append(convergence_row(files))
    env_paper = paper.TABLE3[("sampled+env", "mjolnir-o")][0][0]
    rows.append(_stop_row(files, env_paper, o))
    rows.append(order_row(files, "mjolnir-o", "savn",
                           f"{env_paper} vs {paper.TABLE3[('sampled+env', 'savn')][0][0]}", stop="sampled+env",
                           how="--stop sampled+env"))
    for b in ("mjolnir-o-no-g", "mjolnir-o-w"):
        rows.append(order_row(subset, "mjolnir-o", b, "— (beyond the paper)", held_out_only=True,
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
    o: tuple[float, float, float]  # (gap, low, high)
    sp: tuple[float, float, float]
    o, sp = ((g["gap"], *g["gap_ci95"]) for g in (gaps["mjolnir-o"], gaps["scene-priors"]))
    m, lo, hi = difference_interval(sp, o)
    figure = (f"gap (training − validation floorplans SR): MJOLNIR-o {pct(*o, True)} pp ({len(runs['mjolnir-o'])} "
              f"run(s)), Scene Priors {pct(*sp, True)} pp ({len(runs['scene-priors'])} run(s)); Scene Priors − "
              f"MJOLNIR-o {pct(m, lo, hi, True)} pp")
    return Row(claim, figure, paper_text, order_verdict(lo, hi), eval_command_for(files, kinds) or command)


def _stop_row(files, env_paper: float, sampled_paper: float) -> Row:
    claim = "sampled+env raises MJOLNIR-o's SR over sampled (L>=1)"
    d = pooled_difference(files, "mjolnir-o", "mjolnir-o", "sampled+env", stop_b="sampled")
    paper_text = f"{env_paper} vs {sampled_paper} ({env_paper - sampled_paper:+.1f} pp)"
    if d is None:
        return Row(claim, "not measured: no results file evaluates mjolnir-o under both sampled and sampled+env",
                   paper_text, "not measured", "kgtool eval --run mjolnir-o --stop sampled --stop sampled+env")
    m, lo, hi, n, used = d
    return Row(claim, f"{pct(m, lo, hi, True)} pp ({n} episodes, {used} file(s))", paper_text,
               order_verdict(lo, hi), eval_command_for(files, ("mjolnir-o",)))


def _alfred_row(files, paper_value: float) -> Row:
    """MJOLNIR-o's SR on ALFRED's layouts from ``files``, the results files evaluated there (``on_alfred``)."""
    claim = "MJOLNIR-o on real iTHOR layouts (ALFRED test floorplans), SR L>=1"
    v = pooled_value(files, "mjolnir-o")
    if v is None:
        return Row(claim, "not measured: no results file evaluates mjolnir-o on scenes/alfred", f"{paper_value}",
                   "not measured", "kgtool scenes import --from alfred; kgtool train --scenes alfred ...; "
                                   "kgtool eval --episodes alfred --run ...")
    m, lo, hi, n, runs = v
    return Row(claim, f"{pct(m, lo, hi)} ({n} episodes, {runs} run(s))", f"{paper_value}",
               figure_verdict(100 * lo, 100 * hi, paper_value),
               eval_command_for(files, ("mjolnir-o",)))


def render_page(rows: Sequence[Row], sources: Sequence[str], notes: Sequence[str] = (),
                files: Sequence[dict[str, Any]] = (), command: str | None = None) -> str:
    """``docs/reproduction.md`` from the rows (``notes``: paragraphs written under the heading, as given). With
    the results ``files`` the rows built, a row's command is a reference [n] to a section under the table that
    gives file n's eval line and the train line of each run in it (where its runs.json records them).
    ``command``: the whole command line that wrote the page, named in it so that the page can be rebuilt as it
    is; None names the script and the ``sources``."""
    refs: dict[str, int] = {}
    for i, f in enumerate(files, 1):
        refs.setdefault(eval_command(f), i)
    generated = (f"Generated by `{command}`" if command else
                 "Generated by `python tools/reproduction_page.py` from the eval results "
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
