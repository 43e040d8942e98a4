"""Is a model's graph alive? The fraction of active (> 0) values of each graph stage's output.

A graph stage whose values are all <= 0 after its ReLU passes nothing on and gets no gradient again: the
policy then runs without its graph while looking as if it had one. :func:`record_graph_activity` counts, over
every forward pass inside its block, how many values of each stage are > 0::

    with record_graph_activity(model) as tally:
        ...  # validation episodes
    tally.fractions()  # {"gcn1": 0.52, "gcn2": 0.31, "gcn3": 0.20, "context": 0.0}

A module takes part by having an ``activity`` attribute (None when not recording) and calling
``activity.add(stage, values)`` on each stage's output (:class:`kgtool.agents.mjolnir.MjolnirO` does).
"""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING, Any, Iterator

if TYPE_CHECKING:  # torch only for the annotations: the trainer's main module imports this without it
    import torch

GRAPH_STAGES = ("gcn1", "gcn2", "gcn3", "context")
"""MJOLNIR's graph stages in order: the three GCN layers over the detected set, and the context stage."""
DEAD_FRACTION = 0.01
"""A stage with fewer active values than this (over the validation states) is reported as dead."""


class ActivityTally:
    """Active (> 0) and total value counts per stage, summed over the forward passes recorded."""

    def __init__(self) -> None:
        self.active: dict[str, int] = {}
        self.total: dict[str, int] = {}

    def add(self, stage: str, values: torch.Tensor, repeats: torch.Tensor | None = None) -> None:
        """Count the values of one forward pass's output of ``stage`` (rows first); ``repeats``: how many
        states each row stands for (a model that computes each distinct state once), else one each."""
        if repeats is None:
            active, total = int((values.detach() > 0).sum()), values.numel()
        else:
            per_row = (values.detach() > 0).flatten(1).sum(dim=1)
            active = int((per_row * repeats).sum())
            total = int(repeats.sum()) * (values.numel() // max(1, values.shape[0]))
        self.active[stage] = self.active.get(stage, 0) + active
        self.total[stage] = self.total.get(stage, 0) + total

    def fractions(self) -> dict[str, float]:
        """Active fraction per stage seen, in :data:`GRAPH_STAGES` order (others after, sorted)."""
        order = [s for s in GRAPH_STAGES if s in self.total] + sorted(set(self.total) - set(GRAPH_STAGES))
        return {s: self.active[s] / self.total[s] if self.total[s] else 0.0 for s in order}


def has_graph_stages(model: torch.nn.Module) -> bool:
    """Whether any submodule of ``model`` reports graph-stage activity."""
    return any(hasattr(m, "activity") for m in model.modules())


@contextlib.contextmanager
def record_graph_activity(model: torch.nn.Module) -> Iterator[ActivityTally]:
    """Count graph-stage activity of every forward pass of ``model`` inside the block (an empty tally for a
    model without graph stages); every state counts, repeated ones as often as they come."""
    tally = ActivityTally()
    nets: list[Any] = [m for m in model.modules() if hasattr(m, "activity")]  # the graph stages
    for m in nets:
        m.activity = tally
    try:
        yield tally
    finally:
        for m in nets:
            m.activity = None


def smallest_stage(fractions: dict[str, float]) -> tuple[str, float] | None:
    """The least active stage and its fraction (None when there are none)."""
    if not fractions:
        return None
    stage = min(fractions, key=lambda s: fractions[s])
    return stage, fractions[stage]


def dead_stage_warning(fractions: dict[str, float], episodes: int, unit: str = "relu") -> str | None:
    """A one-line warning when a stage is dead (< :data:`DEAD_FRACTION` active), else None; ``unit``: the
    stages' unit (a leaky stage below 0 still passes its leak and a gradient)."""
    low = smallest_stage(fractions)
    if low is None or low[1] >= DEAD_FRACTION:
        return None
    stage, frac = low
    what = ("only its leak passes on (its values times 0.01)" if unit == "leaky" else
            "it passes nothing on and gets no gradient, so the policy runs without its graph from here")
    return (f"warning: graph stage {stage} is dead at {episodes:,} episodes ({frac:.1%} of its values active on "
            f"the validation states): {what} (docs/train.md, \"is the graph alive\")")
