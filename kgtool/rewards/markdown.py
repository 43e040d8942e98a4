"""M as markdown shaped like the paper's tables (the ``M.md`` of an ``m/<room>/vN`` artifact)."""

from __future__ import annotations

from typing import Sequence

from kgtool.rewards.config import MConfig
from kgtool.rewards.counting import Counts
from kgtool.rewards.matrix import PartialRewardMatrix
from kgtool.vocab import format_ranges


def cell_text(v: float) -> str:
    if v == 0:
        return "-"
    if v < 0.005:
        return "<0.01"
    return f"{v:.2f}"


def matrix_markdown(m: PartialRewardMatrix, cfg: MConfig, source_label: str, counts: Counts,
                    warns: Sequence[str] = ()) -> str:
    """M as a markdown table shaped like the paper's: largest entry of each row in bold, "-" for zero."""
    unit = ("target instances with an instance of the parent type within the radius" if cfg.count == "targets"
            else "target-parent instance pairs within the radius")
    plans = cfg.floorplans or ()
    lines = [
        f"# Partial reward matrix M: {m.room}",
        "",
        f"Pr(target | parent) from {source_label}, {len(plans)} floorplans ({format_ranges(plans)}), radius "
        f"{cfg.radius:g} m, {'3-D centre' if cfg.distance == '3d' else 'floor-plane (x-z)'} distance, counting "
        f"{unit}; each row normalised over the parents. Largest entry of each row in bold; \"-\" = never within "
        f"the radius.",
        "",
        "| Target \\ Parent | " + " | ".join(m.parents) + " |",
        "|---|" + "---|" * len(m.parents),
    ]
    for t, row in zip(m.targets, m.values):
        top = row.max() if row.any() else None
        cells = [f"**{cell_text(v)}**" if top is not None and v >= top - 1e-12 else cell_text(v) for v in row]
        lines.append(f"| {t} | " + " | ".join(cells) + " |")
    notes = []
    for t in m.zero_rows:
        i = m.targets.index(t)
        n = int(counts.target_instances[i])
        if n == 0:
            notes.append(f"**{t}**: all-zero row, no positioned instance in these floorplans.")
        else:
            notes.append(f"**{t}**: all-zero row, never within {cfg.radius:g} m of a parent "
                         f"({n} instance{'s' if n != 1 else ''} in these floorplans).")
    for j, p in enumerate(m.parents):
        if counts.parent_instances[j] == 0:
            notes.append(f"parent **{p}** has no positioned instance in these floorplans (its column is empty).")
    notes += list(warns)
    if notes:
        lines += ["", "Notes:", ""] + [f"- {n}" for n in notes]
    lines += ["", "Raw counts (row total, instances of the target, instances near no parent):", "",
              "| Target | counted | instances | near no parent |", "|---|---|---|---|"]
    for i, t in enumerate(m.targets):
        lines.append(f"| {t} | {int(counts.total[i].sum())} | {int(counts.target_instances[i])} | "
                     f"{int(counts.lonely_targets[i])} |")
    return "\n".join(lines) + "\n"
