"""Visual Genome's alias files (``object_alias.txt``, ``relationship_alias.txt`` / ``predicate_alias.txt``).

Format (VG's own): one alias group per line, terms separated by commas, the first term canonical::

    television,televisions
    near,next to

A term may appear in several groups of the real files (``glasses`` is both an eyewear and a drinking-glass
alias); the first group that lists a term wins and the others are counted as conflicts. Terms are normalised
like VG names (:func:`kgtool.graph.names.normalise`) before use.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from kgtool.errors import KgtoolError
from kgtool.graph.names import normalise


@dataclass(frozen=True)
class AliasTable:
    """Alias groups; ``canonical[term]`` is the first term of the term's group."""

    groups: tuple[tuple[str, ...], ...] = ()
    canonical: dict[str, str] = field(default_factory=dict)
    group_of: dict[str, int] = field(default_factory=dict)
    conflicts: int = 0
    source: str = "none"

    def members(self, term: str) -> tuple[str, ...]:
        gid = self.group_of.get(term)
        return () if gid is None else self.groups[gid]

    def __len__(self) -> int:
        return len(self.groups)


EMPTY = AliasTable()


def load_aliases(path: Path | str | None) -> AliasTable:
    """Read an alias file; ``None`` gives an empty table. Bad files raise one clear KgtoolError."""
    if path is None:
        return EMPTY
    path = Path(path)
    if not path.is_file():
        raise KgtoolError(f"{path}: alias file not found")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise KgtoolError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise KgtoolError(f"{path}: not UTF-8 text (invalid byte at offset {exc.start}, line {line})") from None
    if "\0" in text:
        raise KgtoolError(f"{path}: binary data, not an alias file of comma-separated groups")
    groups: list[tuple[str, ...]] = []
    canonical: dict[str, str] = {}
    group_of: dict[str, int] = {}
    conflicts = 0
    for lineno, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        if "\t" in line or line.lstrip()[:1] in "{[":
            raise KgtoolError(
                f"{path}: line {lineno} is not a comma-separated alias group (found "
                f"{'a tab' if chr(9) in line else 'JSON'}); expected e.g. 'television,televisions,tv'"
            )
        parts = line.split(",")
        terms = [normalise(p) for p in parts]
        if len(parts) < 2 or any(not t for t in terms):
            raise KgtoolError(
                f"{path}: line {lineno} is not a comma-separated alias group of at least two non-empty terms"
                f" ({line[:60]!r})"
            )
        seen: list[str] = []
        for t in terms:
            if t not in seen:
                seen.append(t)
        gid = len(groups)
        groups.append(tuple(seen))
        for t in seen:
            if t in group_of:
                if canonical[t] != seen[0]:
                    conflicts += 1
                continue
            group_of[t] = gid
            canonical[t] = seen[0]
    if not groups:
        raise KgtoolError(f"{path}: no alias groups (empty file)")
    return AliasTable(tuple(groups), canonical, group_of, conflicts, str(path))
