"""The partial reward matrix M of one room type (paper, Appendix B) and its readers: what the other stages use.

``load_partial_reward_matrix`` reads an ``m/<room>/vN`` artifact (written by the build-m stage,
``kgtool.rewards.stage``); ``read_matrix_csv`` / ``read_c2p_json`` / ``matrix_from_c2p`` read a labelled CSV or
MJOLNIR's ``c2p_prob.json``.

Files of an ``m/<room>/vN`` artifact: ``M.csv``, ``M.npy``, ``counts.csv``, ``counts_by_floorplan.csv``,
``c2p_prob.json`` (MJOLNIR's layout), ``M.md``, ``M.png``, ``manifest.json``.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.jsonio import read_json
from kgtool.vocab import room_by_name

STAGE = "m"
# MJOLNIR's c2p_prob.json room keys
C2P_ROOM_KEYS = {"kitchen": "Kitchen", "living_room": "Living_Room", "bedroom": "Bedroom", "bathroom": "Bathroom"}


def c2p_room_key(room: str) -> str:
    """The key MJOLNIR's c2p_prob.json uses for a room (``living_room`` -> ``Living_Room``)."""
    return C2P_ROOM_KEYS.get(room, "_".join(w.capitalize() for w in room.split("_")))


def _norm_room_key(key: str) -> str:
    return key.strip().lower().replace("_", "").replace("-", "").replace(" ", "")

@dataclass
class PartialRewardMatrix:
    """M for one room: ``values[i, j]`` = Pr(targets[i] | parents[j]); rows sum to 1 or are all zero."""

    room: str
    targets: tuple[str, ...]
    parents: tuple[str, ...]
    values: np.ndarray  # float64 (T, P)
    artifact: Artifact | None = None
    source: str = ""

    def __post_init__(self) -> None:
        self.targets = tuple(self.targets)
        self.parents = tuple(self.parents)
        self.values = np.asarray(self.values, dtype=np.float64)
        if self.values.shape != (len(self.targets), len(self.parents)):
            raise KgtoolError(
                f"{self.source or 'partial reward matrix'}: values are {self.values.shape}, expected "
                f"{len(self.targets)} targets x {len(self.parents)} parents"
            )

    @property
    def zero_rows(self) -> list[str]:
        """Targets never found near any parent (all-zero rows)."""
        return [t for t, row in zip(self.targets, self.values) if not row.any()]

    def row(self, target: str) -> dict[str, float]:
        """Pr(target | parent) for every parent, as a dict."""
        return dict(zip(self.parents, self.values[self._target_index(target)].tolist()))

    def _target_index(self, target: str) -> int:
        try:
            return self.targets.index(target)
        except ValueError:
            raise KgtoolError(
                f"{target!r} is not a target of the {self.room} partial reward matrix "
                f"({', '.join(self.targets)})"
            ) from None

    def parent_probs(self, target: str, types: Sequence[str]) -> np.ndarray:
        """float64 (V,): Pr(target | type) at each parent's index in ``types``, 0 elsewhere."""
        out = np.zeros(len(types), dtype=np.float64)
        index = {t: i for i, t in enumerate(types)}
        row = self.values[self._target_index(target)]
        for p, v in zip(self.parents, row):
            if p not in index:
                raise KgtoolError(f"parent {p!r} of the {self.room} matrix is not in the vocabulary")
            out[index[p]] = v
        return out

    def prob_table(self, types: Sequence[str]) -> np.ndarray:
        """float64 (V, V): row ``types.index(t)`` = :meth:`parent_probs` of target t; zero rows for non-targets.

        ``prob_table(types)[target_indices]`` is the ``parent_probs`` argument of ``batch_step_reward``.
        """
        table = np.zeros((len(types), len(types)), dtype=np.float64)
        index = {t: i for i, t in enumerate(types)}
        for t in self.targets:
            if t in index:
                table[index[t]] = self.parent_probs(t, types)
        return table

    def to_c2p(self) -> dict[str, dict[str, dict[str, float]]]:
        """MJOLNIR's ``c2p_prob.json`` layout: ``{Room: {child: {parent: p}}}`` (zero entries left out)."""
        return {
            c2p_room_key(self.room): {
                t: {p: round(float(v), 6) for p, v in zip(self.parents, row) if v > 0}
                for t, row in zip(self.targets, self.values)
            }
        }


def load_partial_reward_matrix(store: ArtifactStore, room: str, ref: str | Path | None = None
                               ) -> PartialRewardMatrix:
    """The partial reward matrix of a room from its ``m/<room>`` artifact (latest unless ``ref`` says)."""
    try:
        room_name = room_by_name(room).name
    except KgtoolError:
        room_name = room  # a room of a user's --rooms file
    artifact = store.resolve(ref, STAGE, room_name)
    return read_matrix_folder(artifact.path, artifact=artifact)


def read_matrix_folder(folder: Path, artifact: Artifact | None = None) -> PartialRewardMatrix:
    """Read ``M.csv`` (labels) and ``M.npy`` (exact values) of an m artifact version folder."""
    folder = Path(folder)
    csv_path = folder / "M.csv"
    npy_path = folder / "M.npy"
    if not csv_path.is_file() or not npy_path.is_file():
        raise KgtoolError(f"{folder}: not a partial reward matrix (needs M.csv and M.npy)")
    room = artifact.name if artifact is not None else folder.parent.name
    targets, parents, _ = read_matrix_csv(csv_path)
    try:
        values = np.load(npy_path, allow_pickle=False)
    except (ValueError, OSError) as exc:
        raise KgtoolError(f"{npy_path}: cannot read ({exc})") from None
    return PartialRewardMatrix(room, tuple(targets), tuple(parents), values, artifact=artifact, source=str(folder))


