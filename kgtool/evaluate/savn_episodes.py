"""SAVN's and MJOLNIR's own evaluation episode lists read into an ``episodes`` artifact.

SAVN publishes ``<room>_{val,test}.json``; MJOLNIR's release has ``test_val_split/<room>_test.pkl`` (read as data
only). The start poses must be states of a scene set imported from their offline data (``kgtool scenes import``);
optimal lengths are computed on it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from kgtool.artifacts import ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.evaluate.episodes import (
    EPISODES_FILE,
    Episode,
    EpisodesResult,
    StateLookup,
    episode_counts,
    episode_stats,
    read_episodes_file,
    write_episodes,
)
from kgtool.evaluate.release_pickle import StateRecord, read_release_pickle
from kgtool.jsonio import read_json
from kgtool.scenes.store import load_scene_set
from kgtool.sim.world import format_state_key
from kgtool.vocab import RoomType, floorplan_id, floorplan_number, room_of_floorplan


def read_savn_episodes(path: Path | str, rooms: dict[str, RoomType] | None = None) -> list[dict[str, Any]]:
    """Parse one of SAVN's ``<room>_{val,test}.json`` lists, or MJOLNIR's ``test_val_split/<room>_test.pkl``
    (read by :func:`kgtool.evaluate.release_pickle.read_release_pickle`: no code in it runs), into raw records
    (no optimal length yet).

    Each record holds ``scene`` ("FloorPlan28_physics"), ``goal_object_type``, ``task_data`` (the goal
    objectIds) and the start ``state`` {x, y, z, rotation, horizon} (in MJOLNIR's pickles a ThorAgentState).
    """
    path = Path(path)
    if path.suffix == ".pkl":
        data = read_release_pickle(path)
        if not data:
            raise KgtoolError(f"{path}: expected a non-empty list of MJOLNIR episodes")
    else:
        data = read_json(path, "SAVN episode list")
        if not isinstance(data, list) or not data:
            raise KgtoolError(f"{path}: expected a non-empty JSON list of SAVN episodes")
    out = []
    for i, rec in enumerate(data, 1):
        try:
            fp = floorplan_number(rec["scene"])
            state = rec["state"]
            if isinstance(state, StateRecord):
                state = vars(state)
            key = format_state_key(float(state["x"]), float(state["z"]), int(round(float(state["rotation"]))),
                                   int(round(float(state["horizon"]))))
            target = str(rec["goal_object_type"])
            ids = tuple(str(t) for t in rec.get("task_data") or ())
        except (KeyError, TypeError, ValueError) as exc:
            raise KgtoolError(f"{path}: record {i} is malformed (missing or bad {exc})") from None
        except KgtoolError as exc:
            raise KgtoolError(f"{path}: record {i}: {exc}") from None
        room = room_of_floorplan(fp, rooms).name
        out.append({"index": i, "room": room, "floorplan": fp, "target": target, "start": key,
                    "target_ids": ids, "source": path.name})
    return out


def import_savn_episodes(
    store: ArtifactStore,
    paths: Sequence[Path | str],
    name: str = "savn",
    scenes: str | None = None,
    force: bool = False,
    rooms: dict[str, RoomType] | None = None,
) -> EpisodesResult:
    """An ``episodes`` artifact from SAVN's lists, optimal lengths computed on the scene set given.

    Every floorplan must be in the scene set and every start pose one of its states (SAVN's offline data
    imported with ``kgtool scenes import``); otherwise the record at fault is named.
    """
    if not paths:
        raise KgtoolError("no SAVN episode files given")
    raw = [(Path(p), read_savn_episodes(p, rooms)) for p in paths]

    scene_set = load_scene_set(store, scenes)
    assert scene_set.artifact is not None  # loaded from the store
    present = set(scene_set.scenes)
    for p, recs in raw:
        for r in recs:
            if r["floorplan"] not in present:
                raise KgtoolError(
                    f"{p}: record {r['index']}: {floorplan_id(r['floorplan'])} is not in scenes "
                    f"{scene_set.artifact.ref}"
                )
    build = store.begin("episodes", name, params={"source": "savn", "files": [p.name for p, _ in raw]},
                        inputs={f"savn_{i}": p for i, (p, _) in enumerate(raw)}, upstream=[scene_set.artifact])
    if build.existing is not None and not force:
        kept = read_episodes_file(build.existing.file(EPISODES_FILE))
        return EpisodesResult(build.existing, kept, True, episode_counts(kept))
    episodes: list[Episode] = []
    lookups: dict[int, StateLookup] = {}
    dists: dict[tuple[int, str], np.ndarray] = {}
    for p, recs in raw:
        stem = p.stem
        for r in recs:
            fp = r["floorplan"]
            world = scene_set.world(fp)
            if fp not in lookups:
                lookups[fp] = StateLookup(world.states)
            s = lookups[fp].get(r["start"])
            if s is None:
                raise KgtoolError(f"{p}: record {r['index']}: start {r['start']} is not a state of {floorplan_id(fp)}")
            key = (fp, r["target"])
            if key not in dists:
                dists[key] = np.asarray(world.distance_to(r["target"]))
            episodes.append(Episode(f"{stem}-{r['index'] - 1:04d}", r["room"], fp, r["target"], world.states[s],
                                    int(dists[key][s]), r["target_ids"], r["source"]))
    with build as workdir:
        write_episodes(workdir, episodes)
        build.extra["stats"] = episode_stats([e for e in episodes if e.optimal_length >= 1] or episodes)
        build.extra["unreachable"] = sum(1 for e in episodes if e.optimal_length < 1)
    assert build.artifact is not None
    return EpisodesResult(build.artifact, episodes, False, episode_counts(episodes))
