"""Where a stage's scenes come from (``--scenes``): a scene artifact, or real data read on the fly with its
importer (``kgtool.scenes.formats.read_scenes``, the dispatcher ``kgtool scenes import`` uses too)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from kgtool.artifacts import Artifact, ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.scenes.config import FORMATS
from kgtool.scenes.formats import detect_format, read_scenes
from kgtool.scenes.model import Scene
from kgtool.scenes.store import ensure_builtin_scenes, load_scene_set

SCENE_FORMATS = ("auto", "artifact", *FORMATS)  # --scenes-format: a scene artifact, or a real format


@dataclass
class SceneSource:
    """Where the scenes come from: a scene artifact (upstream), or real data imported directly (an input)."""

    scenes: dict[int, Scene]
    label: str
    artifact: Artifact | None = None
    input_path: Path | None = None
    importer: str | None = None
    warnings: list[str] = field(default_factory=list)  # what the importer reported (e.g. types without positions)


def load_scene_source(store: ArtifactStore, spec: str | Path | None = None, fmt: str = "auto",
                      seed: int = 0) -> SceneSource:
    """Resolve ``--scenes``: None = the built-in set (generated or reused), a scene artifact reference, or a
    path to real data (imported with the matching importer: ALFRED, AI2-THOR metadata, SAVN offline)."""
    if fmt not in SCENE_FORMATS:
        raise KgtoolError(f"unknown scene format {fmt!r}; use one of {', '.join(SCENE_FORMATS)}")
    path = Path(str(spec)) if spec is not None else None
    is_artifact_dir = path is not None and (path / "manifest.json").is_file()
    if spec is not None and path is not None and path.exists() and not is_artifact_dir and fmt != "artifact":
        kind = detect_format(path) if fmt == "auto" else fmt
        notes: list[str] = []
        scene_list = read_scenes(kind, path, warnings=notes)
        scenes = {s.floorplan: s for s in scene_list}
        return SceneSource(scenes, f"{path} ({kind})", input_path=path, importer=kind, warnings=notes)
    if fmt not in ("auto", "artifact"):
        raise KgtoolError(f"{spec}: not found (a --scenes-format {fmt} source must be an existing path)")
    if spec is None:
        builtin = ensure_builtin_scenes(store, seed=seed)
        scene_set = load_scene_set(store, str(builtin.path))
    else:
        scene_set = load_scene_set(store, str(spec))
    art = scene_set.artifact
    assert art is not None  # load_scene_set reads an artifact of the store
    return SceneSource(dict(scene_set.scenes), art.ref, artifact=art)
