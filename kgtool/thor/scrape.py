"""The ``kgtool scenes scrape`` stage: offline navigation data from a live AI2-THOR controller.

For each chosen floorplan it records every reachable position x rotation x horizon
(:func:`kgtool.thor.record.record_floorplan`) and writes two artifacts:

* ``savn/<name>/vN/FloorPlanN/``: SAVN/MJOLNIR's offline layout (``grid.json``, ``graph.json``,
  ``visible_object_map.json``, ``objects_bb.json``, ``metadata.json``, ``state_metadata.json``, optionally
  ``images.hdf5``, and with ``--resnet-weights`` ``resnet18_featuremap.hdf5``, :mod:`kgtool.thor.features`):
  point SAVN's or MJOLNIR's ``offline_data_dir`` at the version folder;
* ``scenes/<name>/vN/``: the same floorplans as a kgtool scene set (the SAVN importer over the first
  artifact), which every later stage reads.

Resumable per floorplan: each finished floorplan is kept under ``<out>/.scrape/<name>-<fingerprint>/`` until
the artifacts are written, so a rerun of the same command after a crash (Unity's or the machine's) starts at
the first unfinished floorplan. Nothing appears under ``savn/`` or ``scenes/`` before every floorplan is done.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.jsonio import load_json
from kgtool.scenes.config import ImportConfig
from kgtool.scenes.store import import_scenes
from kgtool.scenes.typemap import load_type_map
from kgtool.sim.world import SimConfig
from kgtool.thor.features import encode_floorplan
from kgtool.thor.record import ControllerFailure, record_floorplan
from kgtool.vocab import floorplan_id, room_of_floorplan

STAGE = "savn"
WORK = ".scrape"
DONE = "scrape.json"  # marker (and counts) of a finished floorplan in the work folder


@dataclass(frozen=True)
class ScrapeConfig:
    """Parameters of ``kgtool scenes scrape`` (defaults: MJOLNIR's camera and lattice)."""

    floorplans: tuple[int, ...]
    name: str = "thor"  # artifact name: savn/<name> and scenes/<name>
    grid_size: float = 0.25  # metres between reachable positions (AI2-THOR's gridSize)
    fov: float = 100.0  # field of view, degrees (MJOLNIR: 100; AI2-THOR's default 90)
    visibility_distance: float = 1.5  # metres (the paper's; SAVN used 1.0)
    rotation_step: int = 45  # degrees between recorded headings (45 or 90)
    horizons: tuple[int, ...] = (0, 30)  # camera pitches recorded, degrees, positive looks down
    image_size: int = 300  # square frame side, pixels (boxes are given in it)
    state_metadata: bool = True  # write SAVN's raw {state: event.metadata} (large: tens of kB per state)
    images: bool = False  # write images.hdf5 (one frame per state)
    precompute: bool = True  # store the simulator arrays in the scenes artifact
    features: bool = False  # encode each state's frame into resnet18_featuremap.hdf5 (needs a ResNet-18 checkpoint)
    input_size: int = 224  # encoder input side for features (frames are resized; 224 gives a native 7 x 7 map)

    def __post_init__(self) -> None:
        if not self.floorplans:
            raise KgtoolError("no floorplans to scrape; pass --floorplans, e.g. 1-30,201-230,301-330,401-430")
        for fp in self.floorplans:
            room_of_floorplan(fp)  # unknown number -> one clear line
        if not (self.grid_size > 0):
            raise KgtoolError(f"grid size must be positive, got {self.grid_size}")
        # the camera and lattice checks are the simulator's (one place for them)
        SimConfig(visibility_distance=self.visibility_distance, fov=self.fov, image_size=self.image_size,
                  horizons=self.horizons, rotation_step=self.rotation_step)
        object.__setattr__(self, "horizons", tuple(int(h) for h in self.horizons))
        if self.features and self.input_size < 32:
            raise KgtoolError(f"input size {self.input_size} is below what the encoder accepts (32 px, ResNet-18's "
                              f"total stride)")

    # what AI2-THOR's Controller reads
    @property
    def width(self) -> int:
        return self.image_size

    @property
    def height(self) -> int:
        return self.image_size

    def data_params(self) -> dict[str, Any]:
        """The parameters that change the recorded data (the artifact fingerprint's)."""
        d = asdict(self)
        for k in ("name", "precompute", "floorplans") + (() if self.features else ("features", "input_size")):
            d.pop(k)  # without features their fields stay out, so earlier scrapes keep their fingerprints
        d["floorplans"] = sorted(self.floorplans)
        return d


@dataclass
class ScrapeResult:
    """What the scrape stage returns."""

    savn: Artifact
    scenes: Any  # kgtool.scenes.store.ScenesResult
    reused: bool
    scraped: list[int] = field(default_factory=list)  # recorded by this run
    resumed: list[int] = field(default_factory=list)  # finished by an interrupted earlier run, kept
    counts: dict[str, dict[str, Any]] = field(default_factory=dict)


def scrape_scenes(store: ArtifactStore, cfg: ScrapeConfig, source, type_map: Path | str | None = None,
                  force: bool = False, log: Callable[[str], None] | None = None,
                  progress: Callable[[int], None] | None = None,
                  resnet_weights: Path | str | None = None) -> ScrapeResult:
    """Record ``cfg.floorplans`` from ``source``'s controller (:mod:`kgtool.thor.controller`) and write the
    ``savn/<name>`` and ``scenes/<name>`` artifacts. ``progress(1)`` is called per finished floorplan. With
    ``cfg.features``, ``resnet_weights`` (a torchvision-format ResNet-18) encodes every state's frame
    (:mod:`kgtool.thor.features`)."""
    log = log or (lambda _line: None)
    load_type_map(type_map)  # a bad type map fails now, not after hours of recording
    params = {"scrape": cfg.data_params(), "controller": source.identity()}
    encoder = None
    if cfg.features:  # a bad checkpoint fails now too
        if resnet_weights is None:
            raise KgtoolError("features need a ResNet-18 checkpoint (--resnet-weights, e.g. torchvision's ImageNet "
                              "resnet18-f37072fd.pth, the network the released checkpoints read)")
        from kgtool.vision.features import resolve_encoder  # lazy: torch

        encoder = resolve_encoder(store, resnet_weights=Path(resnet_weights))
        params["encoder"] = {k: encoder.info[k] for k in ("architecture", "sha256", "num_classes")}
    build = store.begin(STAGE, cfg.name, params=params)
    if build.existing is not None and not force:
        scenes = import_scenes(store, ImportConfig(format="savn", name=cfg.name, precompute=cfg.precompute),
                               build.existing.path, type_map=type_map)
        return ScrapeResult(build.existing, scenes, True, counts=build.existing.manifest.get("scenes", {}))
    work = store.root / WORK / f"{cfg.name}-{build.fingerprint[:16]}"
    finished = [fp for fp in cfg.floorplans if (work / floorplan_id(fp) / DONE).is_file()]
    todo = [fp for fp in cfg.floorplans if fp not in finished]
    if finished:
        log(f"resuming: {len(finished)} floorplans already recorded in {work}")
    scraped = _record_all(cfg, source, work, todo, log, progress, encoder)
    counts = {}
    with build as workdir:
        for fp in cfg.floorplans:
            src = work / floorplan_id(fp)
            counts[src.name] = load_json(src / DONE)
            _link_tree(src, workdir / src.name)
        build.extra["scenes"] = counts
    assert build.artifact is not None
    scenes = import_scenes(store, ImportConfig(format="savn", name=cfg.name, precompute=cfg.precompute),
                           build.artifact.path, type_map=type_map, force=force)
    shutil.rmtree(work, ignore_errors=True)
    return ScrapeResult(build.artifact, scenes, False, scraped, finished, counts)


def _record_all(cfg: ScrapeConfig, source, work: Path, todo: list[int], log, progress, encoder=None) -> list[int]:
    if not todo:
        return []
    controller = source.start(cfg, floorplan_id(todo[0]))
    done: list[int] = []
    try:
        known = _scenes_in_build(controller)
        unknown = [fp for fp in todo
                   if known and f"{floorplan_id(fp)}_physics" not in known and floorplan_id(fp) not in known]
        if unknown:
            raise KgtoolError(f"the controller does not know scene{'s' if len(unknown) > 1 else ''} "
                              f"{', '.join(floorplan_id(fp) for fp in unknown)} ({len(known)} scenes in its build)")
        for i, fp in enumerate(todo):
            t0 = time.perf_counter()
            try:
                controller.reset(scene=floorplan_id(fp))
            except ValueError as exc:
                raise KgtoolError(f"the controller does not know scene {floorplan_id(fp)} "
                                  f"({' '.join(str(exc).split())[:160]})"
                                  ) from None
            except Exception as exc:  # a crash while loading counts as a failure mid-floorplan
                raise _failure(fp, work, len(done), ControllerFailure(fp, "reset", exc)) from None
            partial = work / f".{floorplan_id(fp)}.partial"
            shutil.rmtree(partial, ignore_errors=True)
            info = {"room_type": room_of_floorplan(fp).name, "source": "ai2thor-scrape",
                    "scrape": {k: v for k, v in cfg.data_params().items() if k != "floorplans"}}
            try:
                counts = record_floorplan(controller, fp, partial, grid=cfg.grid_size, rotation_step=cfg.rotation_step,
                                          horizons=cfg.horizons, state_metadata=cfg.state_metadata,
                                          images=cfg.images or encoder is not None, scene_info=info)
                if encoder is not None:
                    counts["features"] = encode_floorplan(partial, encoder.model, cfg.input_size, counts["states"],
                                                          keep_images=cfg.images)
            except ControllerFailure as f:
                shutil.rmtree(partial, ignore_errors=True)
                raise _failure(fp, work, len(done), f) from None
            except BaseException:
                shutil.rmtree(partial, ignore_errors=True)
                raise
            counts["seconds"] = round(time.perf_counter() - t0, 2)
            (partial / DONE).write_text(json.dumps(counts) + "\n", encoding="utf-8")
            os.replace(partial, work / floorplan_id(fp))
            done.append(fp)
            log(f"{floorplan_id(fp)}: {counts['states']} states ({counts['cells']} positions), "
                f"{counts['links']} links, {counts['visible_objects']} of {counts['objects']} objects seen"
                + (f", {counts['failed_teleports']} teleports failed" if counts["failed_teleports"] else "")
                + (f", {counts['features']} ResNet-18 maps" if "features" in counts else "")
                + f", {counts['seconds']:.1f} s  [{i + 1}/{len(todo)}]")
            if progress is not None:
                progress(1)
    finally:
        try:
            controller.stop()
        except Exception:  # stopping a crashed Unity may fail too; the result stands
            pass
    return done


def _failure(fp: int, work: Path, n_done: int, f: ControllerFailure) -> KgtoolError:
    kept = (f"{n_done} floorplan{'s' if n_done != 1 else ''} finished in this run are kept in {work}; "
            if n_done else "")
    return KgtoolError(f"{floorplan_id(fp)}: the controller failed at {f}; {kept}rerun the same command to resume "
                       f"from {floorplan_id(fp)}")


def _scenes_in_build(controller) -> set[str]:
    try:
        names = getattr(controller, "scenes_in_build", None)
    except Exception:  # old builds have no GetScenesInBuild: skip the early check
        return set()
    return set(names or ())


def _link_tree(src: Path, dst: Path) -> None:
    """Hard-link (else copy) a finished floorplan's files into the build folder (multi-GB frames, no copy)."""
    dst.mkdir(parents=True, exist_ok=True)
    for f in sorted(src.iterdir()):
        if f.name == DONE or not f.is_file():
            continue
        try:
            os.link(f, dst / f.name)
        except OSError:
            shutil.copyfile(f, dst / f.name)
