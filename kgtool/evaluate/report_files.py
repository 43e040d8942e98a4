"""The machine-readable files of an eval artifact, beside its report: episodes.csv (and graph_controls.csv),
trajectories.json, results.json and savn_results.json (kgtool.evaluate.report writes them all)."""

from __future__ import annotations

import csv
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any, Sequence

from kgtool.evaluate import paper
from kgtool.evaluate.metrics import aggregate_to_json
from kgtool.evaluate.models import holdout_of
from kgtool.evaluate.order import variant_key
from kgtool.evaluate.savn_format import savn_summary
from kgtool.jsonio import jsonable


def budget_of(model: Any) -> dict[str, Any]:
    """A trained model's budget as its run recorded it: ``{"budget_episodes": N or None, "budget_minutes": M or
    None}``; nothing for Random (no run) or a run without a config."""
    cfg = model.config if isinstance(model.config, dict) else None
    if model.run is None or cfg is None:
        return {}
    return {"budget_episodes": cfg.get("episodes"), "budget_minutes": cfg.get("minutes")}


def write_episode_rows(path: Path, stops: Sequence[str], traces: dict[str, list[Any]]) -> None:
    """One row per (stopping rule, model, seed, episode) of ``traces``, written to ``path``."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        fields = ["stop", "model", "seed", "episode_id", "room", "floorplan", "target", "optimal_length", "success",
                  "length", "spl", "reward", "ended_by", "parents_seen"]
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for stop in stops:
            for t in traces[stop]:
                w.writerow({"stop": stop, **t.result.row()})


def write_trajectories(folder: Path, traces: Sequence[Any], stop: str, seed: int, scene_set) -> dict[int, Any]:
    """``trajectories.json``: the visited state keys of every episode of ``stop`` and ``seed``; returns the
    worlds it opened (by floorplan)."""
    traj: dict[str, dict[str, list[str]]] = {}
    worlds: dict[int, Any] = {}
    for t in traces:
        if t.result.seed != seed:
            continue
        w_ = worlds.setdefault(t.result.floorplan, scene_set.world(t.result.floorplan))
        traj.setdefault(t.result.model, {})[t.result.episode_id] = [w_.states[s] for s in t.states]
    (folder / "trajectories.json").write_text(json.dumps({"stop": stop, "seed": seed, "states": traj}),
                                              encoding="utf-8")
    return worlds


def results_json(cfg, *, models: Sequence[Any], episodes: Sequence[Any], episode_targets: Sequence[str] | None,
                 episodes_artifact, scene_set, sections: dict[str, Any], graph_controls: dict[str, Any] | None,
                 aggs: dict[str, dict[str, Any]], fails: dict[str, Any], figures: dict[str, str]) -> dict[str, Any]:
    """``results.json``'s content: configuration, models, artifacts used, and every table's rows (``sections``:
    table1, table3, paired, versus_random, table3_order, convergence), aggregates, failures and figures."""
    evaluated = sorted({e.target for e in episodes})
    return {
        "config": {**asdict(cfg), "stop": list(cfg.stop), "runs": list(cfg.runs)},
        "episodes": episodes_artifact.ref,
        "episode_targets": list(episode_targets) if episode_targets is not None else None,
        "evaluated_targets": evaluated,
        "scenes": scene_set.artifact.ref,
        "models": [{"label": m.label, "model": m.model_name, "run": m.run.ref if m.run else None,
                    "checkpoint": str(m.checkpoint) if m.checkpoint else None, "episodes_trained": m.episodes_trained,
                    **budget_of(m),
                    "variant": variant_key(m.model_name, m.config if isinstance(m.config, dict) else None),
                    "holdout_targets": list(holdout_of(m)),
                    "evaluated_held_out": [t for t in evaluated if t in holdout_of(m)]}
                   for m in models],
        "table1": sections["table1"],
        "table3": sections["table3"],
        "paired": sections["paired"],
        "versus_random": sections["versus_random"],
        **({"graph_controls": graph_controls} if graph_controls is not None else {}),
        "table3_order": sections["table3_order"],
        "convergence": sections["convergence"],
        "results": {stop: aggregate_to_json(a) for stop, a in aggs.items()},
        "failures": fails,
        "figures": figures,
        "paper_source": paper.PAPER_SOURCE,
    }


def write_json_results(folder: Path, results: dict[str, Any], stops: Sequence[str], traces: dict[str, list[Any]],
                       aggs: dict[str, dict[str, Any]]) -> None:
    """results.json, and savn_results.json: the released SAVN / MJOLNIR evaluation's layout, one object per
    stopping rule and model."""
    (folder / "results.json").write_text(json.dumps(jsonable(results), indent=1) + "\n", encoding="utf-8")
    savn = {stop: {label: savn_summary([t.result for t in traces[stop] if t.result.model == label],
                                       seconds=sum(t.seconds for t in traces[stop] if t.result.model == label))
                   for label in aggs[stop]} for stop in stops}
    (folder / "savn_results.json").write_text(json.dumps(jsonable(savn), indent=1) + "\n", encoding="utf-8")
