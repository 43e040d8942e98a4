"""Which files a graph build reads: explicit paths, else ``./data/vg/``, else the bundled demo corpus."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from kgtool.errors import KgtoolError
from kgtool.graph.config import GraphConfig

BUNDLED_DIR = Path(__file__).resolve().parent.parent / "data" / "vg"
DEMO_RELATIONSHIPS = BUNDLED_DIR / "demo_relationships.json.gz"
DEMO_OBJECT_ALIASES = BUNDLED_DIR / "demo_object_alias.txt"
DEMO_PREDICATE_ALIASES = BUNDLED_DIR / "demo_relationship_alias.txt"
RELATIONSHIP_NAMES = ("relationships.json", "relationships.json.gz", "relationships.json.zip")
OBJECT_ALIAS_NAMES = ("object_alias.txt",)
PREDICATE_ALIAS_NAMES = ("relationship_alias.txt", "predicate_alias.txt")


@dataclass(frozen=True)
class ResolvedInputs:
    """The files a build actually reads, and where each came from."""

    relationships: Path | None  # None for a graph from scene layouts (kgtool.graph.from_scenes)
    objects: Path | None
    object_aliases: Path | None
    predicate_aliases: Path | None
    source: str  # "explicit", "data_dir" or "demo"
    notes: tuple[str, ...] = ()

    @property
    def is_demo(self) -> bool:
        return self.source == "demo"


def find_default(folder: Path, names: tuple[str, ...]) -> Path | None:
    """The first of ``names`` that is a file in ``folder``."""
    for n in names:
        p = folder / n
        if p.is_file():
            return p
    return None


def resolve_inputs(cfg: GraphConfig) -> ResolvedInputs:
    """Explicit paths win; then ``cfg.data_dir``; then the bundled demo corpus (relationships and aliases)."""
    notes: list[str] = []
    if cfg.relationships is not None:
        rel, source = Path(cfg.relationships), "explicit"
    else:
        found = find_default(Path(cfg.data_dir), RELATIONSHIP_NAMES)
        if found is not None:
            rel, source = found, "data_dir"
        else:
            rel, source = DEMO_RELATIONSHIPS, "demo"
            notes.append(
                f"no relationships file in {cfg.data_dir}/; using the bundled DEMO corpus (synthetic, written by"
                f" kgtool) - see data/vg/README.md for the real Visual Genome files"
            )

    def alias(explicit: Path | None, names: tuple[str, ...], demo: Path, what: str) -> Path | None:
        if explicit is not None:
            return Path(explicit)
        if source == "demo":
            return demo
        found = find_default(Path(cfg.data_dir), names)
        if found is None:
            notes.append(f"no {what} alias file given or in {cfg.data_dir}/ ({names[0]}); {what} aliases not applied")
        return found

    oa = alias(cfg.object_aliases, OBJECT_ALIAS_NAMES, DEMO_OBJECT_ALIASES, "object")
    pa = alias(cfg.predicate_aliases, PREDICATE_ALIAS_NAMES, DEMO_PREDICATE_ALIASES, "predicate")
    objects = Path(cfg.objects) if cfg.objects is not None else None
    return ResolvedInputs(rel, objects, oa, pa, source, tuple(notes))


def check_file(path: Path | None, what: str) -> None:
    """One line unless ``path`` (when given) is a readable file."""
    if path is None:
        return
    if not path.exists():
        raise KgtoolError(f"{path}: {what} not found")
    if not path.is_file():
        raise KgtoolError(f"{path}: {what} is not a file")
    try:
        with open(path, "rb") as fh:
            fh.read(1)
    except OSError as exc:
        raise KgtoolError(f"{path}: cannot read {what} ({exc.strerror})") from None
