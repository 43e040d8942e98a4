"""Compare a partial reward matrix with a reference: MJOLNIR's ``c2p_prob.json``, a CSV, or the paper's tables.

Per target: the L1 distance between the two rows, whether the most likely parent agrees, and the table of
differences. Reference rows are restricted to the matrix's parents and rescaled to sum to 1 before
comparing (MJOLNIR's ``c2p_prob_v1.json`` rows sum to about 0.5 and list parents outside the paper's
lists); the raw row sum and the share of the reference row outside the matrix's parents are reported.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from kgtool.errors import KgtoolError
from kgtool.rewards.matrix import PartialRewardMatrix, read_c2p_json, read_matrix_csv

# The partial reward matrices printed in the paper (Qiu, Pal, Christensen, CoRL 2020, supplementary
# Appendix B, Table "Partial reward matrices for each of the 4 room-type in AI2-THOR"); None = "-" (never
# within 1 m). Published figures, typed here for `--reference paper`.
PAPER_M: dict[str, tuple[tuple[str, ...], dict[str, tuple[float | None, ...]]]] = {
    "kitchen": (
        ("Fridge", "StoveBurner", "Microwave", "TableTop", "Sink", "CounterTop", "Shelf"),
        {
            "Toaster": (0.15, 0.29, 0.15, 0.04, 0.15, 0.23, None),
            "Spatula": (0.03, 0.31, 0.22, 0.02, 0.19, 0.22, 0.02),
            "Bread": (None, 0.16, 0.13, 0.16, 0.20, 0.36, None),
            "Mug": (None, 0.19, 0.17, 0.11, 0.30, 0.23, None),
            "CoffeeMachine": (0.08, 0.10, 0.10, 0.06, 0.38, 0.28, None),
            "Apple": (0.12, 0.12, 0.12, 0.12, 0.25, 0.23, 0.02),
        },
    ),
    "living_room": (
        ("Drawer", "Shelf", "TableTop", "Sofa", "FloorLamp"),
        {
            "Painting": (0.86, 0.14, None, None, None),
            "Laptop": (0.27, 0.14, 0.36, 0.23, None),
            "Television": (0.40, 0.2, 0.35, None, 0.05),
            "RemoteControl": (0.25, 0.05, 0.25, 0.4, 0.05),
            "Vase": (0.21, 0.47, 0.26, None, 0.05),
            "ArmChair": (0.09, None, 0.27, 0.18, 0.45),
        },
    ),
    "bedroom": (
        ("Shelf", "Dresser", "NightStand", "Drawer", "Desk", "Bed"),
        {
            "Blinds": (1.0, None, None, None, None, None),
            "DeskLamp": (0.16, 0.2, 0.12, 0.24, 0.28, None),
            "Pillow": (None, 0.04, 0.21, 0.17, None, 0.58),
            "AlarmClock": (0.19, 0.11, 0.26, 0.21, 0.04, 0.19),
            "CD": (0.21, 0.1, 0.08, 0.33, 0.23, 0.06),
        },
    ),
    "bathroom": (
        ("CounterTop", "Cabinet", "Drawer", "ShowerDoor", "Toilet", "Bathtub"),
        {
            "Mirror": (0.51, 0.26, 0.21, 0.03, None, None),
            "ToiletPaper": (0.19, 0.19, 0.10, 0.06, 0.46, None),
            "SoapBar": (0.29, 0.18, 0.14, 0.04, 0.2, 0.16),
            "Towel": (0.15, 0.04, 0.15, 0.44, 0.07, 0.15),
            "SprayBottle": (0.35, 0.20, 0.16, 0.02, 0.22, 0.06),
        },
    ),
}


@dataclass
class Reference:
    """A reference matrix for one room: ``rows[target][parent] = p`` (missing = 0)."""

    name: str
    room: str
    rows: dict[str, dict[str, float]]
    path: Path | None = None


def paper_reference(room: str) -> Reference:
    if room not in PAPER_M:
        raise KgtoolError(f"the paper prints no partial reward matrix for room {room!r} ({', '.join(PAPER_M)})")
    parents, table = PAPER_M[room]
    rows = {t: {p: v for p, v in zip(parents, vals) if v is not None} for t, vals in table.items()}
    return Reference("paper (Appendix B)", room, rows)


def load_reference(spec: str | Path, room: str) -> Reference:
    """``"paper"``, a ``c2p_prob.json``-layout file (``.json``) or a labelled targets x parents ``.csv``."""
    if str(spec) == "paper":
        return paper_reference(room)
    path = Path(spec)
    if not path.is_file():
        raise KgtoolError(f"{path}: reference file not found (use a c2p_prob.json-layout .json, a .csv, or 'paper')")
    suffix = path.suffix.lower()
    if suffix == ".json":
        rows = read_c2p_json(path, room)
    elif suffix == ".csv":
        targets, parents, values = read_matrix_csv(path)
        rows = {t: {p: float(v) for p, v in zip(parents, row) if v > 0} for t, row in zip(targets, values)}
    else:
        raise KgtoolError(f"{path}: unknown reference format {suffix or '(none)'!r}; use .json (c2p_prob layout) or "
                          ".csv")
    return Reference(path.name, room, rows, path)


@dataclass
class TargetComparison:
    """One target's row against the reference's."""

    target: str
    in_reference: bool
    l1: float | None  # sum |M - ref| over the matrix's parents (reference rescaled); None when not in reference
    argmax: list[str]  # most likely parent(s) in M (ties all listed)
    argmax_reference: list[str]
    agree: bool | None  # the most likely parents share one; None when either row is all zero
    reference_sum: float  # the reference row's raw sum (all its parents)
    reference_outside: float  # share of the raw reference row on parents the matrix does not have


@dataclass
class Comparison:
    """M against a reference, per target, with the table of differences (M - reference, rescaled)."""

    room: str
    reference: str
    parents: list[str]
    targets: list[str]
    rows: list[TargetComparison]
    diff: list[list[float | None]]  # per target, per parent; None when the target is not in the reference
    reference_values: list[list[float | None]]
    missing_in_reference: list[str] = field(default_factory=list)
    ignored_reference_targets: list[str] = field(default_factory=list)

    @property
    def mean_l1(self) -> float | None:
        vals = [r.l1 for r in self.rows if r.l1 is not None]
        return float(np.mean(vals)) if vals else None

    @property
    def agreements(self) -> tuple[int, int]:
        """(agreeing targets, comparable targets)."""
        comparable = [r for r in self.rows if r.agree is not None]
        return sum(1 for r in comparable if r.agree), len(comparable)

    def to_json(self) -> dict:
        d = asdict(self)
        d["mean_l1"] = self.mean_l1
        d["argmax_agree"], d["argmax_comparable"] = self.agreements
        return d


def _argmax(row: np.ndarray, names: list[str]) -> list[str]:
    if not row.any():
        return []
    top = row.max()
    return [n for n, v in zip(names, row) if v >= top - 1e-9]


def compare_matrix(m: PartialRewardMatrix, ref: Reference) -> Comparison:
    """Per-target L1 distance, argmax agreement and differences of ``m`` against ``ref``."""
    parents = list(m.parents)
    common = [t for t in m.targets if t in ref.rows]
    if not common:
        raise KgtoolError(
            f"reference {ref.name}: none of the {m.room} targets ({', '.join(m.targets)}) is in it "
            f"(it has {', '.join(list(ref.rows)[:8])}{'...' if len(ref.rows) > 8 else ''})"
        )
    rows: list[TargetComparison] = []
    diff: list[list[float | None]] = []
    ref_values: list[list[float | None]] = []
    for i, t in enumerate(m.targets):
        mine = m.values[i]
        if t not in ref.rows:
            rows.append(TargetComparison(t, False, None, _argmax(mine, parents), [], None, 0.0, 0.0))
            diff.append([None] * len(parents))
            ref_values.append([None] * len(parents))
            continue
        raw = ref.rows[t]
        total = float(sum(raw.values()))
        inside = np.array([raw.get(p, 0.0) for p in parents], dtype=np.float64)
        outside = total - float(inside.sum())
        theirs = inside / inside.sum() if inside.sum() > 0 else inside
        l1 = float(np.abs(mine - theirs).sum())
        a_m, a_r = _argmax(mine, parents), _argmax(theirs, parents)
        agree = bool(set(a_m) & set(a_r)) if a_m and a_r else None
        rows.append(TargetComparison(t, True, l1, a_m, a_r, agree, total, outside / total if total > 0 else 0.0))
        diff.append([float(v) for v in mine - theirs])
        ref_values.append([float(v) for v in theirs])
    return Comparison(
        m.room, ref.name, parents, list(m.targets), rows, diff, ref_values,
        missing_in_reference=[t for t in m.targets if t not in ref.rows],
        ignored_reference_targets=[t for t in ref.rows if t not in m.targets],
    )


def _fmt(v: float | None, signed: bool = False) -> str:
    if v is None:
        return "n/a"
    if abs(v) < 0.005:
        return "0" if signed else "-"
    return f"{v:+.2f}" if signed else f"{v:.2f}"


def comparison_markdown(c: Comparison) -> str:
    """The comparison as markdown: a per-target summary table and the table of differences."""
    agree, comparable = c.agreements
    lines = [
        f"# {c.room}: M against {c.reference}",
        "",
        "Reference rows restricted to M's parents and rescaled to sum to 1; L1 = sum over parents of |M - ref|"
        " (0 = identical, 2 = disjoint).",
        "",
        f"Mean L1 {_fmt(c.mean_l1)}; most likely parent agrees for {agree} of {comparable} targets.",
        "",
        "| target | L1 | most likely (M) | most likely (reference) | agree | reference row sum | reference outside "
        "M's parents |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in c.rows:
        if not r.in_reference:
            lines.append(f"| {r.target} | n/a | {', '.join(r.argmax) or '-'} | not in reference | n/a | n/a | n/a |")
            continue
        agree_s = "n/a" if r.agree is None else ("yes" if r.agree else "no")
        lines.append(
            f"| {r.target} | {r.l1:.3f} | {', '.join(r.argmax) or '-'} | {', '.join(r.argmax_reference) or '-'} | "
            f"{agree_s} | {r.reference_sum:.2f} | {r.reference_outside:.0%} |"
        )
    lines += ["", "Differences M - reference (rescaled):", "",
              "| target | " + " | ".join(c.parents) + " |", "|---|" + "---|" * len(c.parents)]
    for t, row in zip(c.targets, c.diff):
        lines.append(f"| {t} | " + " | ".join(_fmt(v, signed=True) for v in row) + " |")
    if c.ignored_reference_targets:
        lines += ["", f"Reference targets not in M (ignored): {', '.join(c.ignored_reference_targets)}."]
    return "\n".join(lines) + "\n"


def comparison_text(c: Comparison) -> str:
    """A short plain-text summary for the terminal."""
    agree, comparable = c.agreements
    width = max(len(t) for t in c.targets)
    out = [f"{c.room} vs {c.reference}: mean L1 {_fmt(c.mean_l1)}, most likely parent agrees {agree}/{comparable}"]
    for r in c.rows:
        if not r.in_reference:
            out.append(f"  {r.target:<{width}}  not in the reference")
            continue
        mark = "n/a" if r.agree is None else ("agree" if r.agree else "DIFFER")
        out.append(f"  {r.target:<{width}}  L1 {r.l1:.3f}  {'/'.join(r.argmax) or '-'} vs "
                   f"{'/'.join(r.argmax_reference) or '-'}  {mark}")
    return "\n".join(out)


def write_comparison(c: Comparison, folder: Path) -> None:
    (Path(folder) / "reference.md").write_text(comparison_markdown(c), encoding="utf-8")
    (Path(folder) / "reference.json").write_text(json.dumps(c.to_json(), indent=2) + "\n", encoding="utf-8")
