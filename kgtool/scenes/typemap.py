"""Mapping object type names of other AI2-THOR versions onto the vocabulary (MJOLNIR's v1 names).

AI2-THOR renamed and split types between versions: v1.0 (the paper's data) has ``TableTop``, ``NightStand``,
``ToiletPaperRoll``; v2+ (ALFRED, later metadata) has ``DiningTable``, ``CoffeeTable``, ``SideTable``,
``TVStand``, ``HandTowelHolder``... The default table below maps the later names onto the vocabulary:

* a vocabulary type maps to itself;
* ``"room:Type"`` entries apply in one room type only (``bedroom:SideTable -> NightStand``: the night stands
  of v1 bedrooms are side tables later; elsewhere a side table is a ``TableTop``);
* a type mapped to ``None`` is dropped on purpose (room fixtures with no vocabulary node, e.g. ``Faucet``,
  ``Floor``); any other type outside the vocabulary is dropped and *reported* by the importer.

Users override or extend the table with a JSON file ``{"Type": "VocabType" | null, "room:Type": ...}``
(``kgtool scenes import --type-map FILE``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from kgtool.errors import KgtoolError
from kgtool.jsonio import read_json
from kgtool.vocab import DEFAULT_VOCABULARY, Vocabulary

DEFAULT_TYPE_MAP: dict[str, str | None] = {
    "DiningTable": "TableTop", "CoffeeTable": "TableTop", "SideTable": "TableTop", "TVStand": "TableTop",
    "bedroom:SideTable": "NightStand", "ShelvingUnit": "Shelf", "HandTowelHolder": "TowelHolder",
    "ToiletPaperHanger": None, "BathtubBasin": "Bathtub", "Stool": "Footstool",
    "ShowerCurtain": "Curtains", "Bottle": "Glassbottle", "PaperTowel": "PaperTowelRoll",
    "Desktop": None, "Floor": None, "Faucet": None, "ShowerHead": None, "LaundryHamper": None,
    "LaundryHamperLid": None, "RoomDecor": None, "Dumbbell": None, "AluminumFoil": None, "GarbageBag": None,
    "Wall": None, "Ceiling": None, "Doorway": None, "Doorframe": None, "StoveBase": None,
}


@dataclass
class TypeMapper:
    """Maps source type names to vocabulary types and counts what it could not map."""

    table: dict[str, str | None] = field(default_factory=lambda: dict(DEFAULT_TYPE_MAP))
    vocabulary: Vocabulary = DEFAULT_VOCABULARY
    unmapped: dict[str, int] = field(default_factory=dict)  # types outside the vocabulary and the table
    dropped: dict[str, int] = field(default_factory=dict)  # types the table maps to None

    def __call__(self, source_type: str, room: str | None = None) -> str | None:
        if room is not None and f"{room}:{source_type}" in self.table:
            target = self.table[f"{room}:{source_type}"]
        elif source_type in self.table:
            target = self.table[source_type]
        elif source_type in self.vocabulary:
            return source_type
        else:
            self.unmapped[source_type] = self.unmapped.get(source_type, 0) + 1
            return None
        if target is None:
            self.dropped[source_type] = self.dropped.get(source_type, 0) + 1
            return None
        if target not in self.vocabulary:
            raise KgtoolError(f"type map: {source_type!r} maps to {target!r}, which is not in the vocabulary")
        return target


def load_type_map(path: Path | str | None) -> dict[str, str | None]:
    """The default table updated from a user JSON file (entries there win)."""
    table = dict(DEFAULT_TYPE_MAP)
    if path is None:
        return table
    path = Path(path)
    data = read_json(path, "type map")
    if not isinstance(data, dict) or not all(isinstance(k, str) and (v is None or isinstance(v, str))
                                             for k, v in data.items()):
        raise KgtoolError(f"{path}: a type map is a JSON object {{\"SourceType\": \"VocabType\" or null}}")
    for k, v in data.items():
        if v is not None and v not in DEFAULT_VOCABULARY:
            raise KgtoolError(f"{path}: {k!r} maps to {v!r}, which is not in the vocabulary")
    table.update(data)
    return table