def read_matrix_csv(path: Path) -> tuple[list[str], list[str], np.ndarray]:
    """A labelled targets x parents CSV (first header cell ignored, first column = targets)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise KgtoolError(f"{path}: file not found") from None
    except UnicodeDecodeError as exc:
        raise KgtoolError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    rows = [r for r in csv.reader(io.StringIO(text))]
    rows = [r for r in rows if any(c.strip() for c in r)]
    if len(rows) < 2:
        raise KgtoolError(f"{path}: expected a header row of parents and at least one target row (line 1)")
    header = [c.strip() for c in rows[0]]
    parents = header[1:]
    if not parents or any(not p for p in parents):
        raise KgtoolError(f"{path}: the header needs a name for every parent column (line 1)")
    if len(set(parents)) != len(parents):
        raise KgtoolError(f"{path}: a parent column is named twice (line 1)")
    targets: list[str] = []
    values = np.zeros((len(rows) - 1, len(parents)))
    for i, row in enumerate(rows[1:]):
        lineno = i + 2
        if len(row) != len(header):
            raise KgtoolError(f"{path}: {len(row)} fields, expected {len(header)} (line {lineno})")
        name = row[0].strip()
        if not name:
            raise KgtoolError(f"{path}: empty target name (line {lineno})")
        if name in targets:
            raise KgtoolError(f"{path}: target {name!r} listed twice (line {lineno})")
        targets.append(name)
        for j, cell in enumerate(row[1:]):
            cell = cell.strip()
            if cell in ("", "-"):
                continue
            try:
                v = float(cell)
            except ValueError:
                raise KgtoolError(f"{path}: {cell!r} is not a number (line {lineno}, column {j + 2})") from None
            if not math.isfinite(v) or v < 0:
                raise KgtoolError(f"{path}: {cell!r} is not a probability >= 0 (line {lineno}, column {j + 2})")
            values[i, j] = v
    return targets, parents, values


def read_c2p_json(path: Path, room: str) -> dict[str, dict[str, float]]:
    """The ``{child: {parent: p}}`` of one room from a file in MJOLNIR's ``c2p_prob.json`` layout.

    Room keys match without regard to case, ``_`` and ``-`` (``Living_Room`` is ``living_room``).
    """
    path = Path(path)
    data = read_json(path)
    if not isinstance(data, dict) or not data:
        raise KgtoolError(f"{path}: expected the c2p_prob layout {{room: {{child: {{parent: p}}}}}} (line 1)")
    wanted = _norm_room_key(room)
    matches = [k for k in data if isinstance(k, str) and _norm_room_key(k) == wanted]
    if not matches:
        raise KgtoolError(f"{path}: no room {c2p_room_key(room)!r} (rooms: {', '.join(map(str, data))})")
    block = data[matches[0]]
    if not isinstance(block, dict):
        raise KgtoolError(f"{path}: room {matches[0]!r} is not a mapping of child to parents")
    out: dict[str, dict[str, float]] = {}
    for child, parents in block.items():
        if not isinstance(parents, dict):
            raise KgtoolError(f"{path}: {matches[0]}/{child} is not a mapping of parent to probability")
        row: dict[str, float] = {}
        for p, v in parents.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise KgtoolError(f"{path}: {matches[0]}/{child}/{p} = {v!r} is not a probability >= 0")
            row[str(p)] = float(v)
        out[str(child)] = row
    return out


def matrix_from_c2p(path: Path, room: str, targets: Sequence[str] | None = None,
                    parents: Sequence[str] | None = None, renormalise: bool = True) -> PartialRewardMatrix:
    """A :class:`PartialRewardMatrix` from a ``c2p_prob.json``-layout file (e.g. MJOLNIR's own).

    ``targets`` / ``parents`` default to the room's paper lists (when the room is a known one) or to every
    child / parent in the file. With ``renormalise`` each row is rescaled to sum to 1 over ``parents``
    (MJOLNIR's ``c2p_prob_v1.json`` rows sum to about 0.5).
    """
    c2p = read_c2p_json(path, room)
    try:
        known = room_by_name(room)
    except KgtoolError:
        known = None
    if targets is None:
        targets = known.targets if known else tuple(c2p)
    if parents is None:
        parents = known.parents if known else tuple(sorted({p for row in c2p.values() for p in row}))
    values = np.array([[c2p.get(t, {}).get(p, 0.0) for p in parents] for t in targets], dtype=np.float64)
    if renormalise:
        values = normalise_rows(values)
    name = known.name if known else room
    return PartialRewardMatrix(name, tuple(targets), tuple(parents), values, source=str(path))


def normalise_rows(counts: np.ndarray) -> np.ndarray:
    """Rows divided by their sums; all-zero rows stay zero."""
    counts = np.asarray(counts, dtype=np.float64)
    sums = counts.sum(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(sums > 0, counts / np.where(sums > 0, sums, 1.0), 0.0)
    return out
