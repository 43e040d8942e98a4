"""Evaluation episode lists: the ``episodes`` artifact, its generator, and SAVN's real episode lists.

An episode list is generated once (seeded) and then reused by every model, so that comparisons are paired:
every model meets the same floorplan, target and start state. ``episodes.json`` is a list of records

    {"id", "room", "floorplan", "target", "start" (state key "x|z|rotation|horizon"),
     "optimal_length" (shortest path in nodes, 1 at a goal state)}

plus, for lists read from SAVN, ``"target_ids"`` (the iTHOR objectIds SAVN names as goals) and ``"source"``.
"""

from __future__ import annotations

import csv
import json
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.console import progress_bar
from kgtool.errors import KgtoolError
from kgtool.evaluate.config import EpisodesConfig
from kgtool.jsonio import read_json
from kgtool.scenes.store import load_scene_set
from kgtool.sim.world import parse_state_key
from kgtool.vocab import DEFAULT_ROOMS, RoomType, floorplan_number, room_by_name

EPISODES_FILE = "episodes.json"
EPISODES_CSV = "episodes.csv"
REQUIRED_KEYS = ("id", "room", "floorplan", "target", "start", "optimal_length")


@dataclass(frozen=True)
class Episode:
    """One evaluation episode."""

    id: str  # unique within the list, e.g. "kitchen-007"
    room: str  # room type name
    floorplan: int  # floorplan number (FloorPlan<N>)
    target: str  # target object type
    start: str  # start state key "x|z|rotation|horizon" (SAVN's key format)
    optimal_length: int  # shortest path from start to a state seeing the target, in nodes (1 at a goal)
    target_ids: tuple[str, ...] = ()  # SAVN lists: the objectIds that count as the goal (informational)
    source: str = "generated"  # "generated" or the SAVN file it came from

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["target_ids"] = list(self.target_ids)
        return d


@dataclass
class EpisodesResult:
    """What the episodes stage returns."""

    artifact: Artifact
    episodes: list[Episode]
    reused: bool
    counts: dict[str, int] = field(default_factory=dict)  # episodes per room
    skipped: dict[str, str] = field(default_factory=dict)  # room -> why it has no episodes (with --targets)


# ----------------------------------------------------------------------------------------------------------
# reading and writing episodes.json
# ----------------------------------------------------------------------------------------------------------
def episodes_from_records(records: Any, source: str) -> list[Episode]:
    """Validate a parsed ``episodes.json`` list; errors name the record."""
    if not isinstance(records, list):
        raise KgtoolError(f"{source}: expected a JSON list of episode records")
    out: list[Episode] = []
    seen: set[str] = set()
    for i, rec in enumerate(records, 1):
        if not isinstance(rec, dict):
            raise KgtoolError(f"{source}: record {i} is not an object")
        missing = [k for k in REQUIRED_KEYS if k not in rec]
        if missing:
            raise KgtoolError(f"{source}: record {i} lacks {', '.join(missing)}")
        try:
            e = Episode(
                id=str(rec["id"]), room=str(rec["room"]), floorplan=floorplan_number(rec["floorplan"]),
                target=str(rec["target"]), start=str(rec["start"]), optimal_length=int(rec["optimal_length"]),
                target_ids=tuple(str(t) for t in rec.get("target_ids") or ()),
                source=str(rec.get("source", "generated")),
            )
        except (TypeError, ValueError) as exc:
            raise KgtoolError(f"{source}: record {i} is malformed ({exc})") from None
        except KgtoolError as exc:
            raise KgtoolError(f"{source}: record {i}: {exc}") from None
        if len(e.start.split("|")) != 4:
            raise KgtoolError(f"{source}: record {i}: start {e.start!r} is not a state key x|z|rotation|horizon")
        if e.id in seen:
            raise KgtoolError(f"{source}: record {i}: episode id {e.id!r} appears twice")
        seen.add(e.id)
        out.append(e)
    if not out:
        raise KgtoolError(f"{source}: the episode list is empty")
    return out


def read_episodes_file(path: Path | str) -> list[Episode]:
    """Read an ``episodes.json`` file (this project's format)."""
    path = Path(path)
    data = read_json(path, "episode list")
    return episodes_from_records(data, str(path))


def load_episodes(store: ArtifactStore, ref: str | Path | None = None) -> tuple[Artifact, list[Episode]]:
    """Resolve an episodes artifact (``None``: ``episodes/default`` latest) and read its list."""
    artifact = store.resolve(ref, "episodes", "default" if ref is None else None)
    return artifact, read_episodes_file(artifact.file(EPISODES_FILE))


