"""The scenes stages' configuration (``kgtool scenes generate`` and ``kgtool scenes import``): the one place
their options are named, defaulted, documented and checked; the CLI takes its defaults from here.

The files an import reads (the source, ``--type-map``, ``--sizes``, ``--layouts``) are the stage's inputs,
given beside the config: the store fingerprints them by content, the config by value.
"""

from __future__ import annotations

from dataclasses import dataclass

from kgtool.errors import KgtoolError

FORMATS = ("alfred", "thor-metadata", "savn")  # the real formats kgtool reads


def check_format(fmt: str) -> None:
    """One line for a format no importer reads."""
    if fmt not in FORMATS:
        raise KgtoolError(f"unknown scene format {fmt!r}; use one of: {', '.join(FORMATS)}")


@dataclass(frozen=True)
class GenerateConfig:
    """Parameters of ``kgtool scenes generate`` (the built-in iTHOR-style floorplans)."""

    seed: int = 0
    """Seed of the generator; each floorplan draws from (seed, floorplan)."""
    floorplans: tuple[int, ...] = ()
    """Only these floorplans; empty: all 120 of the default rooms."""
    precompute: bool = True
    """Store the simulator arrays (states, visibility) in the artifact."""
    name: str | None = None
    """Artifact name; None: ``builtin``, or ``builtin-subset`` when ``floorplans`` picks some."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "floorplans", tuple(int(f) for f in self.floorplans))

    @property
    def artifact_name(self) -> str:
        """``name``, else ``builtin`` (every floorplan) or ``builtin-subset``."""
        return self.name or ("builtin-subset" if self.floorplans else "builtin")


@dataclass(frozen=True)
class ImportConfig:
    """Parameters of ``kgtool scenes import`` (written whole into the manifest)."""

    format: str
    """Source format: alfred, thor-metadata or savn."""
    name: str | None = None
    """Artifact name; None: the format."""
    floorplans: tuple[int, ...] = ()
    """Only these floorplans; empty: every floorplan of the source."""
    floorplan: int | None = None
    """thor-metadata: which floorplan a single-scene dump is (else its file name or ``sceneName`` says)."""
    precompute: bool = True
    """Store the simulator arrays for the default SimConfig in the artifact."""

    def __post_init__(self) -> None:
        check_format(self.format)

    @property
    def artifact_name(self) -> str:
        """``name``, else the format."""
        return self.name or self.format
