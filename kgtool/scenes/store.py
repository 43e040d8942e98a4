"""The ``scenes`` artifact: a set of floorplans (Scene JSON) with precomputed simulator arrays.

Layout of ``<out>/scenes/<name>/vN/``::

    index.json                 {"format": "kgtool-scenes", "version": 1, "sim_config": {...},
                                "floorplans": {"1": {"scene": "scenes/FloorPlan1.json",
                                                     "world": "worlds/FloorPlan1.npz", "room_type": ...,
                                                     "n_states": ..., "n_objects": ...}, ...}}
    scenes/FloorPlanN.json     Scene.to_dict(): reachable grid, objects (id, type, centre, size), extras
    worlds/FloorPlanN.npz      World.arrays() for the default SimConfig (transitions, CSR visibility)
    stats.json                 per room type: reachable cells, object types per scene, parent-target distances,
                               target visibility (share of states seeing each target)
    manifest.json

Later stages read it only through :func:`load_scene_set`. A World for the stored configuration loads from its
``.npz`` (milliseconds); any other SimConfig is computed on first use and cached in memory.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.jsonio import load_json
from kgtool.scenes.config import GenerateConfig, ImportConfig
from kgtool.scenes.formats import read_scenes
from kgtool.scenes.generator import GENERATOR_VERSION, GeneratorConfig, generate_scenes
from kgtool.scenes.model import Scene
from kgtool.scenes.sizes import load_size_table
from kgtool.scenes.stats import scene_set_stats
from kgtool.scenes.typemap import TypeMapper, load_type_map
from kgtool.sim.world import SimConfig, World, parse_state_key
from kgtool.vocab import (
    DEFAULT_ROOMS,
    RoomType,
    floorplan_id,
    floorplan_number,
    format_ranges,
    parse_floorplan_list,  # noqa: F401  (part of this module's interface)
    room_by_name,
)

STAGE = "scenes"
INDEX = "index.json"
FORMAT = "kgtool-scenes"


@dataclass
class SceneSet:
    """A loaded scenes artifact: its Scenes by floorplan number, Worlds built (or loaded) on demand."""

    artifact: Artifact | None
    scenes: dict[int, Scene]
    stored_config: str | None = None  # SimConfig.key() of the stored World arrays
    world_files: dict[int, Path] = field(default_factory=dict)
    rooms: dict[str, RoomType] = field(default_factory=lambda: DEFAULT_ROOMS)
    _worlds: dict[tuple[int, str], World] = field(default_factory=dict, repr=False)
    default_config: SimConfig | None = None  # the stored arrays' configuration (what world() uses by default)

    def floorplans(self, room: str | None = None, split: str | None = None) -> list[int]:
        """Floorplan numbers present in the set, optionally of one room type and split (train/val/test/...)."""
        plans = sorted(self.scenes)
        if room is not None:
            rt = room_by_name(room, self.rooms)
            wanted = set(rt.split(split) if split else rt.floorplans)
            # imported scenes may carry their own room type for floorplans outside the standard numbering
            plans = [p for p in plans if p in wanted or (
                split is None and self.scenes[p].room_type == rt.name
                and p not in {f for r in self.rooms.values() for f in r.floorplans})]
        elif split is not None:
            wanted = {f for r in self.rooms.values() for f in r.split(split)}
            plans = [p for p in plans if p in wanted]
        return plans

    def scene(self, floorplan: int | str) -> Scene:
        n = floorplan_number(floorplan)
        if n not in self.scenes:
            where = self.artifact.ref if self.artifact else "this scene set"
            raise KgtoolError(f"unknown floorplan {floorplan_id(n)}: not in {where} "
                              f"({len(self.scenes)} floorplans: {format_ranges(sorted(self.scenes))})")
        return self.scenes[n]

    def world(self, floorplan: int | str, config: SimConfig | None = None) -> World:
        """The World of a floorplan (precomputed arrays when the configuration matches; cached).

        ``config`` None means the configuration the set was stored with (``SimConfig()`` for the built-in set;
        an imported SAVN set keeps the horizons and rotation step of its data)."""
        scene = self.scene(floorplan)
        config = config or self.default_config or SimConfig()
        key = (scene.floorplan, config.key())
        w = self._worlds.get(key)
        if w is None:
            path = self.world_files.get(scene.floorplan)
            if path is not None and self.stored_config == config.key() and path.is_file():
                with np.load(path, allow_pickle=False) as z:
                    w = World.from_arrays(scene, config, {k: z[k] for k in z.files})
            else:
                w = World(scene, config)
            self._worlds[key] = w
        return w


def write_scene_set(workdir: Path, scenes: Iterable[Scene], precompute: bool = True,
                    config: SimConfig | None = None, worlds: dict[int, World] | None = None,
                    progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Write scenes (and their World arrays) into a build folder; returns the index written."""
    config = config or SimConfig()
    worlds = worlds or {}
    (workdir / "scenes").mkdir(parents=True, exist_ok=True)
    if precompute:
        (workdir / "worlds").mkdir(parents=True, exist_ok=True)
    entries: dict[str, Any] = {}
    for scene in sorted(scenes, key=lambda s: s.floorplan):
        rel = f"scenes/{scene.scene_id}.json"
        (workdir / rel).write_text(json.dumps(scene.to_dict(), separators=(",", ":")) + "\n", encoding="utf-8")
        entry: dict[str, Any] = {"scene": rel, "room_type": scene.room_type, "source": scene.source,
                                 "n_reachable": int(len(scene.reachable)), "n_objects": len(scene.objects),
                                 "n_types": len(scene.types)}
        if precompute:
            w = worlds.get(scene.floorplan)
            if w is None or w.config.key() != config.key():
                w = World(scene, config)
            wrel = f"worlds/{scene.scene_id}.npz"
            # mypy matches the ** arrays against savez_compressed's bool allow_pickle keyword; they are arrays
            np.savez_compressed(workdir / wrel, **w.arrays())  # type: ignore[arg-type]
            entry.update(world=wrel, n_states=w.n_states, n_visible_pairs=int(len(w.visible_obj)))
        entries[str(scene.floorplan)] = entry
        if progress is not None:
            progress(1)
    index = {"format": FORMAT, "version": 1, "sim_config": json.loads(config.key()) if precompute else None,
             "floorplans": entries}
    (workdir / INDEX).write_text(json.dumps(index, indent=1) + "\n", encoding="utf-8")
    return index