def write_episodes(folder: Path, episodes: Sequence[Episode]) -> None:
    """``episodes.json`` (the contract) and ``episodes.csv`` (the same rows, for spreadsheets)."""
    (folder / EPISODES_FILE).write_text(
        json.dumps([e.to_dict() for e in episodes], indent=1) + "\n", encoding="utf-8"
    )
    with open(folder / EPISODES_CSV, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["id", "room", "floorplan", "target", "start", "optimal_length", "target_ids", "source"])
        for e in episodes:
            w.writerow([e.id, e.room, e.floorplan, e.target, e.start, e.optimal_length, " ".join(e.target_ids),
                        e.source])


# ----------------------------------------------------------------------------------------------------------
# state keys
# ----------------------------------------------------------------------------------------------------------
def state_lookup_key(key: str) -> tuple[int, int, int, int]:
    """A state key reduced to integers, (x, z) in grid steps of 0.25 m, rotation and horizon mod 360, so that
    keys written with other number formatting (``-1.5`` vs ``-1.50``) find the same state."""
    x, z, rot, hor = parse_state_key(key)
    return int(round(x * 4)), int(round(z * 4)), int(rot) % 360, int(hor) % 360


class StateLookup:
    """Finds a world's state index from a state key written with any number formatting."""

    def __init__(self, states: Sequence[str]):
        self._index = {state_lookup_key(k): i for i, k in enumerate(states)}

    def get(self, key: str) -> int | None:
        return self._index.get(state_lookup_key(key))


# ----------------------------------------------------------------------------------------------------------
# generating an episode list from a scene set
# ----------------------------------------------------------------------------------------------------------
def _room_floorplans(scene_set, room: RoomType, wanted: Sequence[int] | None) -> list[int]:
    present = set(scene_set.floorplans(room.name))
    if wanted is None:
        fps = sorted(present & set(room.test))
        if not fps:
            raise KgtoolError(
                f"scenes {scene_set.artifact.ref} has none of the {room.name} test floorplans "
                f"{room.test[0]}-{room.test[-1]}"
            )
        return fps
    fps = [f for f in wanted if f in room.floorplans]
    missing = [f for f in fps if f not in present]
    if missing:
        raise KgtoolError(
            f"floorplans {', '.join(map(str, missing))} are not in scenes {scene_set.artifact.ref}"
        )
    return fps


def check_episode_targets(targets: Sequence[str] | None, room_names: Sequence[str],
                          rooms: dict[str, RoomType] | None = None) -> None:
    """KgtoolError unless every type of ``targets`` (``--targets``; None: all) is a target of a room drawn."""
    if targets is None:
        return
    if not targets:
        raise KgtoolError("--targets: no target type given")
    drawn = [room_by_name(r, rooms) for r in room_names]
    known = {t for room in drawn for t in room.targets}
    bad = [t for t in targets if t not in known]
    if bad:
        raise KgtoolError(f"--targets: {', '.join(bad)} {'is' if len(bad) == 1 else 'are'} not a target of the "
                          f"rooms drawn ({', '.join(r.name for r in drawn)})")


def _reachable_targets(scene_set, fps: Sequence[int], room_targets: Sequence[str]
                       ) -> tuple[dict[int, list[str]], dict[tuple[int, str], np.ndarray]]:
    """The (floorplan -> targets present and reachable) table and each such target's distance field."""
    valid: dict[int, list[str]] = {}
    dist: dict[tuple[int, str], np.ndarray] = {}
    for fp in fps:
        world = scene_set.world(fp)
        present = set(scene_set.scenes[fp].types)
        for t in room_targets:
            if t not in present:
                continue
            d = np.asarray(world.distance_to(t))
            if (d >= 1).any():
                valid.setdefault(fp, []).append(t)
                dist[(fp, t)] = d
    return valid, dist


