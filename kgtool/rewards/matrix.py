"""Partial reward matrices M (paper, Appendix B): Pr(target | parent) per room type, from object positions.

For each target type t and parent type p of a room, M counts the target instances that lie within a radius
(1 m) of an instance of p, over the room's training floorplans, and normalises each target's row over the
parents. ``build_partial_reward_matrix`` is the ``build-m`` stage; ``load_partial_reward_matrix`` is how the
other stages read its artifact.

Counting units (``MConfig.count``):

* ``"targets"`` (default): for each parent type, the number of target instances with at least one instance
  of that parent type within the radius. A target instance counts once per parent type, however many
  instances of the type surround it (three drawers around one mug count one).
* ``"pairs"``: the number of (target instance, parent instance) pairs within the radius (three drawers
  around one mug count three).

Files of an ``m/<room>/vN`` artifact: ``M.csv``, ``M.npy``, ``counts.csv``, ``counts_by_floorplan.csv``,
``c2p_prob.json`` (MJOLNIR's layout), ``M.md``, ``M.png``, ``manifest.json``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.console import ProgressDisplay
from kgtool.errors import KgtoolError
from kgtool.scenes.model import Scene
from kgtool.vocab import DEFAULT_VOCABULARY, RoomType, Vocabulary, format_ranges, room_by_name

STAGE = "m"
DISTANCES = ("3d", "floor")
COUNT_UNITS = ("targets", "pairs")
# MJOLNIR's c2p_prob.json room keys
C2P_ROOM_KEYS = {"kitchen": "Kitchen", "living_room": "Living_Room", "bedroom": "Bedroom", "bathroom": "Bathroom"}
_EPS = 1e-9


def c2p_room_key(room: str) -> str:
    """The key MJOLNIR's c2p_prob.json uses for a room (``living_room`` -> ``Living_Room``)."""
    return C2P_ROOM_KEYS.get(room, "_".join(w.capitalize() for w in room.split("_")))


def _norm_room_key(key: str) -> str:
    return key.strip().lower().replace("_", "").replace("-", "").replace(" ", "")


# --------------------------------------------------------------------------------------------------------
# the matrix and its loader (what other stages use)
# --------------------------------------------------------------------------------------------------------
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
    return PartialRewardMatrix(room, targets, parents, values, artifact=artifact, source=str(folder))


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
    from kgtool.jsonio import read_text

    path = Path(path)
    text = read_text(path)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise KgtoolError(f"{path}: invalid JSON: {exc.msg} (line {exc.lineno})") from None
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


# --------------------------------------------------------------------------------------------------------
# counting
# --------------------------------------------------------------------------------------------------------
@dataclass
class Counts:
    """Raw counts behind M: totals (T, P), per floorplan (F, T, P), and instance numbers."""

    targets: tuple[str, ...]
    parents: tuple[str, ...]
    floorplans: tuple[int, ...]
    total: np.ndarray  # int64 (T, P)
    by_floorplan: np.ndarray  # int64 (F, T, P)
    target_instances: np.ndarray  # int64 (T,): instances of each target over the floorplans
    parent_instances: np.ndarray  # int64 (P,)
    lonely_targets: np.ndarray  # int64 (T,): target instances near no parent at all


