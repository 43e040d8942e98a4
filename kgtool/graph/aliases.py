"""Visual Genome's alias files (``object_alias.txt``, ``relationship_alias.txt`` / ``predicate_alias.txt``).

Format (VG's own): one alias group per line, terms separated by commas, the first term canonical::

    television,televisions
    near,next to

Read as VG's own scene-graph preprocessing reads them (``make_alias_dict`` in the scene-graph-TF release
these files come from): each term maps to the line's first term, or to that term's target when an earlier
line already aliased it; a term listed on several lines takes the last line's target (the real files have a
few: ``glasses``, ``stripes``), and such re-assignments are counted as ``conflicts``. Targets are resolved
transitively. Terms are normalised like VG names (:func:`kgtool.graph.words.normalise`) before use.
``groups`` are the resulting classes: a target and every term that maps to it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from kgtool.errors import KgtoolError
from kgtool.graph.words import normalise


@dataclass(frozen=True)
class AliasTable:
    """Alias classes; ``canonical[term]`` is the term's target (its class's canonical term)."""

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
        text = raw.decode("utf-8-sig")  # -sig: a byte-order mark is not part of the first term
    except UnicodeDecodeError as exc:
        bad_line = raw[: exc.start].count(b"\n") + 1
        raise KgtoolError(f"{path}: not UTF-8 text (invalid byte at offset {exc.start}, line {bad_line})") from None
    if "\0" in text:
        raise KgtoolError(f"{path}: binary data, not an alias file of comma-separated groups")
    canonical: dict[str, str] = {}
    n_groups = 0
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
        n_groups += 1
        # VG's own reading (make_alias_dict of the scene-graph release the files come from): the target is
        # the first term, or that term's target when an earlier line already aliased it; later lines win.
        target = canonical.get(terms[0], terms[0])
        for t in terms:
            if t in canonical and canonical[t] != target:
                conflicts += 1
            canonical[t] = target
    # every term resolves to a final target (a later line may have re-aliased an earlier target)
    for t in list(canonical):
        seen = {t}
        c = canonical[t]
        while c in canonical and canonical[c] != c and c not in seen:
            seen.add(c)
            c = canonical[c]
        canonical[t] = c
    members: dict[str, list[str]] = {}
    for t, c in canonical.items():
        members.setdefault(c, [c] if c != t else [])
        if t not in members[c]:
            members[c].append(t)
    groups = [tuple(m) for m in members.values()]
    group_of = {t: i for i, g in enumerate(groups) for t in g}
    if not n_groups:
        raise KgtoolError(f"{path}: no alias groups (empty file)")
    return AliasTable(tuple(groups), canonical, group_of, conflicts, str(path))