def draw_episodes(scene_set, cfg: EpisodesConfig, rooms: dict[str, RoomType] | None = None,
                  progress=None, skipped: dict[str, str] | None = None) -> list[Episode]:
    """Draw ``cfg.per_room`` episodes per room: floorplan, then a target present and reachable, then a start.

    Every random choice is uniform; each room has its own seeded stream, so a room's episodes do not change
    when another room is added or dropped. A start state is redrawn when it cannot reach the target. With
    ``cfg.targets`` only those target types are drawn; a room with none of them among its targets, or with
    none of them reachable in its floorplans (ALFRED's layouts have no Toaster), is skipped, and when
    ``skipped`` is given the reason is recorded there under the room's name. Without ``cfg.targets`` a room
    with no reachable target is an error: the scene set is broken.
    """
    rooms = DEFAULT_ROOMS if rooms is None else rooms
    skipped = {} if skipped is None else skipped
    check_episode_targets(cfg.targets, cfg.rooms, rooms)
    if cfg.per_room < 1:
        raise KgtoolError(f"--per-room must be at least 1, got {cfg.per_room}")
    wanted = list(cfg.floorplans) if cfg.floorplans is not None else None
    if wanted is not None:
        unknown = [f for f in wanted if not any(f in r.floorplans for r in rooms.values())]
        if unknown:
            raise KgtoolError(f"floorplans {', '.join(map(str, unknown))} belong to no room type")
    episodes: list[Episode] = []
    for room_name in cfg.rooms:
        room = room_by_name(room_name, rooms)
        room_targets = [t for t in room.targets if cfg.targets is None or t in cfg.targets]
        if not room_targets:
            continue
        fps = _room_floorplans(scene_set, room, wanted)
        if not fps:
            continue
        valid, dist = _reachable_targets(scene_set, fps, room_targets)
        if not valid:
            reason = f"no {room.name} floorplan among {fps} has a reachable target of {tuple(room_targets)}"
            if cfg.targets is None:
                raise KgtoolError(reason)
            skipped[room.name] = reason
            if progress is not None:
                progress(cfg.per_room)  # the room's share of the bar, as if drawn
            continue
        rng = np.random.default_rng([cfg.seed, zlib.crc32(room.name.encode())])
        fp_list = sorted(valid)
        for i in range(cfg.per_room):
            fp = fp_list[int(rng.integers(len(fp_list)))]
            targets = valid[fp]
            target = targets[int(rng.integers(len(targets)))]
            world = scene_set.world(fp)
            d = dist[(fp, target)]
            for _ in range(1000):
                s = int(world.random_state(rng))
                if d[s] >= 1:
                    break
            else:  # pragma: no cover - only with a nearly disconnected grid
                reachable = np.flatnonzero(d >= 1)
                s = int(reachable[int(rng.integers(len(reachable)))])
            episodes.append(Episode(f"{room.name}-{i:03d}", room.name, fp, target, world.states[s], int(d[s])))
            if progress is not None:
                progress()
    if not episodes:
        if skipped:
            raise KgtoolError("no episodes drawn: " + "; ".join(skipped.values()))
        raise KgtoolError("no episodes drawn: none of the floorplans given belongs to the rooms given")
    return episodes


def generate_episodes(store: ArtifactStore, cfg: EpisodesConfig = EpisodesConfig(), force: bool = False,
                      rooms: dict[str, RoomType] | None = None) -> EpisodesResult:
    """The ``episodes`` stage: draw (or reuse) an episode list from a scene set."""
    check_episode_targets(cfg.targets, cfg.rooms, rooms)
    scene_set = load_scene_set(store, cfg.scenes)
    assert scene_set.artifact is not None  # loaded from the store
    params = asdict(cfg)
    params.pop("scenes")
    if cfg.targets is None:
        params.pop("targets")  # lists drawn before --targets existed keep their fingerprint
    else:
        params["targets"] = list(cfg.targets)
    params["rooms"] = list(cfg.rooms)
    params["floorplans"] = list(cfg.floorplans) if cfg.floorplans is not None else None
    if rooms is not None:
        params["room_definitions"] = {k: asdict(v) for k, v in rooms.items()}
    build = store.begin("episodes", cfg.name, params=params, upstream=[scene_set.artifact])
    if build.existing is not None and not force:
        episodes = read_episodes_file(build.existing.file(EPISODES_FILE))
        before = dict(build.existing.manifest.get("stats", {}).get("skipped_rooms", {}))
        return EpisodesResult(build.existing, episodes, True, episode_counts(episodes), before)
    drawn = [r for r in cfg.rooms if cfg.targets is None or set(room_by_name(r, rooms).targets) & set(cfg.targets)]
    skipped: dict[str, str] = {}
    with progress_bar(True, "drawing episodes", cfg.per_room * len(drawn), unit="episodes") as advance:
        episodes = draw_episodes(scene_set, cfg, rooms, advance, skipped)
    with build as workdir:
        write_episodes(workdir, episodes)
        build.extra["stats"] = episode_stats(episodes)
        if skipped:
            build.extra["stats"]["skipped_rooms"] = skipped
    assert build.artifact is not None
    return EpisodesResult(build.artifact, episodes, False, episode_counts(episodes), skipped)


def episode_counts(episodes: Iterable[Episode]) -> dict[str, int]:
    """Episodes per room, in the order the rooms first appear."""
    counts: dict[str, int] = {}
    for e in episodes:
        counts[e.room] = counts.get(e.room, 0) + 1
    return counts


def episode_stats(episodes: Sequence[Episode]) -> dict[str, Any]:
    """The list's stats kept in its manifest: counts per room and target, floorplans, optimal lengths."""
    lengths = np.array([e.optimal_length for e in episodes])
    targets: dict[str, dict[str, int]] = {}
    for e in episodes:
        targets.setdefault(e.room, {}).setdefault(e.target, 0)
        targets[e.room][e.target] += 1
    return {
        "episodes": len(episodes), "per_room": episode_counts(episodes), "targets": targets,
        "floorplans": sorted({e.floorplan for e in episodes}),
        "optimal_length": {"min": int(lengths.min()), "mean": float(lengths.mean()), "max": int(lengths.max()),
                           "at_least_5": int((lengths >= 5).sum())},
    }
