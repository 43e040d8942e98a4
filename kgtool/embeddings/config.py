"""The export-glove stage's configuration: the one place its options are named, defaulted, documented and checked."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from kgtool.errors import KgtoolError


@dataclass(frozen=True)
class ExportConfig:
    """Parameters of ``kgtool export-glove`` (written whole into the manifest): the one place each option is
    named, defaulted and checked (the CLI takes its defaults from here)."""

    glove: Path | None = None
    """GloVe text file (.txt, .txt.gz, or .zip with one text member); None = the embedded offline source."""
    vocab: Path | None = None
    """Vocabulary file (.txt one type a line, or .json list); None = MJOLNIR's 101 types (targets included)."""
    words: tuple[str, ...] = ()
    """Extra types appended after the vocabulary (duplicates of vocabulary types are ignored)."""
    aliases: Path | None = None
    """Aliases file, one ``Type -> word [word ...]`` per line; an alias is tried before every other rule."""
    dim: int | None = None
    """Expected vector dimension; None = detected from the file (an error when the file disagrees)."""
    member: str | None = None
    """Which member of a .zip to read (needed only when it holds several text files)."""
    allow_missing: bool = False
    """Give types with no vector a zero vector (rule ``missing``) instead of failing."""
    name: str | None = None
    """Artifact name; None = ``glove`` for a GloVe file, ``offline`` for the embedded source."""

    def __post_init__(self) -> None:
        if self.dim is not None and self.dim < 1:
            raise KgtoolError(f"--dim must be a positive number of values, got {self.dim}")

    @property
    def artifact_name(self) -> str:
        """The artifact name: ``name``, else ``glove`` for a GloVe file, ``offline`` for the embedded source."""
        return self.name or ("glove" if self.glove is not None else "offline")
