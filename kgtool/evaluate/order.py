"""Table 3's order judged on one episode list: each claim of the paper about its ablations, with the paired
difference of the two models over the same episodes and its bootstrap 95 % interval."""

from __future__ import annotations

from typing import Any, Sequence

from kgtool.evaluate.blocks import Block, fmt
from kgtool.evaluate.metrics import Metric, paired_difference

NO_PARTIAL_REWARD = ":no-pr"  # a variant key: the model trained without partial rewards
GRAPH_CONTROL = ":graph-"  # a variant key's suffix: the model trained on a control graph (":graph-rewired")

CLAIMS: tuple[tuple[str, str, bool], ...] = (
    ("mjolnir-o", "mjolnir-o-w", False),  # MJOLNIR-o >= w (64.7 vs 65.3: the paper's own difference is small)
    ("mjolnir-o-w", "mjolnir-o-no-g", True),  # w > no-g
    ("mjolnir-o", "mjolnir-o" + NO_PARTIAL_REWARD, True),  # partial rewards help
    ("mjolnir-o", "mjolnir-o" + GRAPH_CONTROL + "rewired", True),  # which types are linked matters (issue 35)
    ("mjolnir-o", "mjolnir-o" + GRAPH_CONTROL + "empty", True),  # the graph helps at all
)
"""(a, b, strict): the paper's Table 3 (and section 5's partial-reward ablation) says a >= b, or a > b; the last
two are kgtool's: MJOLNIR-o trained on its graph against the same model trained on a control graph."""

NAMES = {"mjolnir-o": "MJOLNIR-o", "mjolnir-o-w": "MJOLNIR-o w", "mjolnir-o-no-g": "MJOLNIR-o no-g",
         "mjolnir-o" + NO_PARTIAL_REWARD: "MJOLNIR-o without partial rewards",
         "mjolnir-o" + GRAPH_CONTROL + "rewired": "MJOLNIR-o trained on a rewired graph",
         "mjolnir-o" + GRAPH_CONTROL + "empty": "MJOLNIR-o trained on an empty graph"}


def graph_source(config: dict[str, Any] | None) -> str | None:
    """The name of the graph a run trained on (``outputs/graph/NAME/vN`` or ``NAME``), None for the default."""
    ref = str((config or {}).get("graph") or "default").rstrip("/")
    parts = ref.split("/")
    name = parts[-2] if len(parts) >= 2 and parts[-1].startswith("v") and parts[-1][1:].isdigit() else parts[-1]
    return None if name == "default" else name


def variant_key(model_name: str, config: dict[str, Any] | None) -> str:
    """``mjolnir-o``; for a run trained with ``partial_reward`` false, ``mjolnir-o:no-pr``; on a control graph
    (``train --graph-control``), ``mjolnir-o:graph-rewired`` or ``mjolnir-o:graph-empty``; on a graph other
    than the default one, ``mjolnir-o@NAME`` (the suffixes in that order where several apply)."""
    config = config or {}
    key = model_name if bool(config.get("partial_reward", True)) else model_name + NO_PARTIAL_REWARD
    control = config.get("graph_control")
    key = key + GRAPH_CONTROL + str(control) if control else key
    source = graph_source(config)
    return f"{key}@{source}" if source else key


def verdict(d: Metric, strict: bool) -> str:
    """Whether the paired interval of a - b supports the claim a > b (strict) or a >= b."""
    if d.value != d.value:  # nan: no episode of this length
        return "no episodes"
    if d.ci_low > 0:
        return "holds"
    if d.ci_high < 0:
        return "reversed"
    return "tie: holds (>=)" if not strict else "not shown: the interval contains 0"


def order_blocks(models: Sequence[Any], results: Sequence[Any], stop: str, n_resamples: int, seed: int
                 ) -> tuple[list[Block], list[dict[str, Any]]]:
    """The claims whose two models were both evaluated; ``models``: EvalModel-like (label, model_name,
    config), ``results``: EpisodeResult of every model under one stopping rule."""
    label_of: dict[str, str] = {}
    for m in models:
        label_of.setdefault(variant_key(m.model_name, m.config), m.label)
    by_label: dict[str, list[Any]] = {}
    for r in results:
        by_label.setdefault(r.model, []).append(r)
    rows, out = [], []
    for a, b, strict in CLAIMS:
        if a not in label_of or b not in label_of:
            continue
        la, lb = label_of[a], label_of[b]
        entry: dict[str, Any] = {"claim": f"{a} {'>' if strict else '>='} {b}", "a": la, "b": lb}
        cells = [f"{NAMES[a]} {'>' if strict else '≥'} {NAMES[b]}", f"{la} − {lb}"]
        for thr in (1, 5):
            for metric in ("success", "spl"):
                d = paired_difference(by_label.get(la, []), by_label.get(lb, []), metric, thr,
                                      n_resamples=n_resamples, seed=seed)
                name = f"{'SR' if metric == 'success' else 'SPL'} L>={thr}"
                entry[name] = {**d.to_dict(), "verdict": verdict(d, strict)}
                cells.append(fmt(d))
        cells.append(entry["SR L>=1"]["verdict"])
        rows.append(cells)
        out.append(entry)
    if not rows:
        return [], out
    return [("h2", f"Table 3's order, paired (stop: {stop})"),
            ("table", ["Paper's claim", "Runs", "ΔSR L>=1", "ΔSPL L>=1", "ΔSR L>=5", "ΔSPL L>=5", "SR L>=1"], rows),
            ("p", "Each difference is a − b in percentage points over the same episodes, with its paired "
                  "bootstrap 95 % interval. A claim a > b holds when the interval lies above 0; a ≥ b also "
                  "when it contains 0; it is reversed when the interval lies below 0.")], out