def load_scene_set(store: ArtifactStore, ref: str | Path | None = None,
                   rooms: dict[str, RoomType] | None = None) -> SceneSet:
    """Load a scenes artifact: ``ref`` None (the latest), ``builtin``, ``alfred/v2``, or a version folder."""
    artifact = store.resolve(ref, STAGE)
    return load_scene_folder(artifact.path, artifact, rooms)


def load_scene_folder(path: Path, artifact: Artifact | None = None,
                      rooms: dict[str, RoomType] | None = None) -> SceneSet:
    index_path = Path(path) / INDEX
    try:
        index = load_json(index_path)
    except FileNotFoundError:
        raise KgtoolError(f"{path}: not a scenes artifact (no {INDEX})") from None
    except json.JSONDecodeError as exc:
        raise KgtoolError(f"{index_path}: invalid JSON at line {exc.lineno}: {exc.msg}") from None
    if index.get("format") != FORMAT:
        raise KgtoolError(f"{index_path}: not a kgtool scenes index (format {index.get('format')!r})")
    scenes: dict[int, Scene] = {}
    world_files: dict[int, Path] = {}
    for fp, entry in index["floorplans"].items():
        spath = Path(path) / entry["scene"]
        try:
            data = load_json(spath)
        except (OSError, json.JSONDecodeError) as exc:
            raise KgtoolError(f"{spath}: cannot read scene ({exc})") from None
        scene = Scene.from_dict(data)
        scenes[int(fp)] = scene
        if entry.get("world"):
            world_files[int(fp)] = Path(path) / entry["world"]
    cfg = index.get("sim_config")
    stored, stored_cfg = None, None
    if cfg:
        cfg = dict(cfg)
        cfg.pop("sim_version", None)
        cfg["horizons"] = tuple(cfg["horizons"])
        try:
            stored_cfg = SimConfig(**cfg)
            if json.loads(stored_cfg.key()) == index["sim_config"]:
                stored = stored_cfg.key()
            else:  # written by another simulator version: recompute, but keep its camera and lattice
                stored = None
        except (TypeError, KgtoolError):
            stored, stored_cfg = None, None
    return SceneSet(artifact, scenes, stored, world_files, rooms or DEFAULT_ROOMS, default_config=stored_cfg)


@dataclass
class ScenesResult:
    """What a scenes build returns."""

    artifact: Artifact
    reused: bool
    n_scenes: int
    stats: dict[str, Any]
    unmapped: dict[str, int] = field(default_factory=dict)  # importers: source types not mapped (count)
    warnings: list[str] = field(default_factory=list)


def ensure_builtin_scenes(store: ArtifactStore, seed: int = 0, force: bool = False, precompute: bool = True,
                          progress: Callable[[int], None] | None = None, floorplans: Iterable[int] = ()) -> Artifact:
    """Generate (or reuse) the built-in 120-floorplan set ``scenes/builtin``.

    ``floorplans`` (e.g. ``(1, 2, 201)``, handy in tests) generates only those, as ``scenes/builtin-subset``.
    """
    cfg = GenerateConfig(seed=seed, floorplans=tuple(floorplans), precompute=precompute)
    return generate_builtin(store, cfg, force=force, progress=progress).artifact


