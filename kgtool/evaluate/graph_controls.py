"""What the graph buys: each run with a graph evaluated again with its graph replaced (``kgtool eval
--graph-controls``).

Two controls, on the same episodes, evaluation seeds and random streams as the run itself (common random
numbers, so the differences are paired episode by episode):

* **rewired**: a degree-preserving rewiring of the run's adjacency (kgtool.graph.controls, seeded):
  every node keeps its out- and in-degree and self-loop, the edges between nodes are shuffled. It asks whether
  *which* types are linked matters, beyond how many links each has;
* **empty**: no edge at all. It asks whether the policy uses its graph at all.

The model is rebuilt from its checkpoint's own inputs with the replacement adjacency, and every weight it
learnt is kept; only the state entries computed from the adjacency (the normalised ``Â`` and what is derived
from it, a trained ``Â`` included) take the replacement's values (:func:`with_graph`). A model that ignores
its adjacency gives exactly the same episodes under both controls.

These controls measure how much a trained policy *relies* on its graph. Whether a graph *helps* is a
training-time question: train on a rewired or an empty graph and compare (docs/eval.md).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Sequence

import numpy as np

from kgtool.evaluate.blocks import Block
from kgtool.evaluate.metrics import episodes_ended_otherwise, paired_difference
from kgtool.evaluate.models import EvalModel
from kgtool.graph.controls import CONTROLS, control_adjacency


def graph_input_of(model_name: str) -> str | None:
    """The model input that carries the model's graph (the registry's ``graph_input``), or None."""
    from kgtool.agents.registry import model_spec  # lazy: torch

    return model_spec(model_name).graph_input or None


def with_graph(data: dict[str, Any], replacements: dict[str, np.ndarray]):
    """The checkpoint ``data``'s model with its trained weights and the adjacency inputs ``replacements``.

    The state entries that depend on the adjacency are found by building the model twice from the same
    random seed, with its own and with the replacement inputs: the entries that differ are the adjacency's,
    and they take the replacement's values; every other entry is the checkpoint's."""
    import torch  # lazy: torch

    from kgtool.agents.registry import make_model  # lazy: torch

    inputs = dict(data["model_inputs"])
    with torch.random.fork_rng():
        torch.manual_seed(0)
        own = make_model(data["model_name"], **inputs).state_dict()
        torch.manual_seed(0)
        model = make_model(data["model_name"], **{**inputs, **replacements})
    fresh = model.state_dict()
    graph_keys = [k for k in fresh if not torch.equal(fresh[k], own[k])]
    state = dict(data["model_state"])
    state.update({k: fresh[k] for k in graph_keys})
    model.load_state_dict(state)
    return model.eval()


def control_models(models: Sequence[EvalModel], seed: int) -> list[tuple[EvalModel, str, EvalModel]]:
    """``(model, control, controlled model)`` for every run with a graph and each of :data:`CONTROLS`; the
    controlled model's label is ``"<label> [control]"``."""
    from kgtool.train.checkpoints import load_checkpoint  # lazy: torch

    out = []
    for m in models:
        key = graph_input_of(m.model_name) if m.run is not None and m.checkpoint is not None else None
        if key is None or m.checkpoint is None:  # (no checkpoint: no key either)
            continue
        data = load_checkpoint(m.checkpoint)
        graph = data["model_inputs"].get(key)
        if graph is None:  # a checkpoint without the graph its model reads: nothing to replace
            continue
        for control in CONTROLS:
            replacement = {key: control_adjacency(np.asarray(graph), control, seed)}
            controlled = replace(m, label=f"{m.label} [{control}]", model=with_graph(data, replacement))
            out.append((m, control, controlled))
    return out


def graph_control_rows(results: Sequence[Any], controlled: Sequence[tuple[EvalModel, str, EvalModel]],
                       n_resamples: int, seed: int) -> dict[str, dict[str, Any]]:
    """``results.json``'s ``graph_controls``: per run, SR and SPL (L>=1, %) with its own graph and each
    control, ``own_minus_<control>`` as ``[pp, lo, hi]`` (paired bootstrap 95 %) and the runs changed."""
    by_label: dict[str, list[Any]] = {}
    for r in results:
        by_label.setdefault(r.model, []).append(r)

    def rates(rows: Sequence[Any]) -> dict[str, float]:
        reach = [r for r in rows if r.optimal_length >= 1]
        return {"SR L>=1": 100 * float(np.mean([r.success for r in reach])) if reach else float("nan"),
                "SPL L>=1": 100 * float(np.mean([r.spl for r in reach])) if reach else float("nan")}

    out: dict[str, dict[str, Any]] = {}
    for m, control, c in controlled:
        own = by_label.get(m.label, [])
        entry = out.setdefault(m.label, {"own": rates(own), "episodes_changed": {}})
        other = by_label.get(c.label, [])
        d = paired_difference(own, other, "success", 1, n_resamples=n_resamples, seed=seed)
        entry[control] = rates(other)
        entry[f"own_minus_{control}"] = [100 * d.value, 100 * d.ci_low, 100 * d.ci_high]
        entry["episodes_changed"][control] = episodes_ended_otherwise(own, other)
        entry["runs_compared"] = len(own)
    return out


def graph_control_blocks(rows: dict[str, dict[str, Any]], stop: str, seed: int) -> list[Block]:
    """The report's section "What the graph buys"."""
    if not rows:
        return []

    def diff(v: list[float]) -> str:
        return f"{v[0]:+.1f} [{v[1]:+.1f}, {v[2]:+.1f}]"

    cells = []
    for label, e in rows.items():
        n = e["runs_compared"]
        cells.append([label, f"{e['own']['SR L>=1']:.1f} / {e['own']['SPL L>=1']:.1f}",
                      f"{e['rewired']['SR L>=1']:.1f} / {e['rewired']['SPL L>=1']:.1f}",
                      f"{e['empty']['SR L>=1']:.1f} / {e['empty']['SPL L>=1']:.1f}",
                      diff(e["own_minus_rewired"]), diff(e["own_minus_empty"]),
                      f"{e['episodes_changed']['rewired']} / {e['episodes_changed']['empty']} of {n}"])
    return [
        ("h2", f"What the graph buys (stop: {stop})"),
        ("table", ["Run", "own graph SR / SPL", "rewired SR / SPL", "empty SR / SPL", "own − rewired (SR)",
                   "own − empty (SR)", "episodes changed (rewired / empty)"], cells),
        ("p", "Each run evaluated again on the same episodes, seeds and random streams with its graph replaced "
              f"by a degree-preserving rewiring (seed {seed}: every node keeps its in- and out-degree) and by an "
              "empty graph; its trained weights are kept. SR and SPL at L>=1, %; differences in percentage "
              "points with paired bootstrap 95 % intervals. A policy that ignores its graph changes no "
              "episode. This measures how much the trained policy relies on its graph, not whether training "
              "with it helped (train on another graph for that: docs/eval.md)."),
    ]
