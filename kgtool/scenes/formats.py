"""The real scene formats: telling them apart on disk and the one dispatcher to their importers.

``read_scenes(format, path, ...)`` is used by ``kgtool scenes import`` (``kgtool.scenes.store.import_scenes``)
and by build-m's on-the-fly import (``kgtool.scenes.sources.load_scene_source``).
"""

from __future__ import annotations

from pathlib import Path

from kgtool.errors import KgtoolError
from kgtool.scenes.config import check_format
from kgtool.scenes.import_alfred import import_alfred
from kgtool.scenes.import_savn import import_savn
from kgtool.scenes.import_thor import import_thor_metadata
from kgtool.scenes.model import Scene
from kgtool.scenes.typemap import TypeMapper


def detect_format(path: Path) -> str:
    """The format of a real scene source on disk (``--scenes-format auto``)."""
    if path.is_dir():
        if (path / "layouts").is_dir() or (path / "trajectories").is_dir() or any(path.glob("*-layout.npy")):
            return "alfred"
        if any(path.glob("*/graph.json")) or any(path.glob("*/metadata.json")) or any(path.glob("*/grid.json")):
            return "savn"
    elif path.suffix.lower() == ".json":
        return "thor-metadata"
    raise KgtoolError(f"{path}: cannot tell which scene format this is; pass --scenes-format "
                      f"(alfred, thor-metadata or savn)")


def read_scenes(fmt: str, path: Path, mapper: TypeMapper | None = None,
                sizes: dict[str, tuple[float, float, float]] | None = None, floorplans: tuple[int, ...] = (),
                floorplan: int | None = None, layouts: Path | str | None = None,
                warnings: list[str] | None = None) -> list[Scene]:
    """Read the scenes of a real source with the importer of ``fmt`` (alfred, thor-metadata, savn).

    ``floorplans``: only these (all when empty); ``floorplan`` / ``layouts``: thor-metadata only (the floorplan
    of a single-scene dump, an ALFRED layouts folder for the reachable grids).
    """
    check_format(fmt)
    if fmt == "alfred":
        return import_alfred(path, mapper, sizes, floorplans, warnings=warnings)
    if fmt == "thor-metadata":
        scenes = import_thor_metadata(path, mapper, sizes, floorplan, layouts, warnings=warnings)
        return [s for s in scenes if s.floorplan in floorplans] if floorplans else scenes
    return import_savn(path, mapper, sizes, floorplans, warnings=warnings)