def generate_builtin(store: ArtifactStore, config: GenerateConfig = GenerateConfig(), force: bool = False,
                     progress: Callable[[int], None] | None = None) -> ScenesResult:
    """The ``kgtool scenes generate`` stage."""
    cfg = GeneratorConfig(seed=config.seed, floorplans=config.floorplans)
    precompute = config.precompute
    sim = SimConfig()
    params = {"generator": asdict(cfg), "generator_version": GENERATOR_VERSION, "precompute": precompute,
              "sim_config": json.loads(sim.key())}
    build = store.begin(STAGE, config.artifact_name, params=params)
    if build.existing is not None and not force:
        ss = load_scene_set(store, build.existing.path)
        return ScenesResult(build.existing, True, len(ss.scenes), build.existing.manifest.get("stats", {}))
    with build as workdir:
        pairs = generate_scenes(cfg, progress=progress, with_worlds=True)
        scenes = [s for s, _ in pairs]
        worlds = {s.floorplan: w for s, w in pairs if w is not None}
        write_scene_set(workdir, scenes, precompute=precompute, config=sim, worlds=worlds)
        stats = scene_set_stats(SceneSet(None, {s.floorplan: s for s in scenes}, sim.key(), {},
                                         DEFAULT_ROOMS, {(f, sim.key()): w for f, w in worlds.items()}),
                                visibility=bool(worlds))
        (workdir / "stats.json").write_text(json.dumps(stats, indent=1) + "\n", encoding="utf-8")
        build.extra["stats"] = _summary(stats)
        build.extra["n_scenes"] = len(scenes)
    assert build.artifact is not None
    return ScenesResult(build.artifact, False, len(scenes), build.extra["stats"])


def _summary(stats: dict[str, Any]) -> dict[str, Any]:
    return {room: {k: v for k, v in s.items() if k in ("floorplans", "reachable_cells", "types_per_scene")}
            for room, s in stats.get("rooms", {}).items()}


def import_scenes(store: ArtifactStore, cfg: ImportConfig, path: Path | str, type_map: Path | str | None = None,
                  sizes: Path | str | None = None, layouts: Path | str | None = None, force: bool = False,
                  progress: Callable[[int], None] | None = None) -> ScenesResult:
    """The ``kgtool scenes import`` stage: read a real source, write ``scenes/<name>/vN``."""
    path = Path(path)
    if not path.exists():
        raise KgtoolError(f"{path}: input not found")
    mapper = TypeMapper(load_type_map(type_map))
    size_table = load_size_table(sizes)
    warnings: list[str] = []
    # read and validate everything before the build starts: a bad input leaves nothing behind
    scenes = read_scenes(cfg.format, path, mapper, size_table, cfg.floorplans, cfg.floorplan, layouts,
                         warnings=warnings)
    if not scenes:
        raise KgtoolError(f"{path}: no scenes to import")
    name = cfg.artifact_name
    sim = _offline_config(scenes)
    params = {"import": asdict(cfg), "sim_config": json.loads(sim.key()), "type_map": mapper.table,
              "sizes": None if sizes is None else str(sizes)}
    inputs = {"source": path, "type_map": type_map, "sizes": sizes, "layouts": layouts}
    build = store.begin(STAGE, name, params=params, inputs=inputs)
    if build.existing is not None and not force:
        return ScenesResult(build.existing, True, len(scenes), build.existing.manifest.get("stats", {}),
                            dict(mapper.unmapped), warnings)
    with build as workdir:
        index = write_scene_set(workdir, scenes, precompute=cfg.precompute, config=sim, progress=progress)
        # the target visibility reads the worlds just stored; without them it would compute every World again
        world_files = {int(fp): workdir / e["world"] for fp, e in index["floorplans"].items() if e.get("world")}
        stats = scene_set_stats(SceneSet(None, {s.floorplan: s for s in scenes}, sim.key(), world_files,
                                         default_config=sim), visibility=cfg.precompute)
        (workdir / "stats.json").write_text(json.dumps(stats, indent=1) + "\n", encoding="utf-8")
        report = {"unmapped_types": mapper.unmapped, "dropped_types": mapper.dropped, "warnings": warnings}
        (workdir / "import_report.json").write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
        build.extra["stats"] = _summary(stats)
        build.extra["n_scenes"] = len(scenes)
        build.extra["unmapped_types"] = mapper.unmapped
    assert build.artifact is not None
    return ScenesResult(build.artifact, False, len(scenes), build.extra["stats"], dict(mapper.unmapped), warnings)


def _offline_config(scenes: list[Scene]) -> SimConfig:
    """SimConfig() unless the scenes carry offline data (SAVN) on another lattice: then its horizons and
    rotation step, so that the stored worlds reproduce the data."""
    hs: set[int] = set()
    rots: set[int] = set()
    for s in scenes:
        for key in (s.extras.get("offline") or {}).get("nodes") or []:
            _, _, r, h = parse_state_key(key)
            hs.add(h)
            rots.add(r)
    if not hs:
        return SimConfig()
    step = 90 if all(r % 90 == 0 for r in rots) else 45
    return SimConfig(horizons=tuple(sorted(hs)), rotation_step=step)
