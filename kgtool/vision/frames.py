"""The frames stage (``kgtool render``): rendered frames of every state, SAVN's ``images.hdf5`` layout per floorplan
(one uint8 (R, R, 3) RGB frame per state key, gzip-compressed: the flat-shaded frames shrink several times over
the 270 KB of a raw 300 x 300 frame), a preview PNG per floorplan, and one state's frame to a PNG."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from kgtool.artifacts import ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.scenes.store import load_scene_set
from kgtool.vision.features import StageResult, per_second, pick_floorplans, sim_config
from kgtool.vision.progress import Progress
from kgtool.vision.render import MIN_RESOLUTION, Renderer, write_png
from kgtool.vision.savn_io import IMAGES_FILE, SavnWriter
from kgtool.vocab import floorplan_id

FRAMES_STAGE = "frames"


@dataclass(frozen=True)
class RenderConfig:
    """Parameters of ``kgtool render`` (the frames artifact)."""

    resolution: int = 300  # side of the frame in pixels
    horizons: tuple[int, ...] = (0, 30)  # camera pitches of the states
    floorplans: tuple[int, ...] = ()  # floorplans; empty = all (beware: ~270 KB per state at 300 x 300)

    def __post_init__(self) -> None:
        if self.resolution < MIN_RESOLUTION:
            raise KgtoolError(f"resolution {self.resolution} is below the renderer's minimum of {MIN_RESOLUTION} px")
        if not self.horizons:
            raise KgtoolError("horizons: give at least one camera pitch")


def render_scenes(store: ArtifactStore, cfg: RenderConfig = RenderConfig(), scenes_ref: str | None = None,
                  name: str | None = None, force: bool = False, show_progress: bool = True) -> StageResult:
    """Rendered frames of every state, SAVN's ``images.hdf5`` per floorplan, plus a preview PNG per floorplan."""
    scene_set = load_scene_set(store, scenes_ref)
    assert scene_set.artifact is not None  # loaded from the store
    fps = pick_floorplans(scene_set, cfg.floorplans)
    sim_cfg = sim_config(cfg.horizons)
    params = {**asdict(cfg), "floorplans": fps}
    build = store.begin(FRAMES_STAGE, name or scene_set.artifact.name, params=params, upstream=[scene_set.artifact])
    if build.existing is not None and not force:
        return StageResult(build.existing, True, build.existing.manifest.get("stats", {}))
    r = cfg.resolution
    t0 = time.perf_counter()
    n = 0
    with build as work:
        worlds = {fp: scene_set.world(fp, sim_cfg) for fp in fps}
        with Progress(show_progress) as prog:
            task = prog.task(f"rendering {len(fps)} floorplan(s)", sum(w.n_states for w in worlds.values()))
            for fp, world in worlds.items():
                renderer = Renderer.for_world(world, r)
                with SavnWriter(work / floorplan_id(fp) / IMAGES_FILE, (r, r, 3), "uint8",
                                {"kgtool": "images", "resolution": r}, compression="gzip") as writer:
                    for start in range(0, world.n_states, 64):
                        states = range(start, min(world.n_states, start + 64))
                        writer.write([world.states[s] for s in states], renderer.render_world_states(world, states))
                        n += len(states)
                        prog.advance(task, len(states),
                                     rate=f"{n / max(time.perf_counter() - t0, 1e-9):.1f} frames/s")
                _preview(world, renderer, work / floorplan_id(fp) / "preview.png")
        wall = time.perf_counter() - t0
        stats = {"floorplans": len(fps), "frames": n, "wall_seconds": round(wall, 2),
                 "frames_per_second": per_second(n, wall)}
        build.extra["stats"] = stats
    assert build.artifact is not None
    return StageResult(build.artifact, False, stats)


def _preview(world, renderer, path: Path, n: int = 8) -> None:
    """A strip of the 8 rotations at the first reachable cell (horizon 0), for a quick look."""
    first = [s for s in range(world.n_states) if world.state_cell[s] == world.state_cell[0]
             and world.state_horizon[s] == world.config.horizons[0]][:n]
    frames = renderer.render_world_states(world, first)
    write_png(np.concatenate(list(frames), axis=1), path)


def render_view(store: ArtifactStore, floorplan: int, state: str, png: Path, resolution: int = 300,
                scenes_ref: str | None = None, horizons: Sequence[int] = (0, 30)) -> Path:
    """Write the frame of one state (a SAVN key) of one floorplan to a PNG file."""
    scene_set = load_scene_set(store, scenes_ref)
    pick_floorplans(scene_set, [floorplan])
    world = scene_set.world(int(floorplan), sim_config(horizons))
    if state not in world.state_index:
        example = world.states[0]
        raise KgtoolError(f"{state!r} is not a state of {floorplan_id(floorplan)} (states look like {example!r})")
    renderer = Renderer.for_world(world, resolution)
    frame = renderer.render(renderer.pose_of_state(world, world.state_index[state]))
    return write_png(frame, Path(png))
