"""The page's rows at fixed episode budgets: Table 3 with its graph controls, what the graph buys, the graph
sources, and partial rewards budget by budget.

A results file belongs to budget N when every trained run in it recorded ``episodes`` N and no ``minutes``
(results.json's ``budget_episodes`` and ``budget_minutes``, kgtool.evaluate.report_files.budget_of). Files from
before those fields, runs on a wall-clock budget and files mixing budgets give the page's other rows
(kgtool.evaluate.verdicts), as they always did.

Two kinds of graph control meet here. Trained on a control graph (``train --graph-control rewired|empty``, the
variants ``mjolnir-o:graph-rewired`` and ``mjolnir-o:graph-empty``) asks whether training with the graph
helps; evaluated with a control graph (``eval --graph-controls``: the rows of ``graph_controls.csv``, here the
kinds ``"mjolnir-o [empty]"`` and ``"mjolnir-o [rewired]"``) asks whether the trained policy relies on it.
"""

from __future__ import annotations

from typing import Any, Sequence

from kgtool.evaluate import paper
from kgtool.evaluate.order import GRAPH_CONTROL, NO_PARTIAL_REWARD
from kgtool.evaluate.pooling import NAMES, Row, eval_command_for, figure_verdict, kind_of, order_row, pct, pooled_value
from kgtool.graph.controls import CONTROLS

MO = "mjolnir-o"
ZS = "mjolnir-zs"
TRAINED_AGAINST = ("mjolnir-o-no-g", "mjolnir-o-w", MO + NO_PARTIAL_REWARD, MO + GRAPH_CONTROL + "rewired",
                   MO + GRAPH_CONTROL + "empty")
"""What MJOLNIR-o is set against at a budget, in the page's order: Table 3's rows, then the control graphs."""
BEYOND = "— (beyond the paper)"


def episode_budget(result: dict[str, Any]) -> int | None:
    """The one episode budget every trained run of ``result`` recorded, or None (see the module's note)."""
    trained = [m for m in result.get("models", []) if m.get("run")]
    budgets = {(m.get("budget_episodes"), m.get("budget_minutes")) for m in trained}
    if len(budgets) != 1:
        return None
    ((episodes, minutes),) = budgets
    return int(episodes) if episodes and minutes is None else None


def with_controls(result: dict[str, Any]) -> dict[str, Any]:
    """``result`` with each run evaluated on a control graph as one more model, of kind ``"<kind> [control]"``
    and label ``"<label> [control]"`` (the rows eval wrote to ``graph_controls.csv``)."""
    rows = result.get("control_rows") or []
    labels = {r["model"] for r in rows}
    extra = [{**m, "label": f"{m['label']} [{c}]", "variant": f"{kind_of(m)} [{c}]"}
             for m in result.get("models", []) for c in CONTROLS if f"{m['label']} [{c}]" in labels]
    if not extra:
        return result
    return {**result, "models": list(result["models"]) + extra,
            "episode_rows": list(result.get("episode_rows", [])) + list(rows)}


def _kinds(files: Sequence[dict[str, Any]]) -> list[str]:
    return list(dict.fromkeys(kind_of(m) for f in files for m in f.get("models", [])))


def _sr_row(files: Sequence[dict[str, Any]], kind: str, claim: str) -> Row:
    p = paper.TABLE1[MO][0]
    m, lo, hi, n, runs = pooled_value(files, kind) or (0.0, 0.0, 0.0, 0, 0)
    return Row(claim, f"{pct(m, lo, hi)} ({n} episodes, {runs} run(s))", f"{p}",
               figure_verdict(100 * lo, 100 * hi, p), eval_command_for(files, (kind,)))


def rows_at(budget: int, files: Sequence[dict[str, Any]]) -> list[Row]:
    """The rows of one budget from its files: MJOLNIR-o's SR, its order against each of
    :data:`TRAINED_AGAINST` present, mjolnir-zs against MJOLNIR-o and what mjolnir-zs's graph buys at test
    time, then what MJOLNIR-o's graph buys at test time and the same for each other graph source (variants
    ``mjolnir-o@NAME``)."""
    at = f"{budget:,} episodes"
    files = [with_controls(f) for f in files]
    kinds = _kinds(files)
    rows: list[Row] = []
    if MO in kinds:
        rows.append(_sr_row(files, MO, f"{at}: MJOLNIR-o SR L>=1"))
    t3 = {k: paper.TABLE3[("sampled", k)][0][0] for k in ("mjolnir-o", "mjolnir-o-no-g", "mjolnir-o-w")}
    for b in TRAINED_AGAINST:
        if b in kinds:
            text = f"{t3[MO]} vs {t3[b]} ({t3[MO] - t3[b]:+.1f} pp)" if b in t3 else (
                "claimed (section 5); no figure typed in" if b.endswith(NO_PARTIAL_REWARD) else BEYOND)
            rows.append(order_row(files, MO, b, text, claim=f"{at}: MJOLNIR-o > {NAMES[b]} (SR L>=1)"))
    if ZS in kinds and MO in kinds:
        rows.append(order_row(files, ZS, MO, BEYOND, claim=f"{at}: mjolnir-zs > MJOLNIR-o (SR L>=1)"))
    for control in CONTROLS if ZS in kinds else ():
        if f"{ZS} [{control}]" in kinds:
            rows.append(order_row(files, ZS, f"{ZS} [{control}]", BEYOND,
                                  claim=f"{at}: mjolnir-zs relies on its graph: own − {control} graph at test time "
                                        "(SR L>=1)"))
    for kind in [k for k in kinds if k == MO or (k.startswith(MO + "@") and " [" not in k)]:
        source = "its graph" if kind == MO else f"graph {kind.split('@', 1)[1]}"
        if kind != MO:
            rows.append(_sr_row(files, kind, f"{at}: MJOLNIR-o on {source}, SR L>=1"))
            empty = MO + GRAPH_CONTROL + "empty"
            if empty in kinds:
                rows.append(order_row(files, kind, empty, BEYOND,
                                      claim=f"{at}: MJOLNIR-o on {source} > trained on an empty graph (SR L>=1)"))
        for control in CONTROLS:
            if f"{kind} [{control}]" in kinds:
                rows.append(order_row(files, kind, f"{kind} [{control}]", BEYOND,
                                      claim=f"{at}: MJOLNIR-o relies on {source}: own − {control} graph at test "
                                            "time (SR L>=1)"))
    return rows


def budget_rows(files: Sequence[dict[str, Any]]) -> list[Row]:
    """The rows of every episode budget among ``files`` (each file's :func:`episode_budget`), smallest first;
    files without one are skipped."""
    by_budget: dict[int, list[dict[str, Any]]] = {}
    for f in files:
        b = episode_budget(f)
        if b is not None:
            by_budget.setdefault(b, []).append(f)
    return [r for b in sorted(by_budget) for r in rows_at(b, by_budget[b])]
