"""The page's zero-shot rows: mjolnir-zs on target types it never trained on, split by split.

A results file belongs here when its episodes were drawn for some targets only (``kgtool episodes --targets``)
and its runs trained for one number of episodes. In it, a run whose ``--holdout-targets`` cover every target of
the episodes is *held out* (its kind gets :data:`HELD`); the other runs trained on those targets, and are what
the held-out run is set against: the same model trained on them, MJOLNIR-o trained on them, Random. The split
is named by the episodes' targets (``ssnet-18-4``, ``ssnet-14-8``, or the types themselves).
"""

from __future__ import annotations

from typing import Any, Sequence

from kgtool.evaluate.budget_rows import BEYOND, with_controls
from kgtool.evaluate.order import GRAPH_CONTROL
from kgtool.evaluate.pooling import Row, eval_command_for, held_out_everything, kind_of, order_row, pct, pooled_value
from kgtool.graph.controls import CONTROLS
from kgtool.vocab import TARGET_SPLITS

ZS = "mjolnir-zs"
MO = "mjolnir-o"
HELD = " held out"
"""Appended to the kind of a run evaluated on targets it held out."""


def split_name(targets: Sequence[str]) -> str:
    """The named split whose held-out types are ``targets``, else the types joined by "/"."""
    for name, types in TARGET_SPLITS.items():
        if set(types) == set(targets):
            return name
    return "/".join(sorted(targets))


def split_of(result: dict[str, Any]) -> str:
    """The split a results file measures: :func:`split_name` of its episodes' targets, and the scene set when
    it is not the built-in one (``ssnet-18-4 on scenes alfred``), so that two scene sets never pool."""
    split = split_name(result["episode_targets"])
    parts = str(result.get("scenes", "")).split("/")
    scenes = parts[1] if len(parts) > 1 and parts[0] == "scenes" else ""
    return split if scenes in ("", "builtin") else f"{split} on scenes {scenes}"


def held_out_kinds(result: dict[str, Any]) -> dict[str, Any]:
    """``result`` with the kind of every run that held out all the episodes' targets suffixed by :data:`HELD`."""
    models = [{**m, "variant": kind_of(m) + HELD} if held_out_everything(result, m) else m
              for m in result.get("models", [])]
    return {**result, "models": models}


def _value_row(files: Sequence[dict[str, Any]], kind: str, claim: str) -> Row:
    v = pooled_value(files, kind)
    if v is None:
        return Row(claim, "not measured", BEYOND, "not measured", "")
    m, lo, hi, n, runs = v
    return Row(claim, f"{pct(m, lo, hi)} ({n} episodes, {runs} run(s))", BEYOND, "measured",
               eval_command_for(files, (kind,)))


def _share_row(files: Sequence[dict[str, Any]], split: str) -> Row | None:
    """Held-out SR as a share of the same model's SR trained on those targets, on the same episodes."""
    held, trained = pooled_value(files, ZS + HELD), pooled_value(files, ZS)
    if held is None or trained is None or trained[0] == 0:
        return None
    return Row(f"zero-shot, {split}: mjolnir-zs held out, share of its SR trained on those targets",
               f"{100 * held[0]:.1f} / {100 * trained[0]:.1f} = {100 * held[0] / trained[0]:.0f} %", BEYOND,
               "measured", eval_command_for(files, (ZS + HELD, ZS)))


def rows_of_split(split: str, files: Sequence[dict[str, Any]]) -> list[Row]:
    """The rows of one split: held-out SR, against Random, its share of the trained-on-targets SR, against
    MJOLNIR-o trained on the targets, what its graph buys at test time, and against training on an empty graph."""
    files = [with_controls(held_out_kinds(f)) for f in files]
    kinds = {kind_of(m) for f in files for m in f.get("models", [])}
    at = f"zero-shot, {split}"
    rows = [_value_row(files, ZS + HELD, f"{at} held out: mjolnir-zs SR L>=1")]
    if "random" in kinds:
        rows.append(order_row(files, ZS + HELD, "random", BEYOND,
                              claim=f"{at}: mjolnir-zs held out > Random (SR L>=1)"))
    share = _share_row(files, split)
    if share is not None:
        rows.append(share)
    if MO in kinds:
        rows.append(order_row(files, ZS + HELD, MO, BEYOND,
                              claim=f"{at}: mjolnir-zs held out > MJOLNIR-o trained on those targets (SR L>=1)"))
    for control in CONTROLS:
        if f"{ZS}{HELD} [{control}]" in kinds:
            rows.append(order_row(files, ZS + HELD, f"{ZS}{HELD} [{control}]", BEYOND,
                                  claim=f"{at}: mjolnir-zs held out relies on its graph: own − {control} graph at "
                                        "test time (SR L>=1)"))
    empty = ZS + GRAPH_CONTROL + "empty" + HELD
    if empty in kinds:
        rows.append(order_row(files, ZS + HELD, empty, BEYOND,
                              claim=f"{at}: mjolnir-zs held out > trained on an empty graph (SR L>=1)"))
    return rows


def zeroshot_rows(files: Sequence[dict[str, Any]]) -> list[Row]:
    """The rows of every split among ``files`` (episodes for some targets, at a fixed episode budget) that
    holds a held-out mjolnir-zs run, in the order the splits first appear."""
    by_split: dict[str, list[dict[str, Any]]] = {}
    for f in files:
        if any(kind_of(m) == ZS + HELD for m in held_out_kinds(f)["models"]):
            by_split.setdefault(split_of(f), []).append(f)
    return [r for split, fs in by_split.items() for r in rows_of_split(split, fs)]