def count_near(
    scenes: Sequence[Scene],
    targets: Sequence[str],
    parents: Sequence[str],
    radius: float = 1.0,
    distance: str = "3d",
    count: str = "targets",
    progress: Callable[[int], None] | None = None,
) -> Counts:
    """Count target instances near parent instances in each scene (see the module docstring for the units).

    ``distance``: ``"3d"`` (Euclidean between object centres) or ``"floor"`` (x-z plane only). A pair is
    near when the distance is ``<= radius``. An object is never near itself (a type that is both a target
    and a parent is not counted against its own instance).
    """
    if distance not in DISTANCES:
        raise KgtoolError(f"unknown distance {distance!r}; use {' or '.join(DISTANCES)}")
    if count not in COUNT_UNITS:
        raise KgtoolError(f"unknown counting unit {count!r}; use {' or '.join(COUNT_UNITS)}")
    if not (isinstance(radius, (int, float)) and math.isfinite(radius) and radius > 0):
        raise KgtoolError(f"radius must be a positive number of metres, not {radius!r}")
    t_index = {t: i for i, t in enumerate(targets)}
    p_index = {p: j for j, p in enumerate(parents)}
    n_t, n_p = len(targets), len(parents)
    by_fp = np.zeros((len(scenes), n_t, n_p), dtype=np.int64)
    t_inst = np.zeros(n_t, dtype=np.int64)
    p_inst = np.zeros(n_p, dtype=np.int64)
    lonely = np.zeros(n_t, dtype=np.int64)
    dims = [0, 1, 2] if distance == "3d" else [0, 2]
    r2 = radius * radius * (1 + 1e-12) + _EPS
    for k, scene in enumerate(scenes):
        t_objs = [o for o in scene.objects if o.type in t_index]
        p_objs = [o for o in scene.objects if o.type in p_index]
        t_types = np.array([t_index[o.type] for o in t_objs], dtype=np.int64)
        p_types = np.array([p_index[o.type] for o in p_objs], dtype=np.int64)
        np.add.at(t_inst, t_types, 1)
        np.add.at(p_inst, p_types, 1)
        if t_objs and p_objs:
            tc = np.array([o.center for o in t_objs], dtype=np.float64)[:, dims]
            pc = np.array([o.center for o in p_objs], dtype=np.float64)[:, dims]
            p_onehot = np.zeros((len(p_objs), n_p), dtype=np.int64)
            p_onehot[np.arange(len(p_objs)), p_types] = 1
            t_onehot = np.zeros((len(t_objs), n_t), dtype=np.int64)
            t_onehot[np.arange(len(t_objs)), t_types] = 1
            p_ids = np.array([o.object_id for o in p_objs], dtype=object)
            # chunk the target instances so a scene with many objects stays within bounded memory
            chunk = max(1, 4_000_000 // max(1, len(p_objs)))
            for s in range(0, len(t_objs), chunk):
                d2 = ((tc[s:s + chunk, None, :] - pc[None, :, :]) ** 2).sum(axis=-1)
                near = d2 <= r2
                ids = np.array([o.object_id for o in t_objs[s:s + chunk]], dtype=object)
                near &= ids[:, None] != p_ids[None, :]
                per_type = near.astype(np.int64) @ p_onehot  # (chunk, P): parent instances of each type near
                if count == "targets":
                    per_type = (per_type > 0).astype(np.int64)
                by_fp[k] += t_onehot[s:s + chunk].T @ per_type
                np.add.at(lonely, t_types[s:s + chunk], (~near.any(axis=1)).astype(np.int64))
        elif t_objs:
            np.add.at(lonely, t_types, 1)
        if progress is not None:
            progress(k + 1)
    return Counts(tuple(targets), tuple(parents), tuple(s.floorplan for s in scenes), by_fp.sum(axis=0), by_fp,
                  t_inst, p_inst, lonely)


# --------------------------------------------------------------------------------------------------------
# scene sources
# --------------------------------------------------------------------------------------------------------
SCENE_FORMATS = ("auto", "artifact", "alfred", "thor-metadata", "savn")


@dataclass
class SceneSource:
    """Where the scenes come from: a scene artifact (upstream), or real data imported directly (an input)."""

    scenes: dict[int, Scene]
    label: str
    artifact: Artifact | None = None
    input_path: Path | None = None
    importer: str | None = None
    warnings: list[str] = field(default_factory=list)  # what the importer reported (e.g. types without positions)


def _detect_format(path: Path) -> str:
    if path.is_dir():
        if (path / "layouts").is_dir() or (path / "trajectories").is_dir() or any(path.glob("*-layout.npy")):
            return "alfred"
        if any(path.glob("*/graph.json")) or any(path.glob("*/metadata.json")) or any(path.glob("*/grid.json")):
            return "savn"
    elif path.suffix.lower() == ".json":
        return "thor-metadata"
    raise KgtoolError(f"{path}: cannot tell which scene format this is; pass --scenes-format "
                      f"(alfred, thor-metadata or savn)")


def load_scene_source(store: ArtifactStore, spec: str | Path | None = None, fmt: str = "auto",
                      seed: int = 0) -> SceneSource:
    """Resolve ``--scenes``: None = the built-in set (generated or reused), a scene artifact reference, or a
    path to real data (imported with the matching importer: ALFRED, AI2-THOR metadata, SAVN offline)."""
    if fmt not in SCENE_FORMATS:
        raise KgtoolError(f"unknown scene format {fmt!r}; use one of {', '.join(SCENE_FORMATS)}")
    path = Path(str(spec)) if spec is not None else None
    is_artifact_dir = path is not None and (path / "manifest.json").is_file()
    if spec is not None and path is not None and path.exists() and not is_artifact_dir and fmt != "artifact":
        kind = _detect_format(path) if fmt == "auto" else fmt
        try:
            from kgtool.scenes import importers
        except ImportError as exc:
            raise KgtoolError(f"cannot import {path}: the scene importers are not available ({exc})") from None
        func = {"alfred": "import_alfred", "thor-metadata": "import_thor_metadata", "savn": "import_savn"}[kind]
        if not hasattr(importers, func):
            raise KgtoolError(f"cannot import {path}: kgtool.scenes.importers has no {func} yet")
        notes: list[str] = []
        try:
            scene_list = getattr(importers, func)(path, warnings=notes)
        except TypeError:  # an importer without the warnings argument
            scene_list = getattr(importers, func)(path)
        scenes = {s.floorplan: s for s in scene_list}
        return SceneSource(scenes, f"{path} ({kind})", input_path=path, importer=kind, warnings=notes)
    if fmt not in ("auto", "artifact"):
        raise KgtoolError(f"{spec}: not found (a --scenes-format {fmt} source must be an existing path)")
    try:
        from kgtool.scenes.store import ensure_builtin_scenes, load_scene_set
    except ImportError as exc:
        raise KgtoolError(f"the scene store is not available in this installation ({exc})") from None
    if spec is None:
        art = ensure_builtin_scenes(store, seed=seed)
        scene_set = load_scene_set(store, str(art.path))
    else:
        scene_set = load_scene_set(store, str(spec))
    art = scene_set.artifact
    return SceneSource(dict(scene_set.scenes), art.ref, artifact=art)


# --------------------------------------------------------------------------------------------------------
# the build-m stage
# --------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MConfig:
    """Parameters of one partial reward matrix (``kgtool build-m``)."""

    room: str = "kitchen"
    """Room type (kitchen, living_room, bedroom, bathroom, or one of a --rooms file)."""
    radius: float = 1.0
    """A target instance is near a parent instance when their centres are at most this many metres apart."""
    distance: str = "3d"
    """"3d": Euclidean distance between object centres; "floor": distance on the x-z floor plane."""
    count: str = "targets"
    """"targets": target instances with >= 1 instance of the parent type near; "pairs": target-parent pairs."""
    targets: tuple[str, ...] | None = None
    """Target types (rows); default the paper's list for the room."""
    parents: tuple[str, ...] | None = None
    """Parent types (columns); default the paper's list for the room."""
    floorplans: tuple[int, ...] | None = None
    """Floorplans to count over; default the room's `split` floorplans present in the source."""
    split: str = "train"
    """Which split gives the default floorplans (train = the first 20, as in the paper)."""


@dataclass
class MResult:
    """What one build-m run produced for one room."""

    artifact: Artifact
    matrix: PartialRewardMatrix
    reused: bool
    counts: Counts | None = None  # None when reused
    zero_rows: list[str] = field(default_factory=list)
    missing_floorplans: list[int] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    comparison: object | None = None  # kgtool.rewards.compare.Comparison when a reference was given


def check_types(kind: str, names: Sequence[str], vocab: Vocabulary) -> tuple[str, ...]:
    names = tuple(n.strip() for n in names if n.strip())
    if not names:
        raise KgtoolError(f"no {kind} types given")
    for n in names:
        if n not in vocab:
            raise KgtoolError(f"{kind[:-1]} {n!r} is not in the vocabulary ({vocab.source})")
    dup = [n for n in set(names) if names.count(n) > 1]
    if dup:
        raise KgtoolError(f"{kind[:-1]} {dup[0]!r} is listed twice")
    return names


def resolve_config(cfg: MConfig, source: SceneSource, vocab: Vocabulary = DEFAULT_VOCABULARY,
                   rooms: Mapping[str, RoomType] | None = None) -> tuple[RoomType, MConfig, list[int], list[str]]:
    """Validate a config against the vocabulary, the rooms and the scene source, before anything is written.

    Returns the room, the config with targets, parents and floorplans filled in, the default floorplans
    missing from the source, and warnings.
    """
    room = room_by_name(cfg.room, dict(rooms) if rooms is not None else None)
    if not (isinstance(cfg.radius, (int, float)) and math.isfinite(cfg.radius) and cfg.radius > 0):
        raise KgtoolError(f"--radius must be a positive number of metres, not {cfg.radius!r}")
    if cfg.distance not in DISTANCES:
        raise KgtoolError(f"unknown --distance {cfg.distance!r}; use {' or '.join(DISTANCES)}")
    if cfg.count not in COUNT_UNITS:
        raise KgtoolError(f"unknown --count {cfg.count!r}; use {' or '.join(COUNT_UNITS)}")
    targets = check_types("targets", cfg.targets if cfg.targets is not None else room.targets, vocab)
    parents = check_types("parents", cfg.parents if cfg.parents is not None else room.parents, vocab)
    warns: list[str] = []
    missing: list[int] = []
    if cfg.floorplans is not None:
        plans = list(dict.fromkeys(int(f) for f in cfg.floorplans))
        absent = [f for f in plans if f not in source.scenes]
        if absent:
            raise KgtoolError(f"{source.label}: has no floorplan {', '.join(f'FloorPlan{f}' for f in absent)}")
        for f in plans:
            rt = source.scenes[f].room_type
            if rt != room.name:
                raise KgtoolError(f"{source.label}: FloorPlan{f} is a {rt} floorplan, not a {room.name} one")
    else:
        wanted = list(room.split(cfg.split))
        plans = [f for f in wanted if f in source.scenes]
        missing = [f for f in wanted if f not in source.scenes]
        if not plans:
            raise KgtoolError(
                f"{source.label}: no {cfg.split} floorplans of {room.name} "
                f"(FloorPlan{wanted[0]}-{wanted[-1]}) in this scene source" if wanted else
                f"{source.label}: room {room.name} has no {cfg.split} floorplans"
            )
        if missing:
            warns.append(f"{len(missing)} of the {len(wanted)} {cfg.split} floorplans of {room.name} are not in "
                         f"{source.label}: {', '.join(map(str, missing))}")
    for f in plans:
        scene = source.scenes[f]
        if not scene.objects or scene.extras.get("positions") is False:
            raise KgtoolError(f"{source.label}: FloorPlan{f} has no object positions (the source lists no "
                              f"objects with a 3-D centre), so nothing can be counted")
    resolved = MConfig(room.name, float(cfg.radius), cfg.distance, cfg.count, targets, parents, tuple(plans),
                       cfg.split)
    return room, resolved, missing, warns


def _scenes_digest(scenes: Sequence[Scene], types: set[str]) -> str:
    import hashlib

    h = hashlib.sha256()
    for s in scenes:
        h.update(f"{s.floorplan}|{s.room_type}\n".encode())
        for o in sorted((o for o in s.objects if o.type in types), key=lambda o: o.object_id):
            h.update(f"{o.object_id}|{o.type}|{o.center[0]!r}|{o.center[1]!r}|{o.center[2]!r}\n".encode())
    return h.hexdigest()


def _cell(v: float) -> str:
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
        cells = [f"**{_cell(v)}**" if top is not None and v >= top - 1e-12 else _cell(v) for v in row]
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


def _write_outputs(folder: Path, m: PartialRewardMatrix, counts: Counts, cfg: MConfig, source_label: str,
                   warns: Sequence[str]) -> None:
    from kgtool.figures import heatmap

    with open(folder / "M.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["target"] + list(m.parents))
        for t, row in zip(m.targets, m.values):
            w.writerow([t] + [f"{v:.6f}" for v in row])
    np.save(folder / "M.npy", m.values)
    with open(folder / "counts.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["target", "parent", "count", "n_floorplans", "floorplans"])
        for i, t in enumerate(m.targets):
            for j, p in enumerate(m.parents):
                per = counts.by_floorplan[:, i, j]
                where = ";".join(f"FloorPlan{fp}:{int(c)}" for fp, c in zip(counts.floorplans, per) if c)
                w.writerow([t, p, int(counts.total[i, j]), int((per > 0).sum()), where])
    with open(folder / "counts_by_floorplan.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["floorplan", "target", "parent", "count"])
        for k, fp in enumerate(counts.floorplans):
            for i, t in enumerate(m.targets):
                for j, p in enumerate(m.parents):
                    if counts.by_floorplan[k, i, j]:
                        w.writerow([fp, t, p, int(counts.by_floorplan[k, i, j])])
    (folder / "c2p_prob.json").write_text(json.dumps(m.to_c2p(), indent=2) + "\n", encoding="utf-8")
    (folder / "M.md").write_text(matrix_markdown(m, cfg, source_label, counts, warns), encoding="utf-8")
    heatmap(m.values, m.targets, m.parents, folder / "M.png", vmin=0.0, vmax=1.0,
            title=f"M ({m.room}): Pr(target | parent), r = {cfg.radius:g} m", colorbar_label="Pr(target | parent)")


def build_partial_reward_matrix(
    store: ArtifactStore,
    cfg: MConfig,
    source: SceneSource,
    *,
    reference: str | Path | None = None,
    force: bool = False,
    vocab: Vocabulary = DEFAULT_VOCABULARY,
    rooms: Mapping[str, RoomType] | None = None,
    show_progress: bool = False,
) -> MResult:
    """The build-m stage for one room: count, normalise, write ``m/<room>/vN`` (or reuse an identical one)."""
    from kgtool.rewards.compare import compare_matrix, load_reference, write_comparison

    room, rcfg, missing, warns = resolve_config(cfg, source, vocab, rooms)
    ref = load_reference(reference, room.name) if reference is not None else None  # validated before begin
    chosen = [source.scenes[f] for f in rcfg.floorplans or ()]
    params = asdict(rcfg)
    params["scenes"] = source.label if source.artifact is None else source.artifact.ref
    params["scenes_importer"] = source.importer
    params["scenes_digest"] = _scenes_digest(chosen, set(rcfg.targets or ()) | set(rcfg.parents or ()))
    params["vocabulary"] = vocab.source
    params["reference"] = None if ref is None else (str(ref.path) if ref.path else str(reference))
    inputs = {}
    if source.input_path is not None:
        inputs["scenes"] = source.input_path
    if ref is not None and ref.path is not None:
        inputs["reference"] = ref.path
    build = store.begin(STAGE, room.name, params=params, inputs=inputs,
                        upstream=[source.artifact] if source.artifact is not None else [])
    if build.existing is not None and not force:
        m = read_matrix_folder(build.existing.path, artifact=build.existing)
        comparison = compare_matrix(m, ref) if ref is not None else None
        return MResult(build.existing, m, True, None, m.zero_rows, missing,
                       list(build.existing.manifest.get("warnings", [])), comparison)

    counts = _count_with_progress(chosen, rcfg, show_progress)
    values = normalise_rows(counts.total)
    m = PartialRewardMatrix(room.name, rcfg.targets or (), rcfg.parents or (), values)
    zero = m.zero_rows
    for t in zero:
        if counts.target_instances[m.targets.index(t)] == 0:
            warns.append(f"target {t} has no positioned instance in these floorplans: its row is all zero")
        else:
            warns.append(f"target {t} is never within {rcfg.radius:g} m of a parent: its row is all zero")
    for j, p in enumerate(m.parents):
        if counts.parent_instances[j] == 0:
            warns.append(f"parent {p} has no positioned instance in these floorplans: its column is empty")
    comparison = compare_matrix(m, ref) if ref is not None else None
    with build as workdir:
        _write_outputs(workdir, m, counts, rcfg, source.label,
                       [w for w in warns if "row is all zero" not in w and "column is empty" not in w])
        if comparison is not None:
            write_comparison(comparison, workdir)
        build.extra["warnings"] = warns
        build.extra["zero_rows"] = zero
        build.extra["missing_floorplans"] = missing
        if source.warnings:
            build.extra["importer_warnings"] = list(source.warnings)
        build.extra["stats"] = {
            "floorplans": len(chosen),
            "target_instances": dict(zip(m.targets, counts.target_instances.tolist())),
            "parent_instances": dict(zip(m.parents, counts.parent_instances.tolist())),
            "targets_near_no_parent": dict(zip(m.targets, counts.lonely_targets.tolist())),
            "counted": int(counts.total.sum()),
        }
        if comparison is not None:
            build.extra["reference"] = {"name": comparison.reference, "mean_l1": comparison.mean_l1,
                                        "argmax_agree": list(comparison.agreements)}
    artifact = build.artifact
    assert artifact is not None
    m.artifact = artifact
    m.source = str(artifact.path)
    return MResult(artifact, m, False, counts, zero, missing, warns, comparison)


def _count_with_progress(scenes: Sequence[Scene], cfg: MConfig, show: bool) -> Counts:
    if not show:
        return count_near(scenes, cfg.targets or (), cfg.parents or (), cfg.radius, cfg.distance, cfg.count)
    with ProgressDisplay(sys.stderr.isatty(), transient=True) as bar:
        task = bar.task(f"counting {cfg.room}", len(scenes), unit="floorplans")
        return count_near(scenes, cfg.targets or (), cfg.parents or (), cfg.radius, cfg.distance, cfg.count,
                          progress=lambda k: bar.update(task, completed=k))


def build_partial_reward_matrices(
    store: ArtifactStore,
    rooms_to_build: Sequence[str],
    cfg: MConfig,
    source: SceneSource,
    *,
    reference: str | Path | None = None,
    force: bool = False,
    vocab: Vocabulary = DEFAULT_VOCABULARY,
    rooms: Mapping[str, RoomType] | None = None,
    show_progress: bool = False,
) -> list[MResult]:
    """build-m for several rooms (``--room all``): every room is validated before any is written."""
    from kgtool.rewards.compare import load_reference

    if not rooms_to_build:
        raise KgtoolError("no room to build")
    cfgs = []
    for name in rooms_to_build:
        one = MConfig(name, cfg.radius, cfg.distance, cfg.count, cfg.targets, cfg.parents, cfg.floorplans,
                      cfg.split)
        room, _, _, _ = resolve_config(one, source, vocab, rooms)
        if reference is not None:
            load_reference(reference, room.name)
        cfgs.append(one)
    return [build_partial_reward_matrix(store, one, source, reference=reference, force=force, vocab=vocab,
                                        rooms=rooms, show_progress=show_progress) for one in cfgs]
