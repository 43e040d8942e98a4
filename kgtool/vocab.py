"""The object vocabulary and the room definitions of MJOLNIR, as code.

The default vocabulary is the 101 knowledge-graph node types of MJOLNIR in MJOLNIR's node order. The room
types carry their iTHOR floorplan numbers, their splits and the paper's target and parent lists (Appendix C).

Users of other environments supply their own vocabulary (``.txt`` one type per line, or ``.json`` list) and
their own rooms (``.json`` or ``.toml``, see :func:`load_rooms`).
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from kgtool.errors import KgtoolError
from kgtool.jsonio import read_text, rule_lines

MJOLNIR_OBJECT_TYPES: tuple[str, ...] = (
    "AlarmClock", "Apple", "ArmChair", "BaseballBat", "BasketBall", "Bathtub", "Bed", "Blinds", "Book",
    "Boots", "Bowl", "Box", "Bread", "ButterKnife", "CD", "Cabinet", "Candle", "Cart", "CellPhone", "Chair",
    "Cloth", "CoffeeMachine", "CounterTop", "CreditCard", "Cup", "Curtains", "Desk", "DeskLamp", "DishSponge",
    "Drawer", "Dresser", "Egg", "FloorLamp", "Footstool", "Fork", "Fridge", "GarbageCan", "Glassbottle",
    "HandTowel", "HousePlant", "Kettle", "KeyChain", "Knife", "Ladle", "Lamp", "Laptop", "Lettuce",
    "LightSwitch", "Microwave", "Mirror", "Mug", "Newspaper", "NightStand", "Ottoman", "Painting", "Pan",
    "PaperTowelRoll", "Pen", "Pencil", "PepperShaker", "Pillow", "Plate", "Plunger", "Poster", "Pot", "Potato",
    "RemoteControl", "Safe", "SaltShaker", "ScrubBrush", "Shelf", "ShowerDoor", "ShowerGlass", "Sink",
    "SinkBasin", "SoapBar", "SoapBottle", "Sofa", "Spatula", "Spoon", "SprayBottle", "Statue", "StoveBurner",
    "StoveKnob", "TableTop", "TeddyBear", "Television", "TennisRacket", "TissueBox", "Toaster", "Toilet",
    "ToiletPaper", "ToiletPaperRoll", "Tomato", "Towel", "TowelHolder", "Vase", "Watch", "WateringCan",
    "Window", "WineBottle",
)


@dataclass(frozen=True)
class Vocabulary:
    """An ordered list of object types; the order is the knowledge graph's node order."""

    types: tuple[str, ...]
    source: str = "builtin:mjolnir-101"

    def __post_init__(self) -> None:
        seen: set[str] = set()
        for t in self.types:
            if t in seen:
                raise KgtoolError(f"vocabulary {self.source}: type {t!r} is listed twice")
            seen.add(t)
        if not self.types:
            raise KgtoolError(f"vocabulary {self.source}: no types")

    def __len__(self) -> int:
        return len(self.types)

    def __iter__(self):
        return iter(self.types)

    def __contains__(self, item: object) -> bool:
        return item in self._index

    def index(self, object_type: str) -> int:
        """Node index of a type; a clear error for a type outside the vocabulary."""
        try:
            return self._index[object_type]
        except KeyError:
            raise KgtoolError(f"{object_type!r} is not in the vocabulary ({self.source})") from None

    @property
    def _index(self) -> dict[str, int]:
        cached = self.__dict__.get("_index_cache")
        if cached is None:
            cached = {t: i for i, t in enumerate(self.types)}
            object.__setattr__(self, "_index_cache", cached)
        return cached


DEFAULT_VOCABULARY = Vocabulary(MJOLNIR_OBJECT_TYPES)


def load_vocabulary(path: Path | str | None) -> Vocabulary:
    """Read a vocabulary file (``.txt``: one type per line, ``#`` comments; ``.json``: a list of strings).

    ``None`` gives the default 101-type MJOLNIR vocabulary.
    """
    if path is None:
        return DEFAULT_VOCABULARY

    path = Path(path)
    suffix = path.suffix.lower()
    text = read_text(path, "vocabulary file")
    if suffix == ".txt":
        types = [line for _, line in rule_lines(text)]
    elif suffix == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise KgtoolError(f"{path}: invalid JSON at line {exc.lineno}: {exc.msg}") from None
        if not isinstance(data, list) or not all(isinstance(t, str) for t in data):
            raise KgtoolError(f"{path}: a JSON vocabulary must be a list of type names")
        types = [t.strip() for t in data]
    else:
        raise KgtoolError(f"{path}: unknown vocabulary format {suffix or '(none)'!r}; use .txt or .json")
    for lineno, t in enumerate(types, 1):
        if any(c.isspace() for c in t):
            raise KgtoolError(f"{path}: type {t!r} (entry {lineno}) contains whitespace")
    return Vocabulary(tuple(types), source=str(path))


@dataclass(frozen=True)
class RoomType:
    """One room type: its floorplans, their splits, and the paper's targets and parents."""

    name: str
    floorplans: tuple[int, ...]
    train: tuple[int, ...]
    val: tuple[int, ...]
    test: tuple[int, ...]
    targets: tuple[str, ...]
    parents: tuple[str, ...]
    aliases: tuple[str, ...] = field(default=())

    def split(self, which: str) -> tuple[int, ...]:
        """Floorplan numbers of a split: ``train``, ``val``, ``test``, ``all``, or ``rl-train``.

        ``train`` is the paper's training set (the first 20), used for M. ``val`` is the last 4 of those; RL
        training (``rl-train``) leaves them out so that checkpoints are chosen on floorplans the agent never
        trained on and never on the test set.
        """
        if which == "train":
            return self.train
        if which == "val":
            return self.val
        if which == "test":
            return self.test
        if which == "all":
            return self.floorplans
        if which == "rl-train":
            return tuple(f for f in self.train if f not in self.val)
        raise KgtoolError(f"unknown split {which!r}; use train, val, test, rl-train or all")


def _room(name: str, first: int, targets: tuple[str, ...], parents: tuple[str, ...], aliases=()) -> RoomType:
    plans = tuple(range(first, first + 30))
    return RoomType(name, plans, plans[:20], plans[16:20], plans[20:], targets, parents, tuple(aliases))


DEFAULT_ROOMS: dict[str, RoomType] = {
    r.name: r
    for r in (
        _room(
            "kitchen", 1,
            ("Toaster", "Spatula", "Bread", "Mug", "CoffeeMachine", "Apple"),
            ("Fridge", "StoveBurner", "Microwave", "TableTop", "Sink", "CounterTop", "Shelf"),
            aliases=("kitchens",),
        ),
        _room(
            "living_room", 201,
            ("Painting", "Laptop", "Television", "RemoteControl", "Vase", "ArmChair"),
            ("Drawer", "Shelf", "TableTop", "Sofa", "FloorLamp"),
            aliases=("living-room", "livingroom", "living_rooms"),
        ),
        _room(
            "bedroom", 301,
            ("Blinds", "DeskLamp", "Pillow", "AlarmClock", "CD"),
            ("Shelf", "Dresser", "NightStand", "Drawer", "Desk", "Bed"),
            aliases=("bedrooms",),
        ),
        _room(
            "bathroom", 401,
            ("Mirror", "ToiletPaper", "SoapBar", "Towel", "SprayBottle"),
            ("CounterTop", "Cabinet", "Drawer", "ShowerDoor", "Toilet", "Bathtub"),
            aliases=("bathrooms",),
        ),
    )
}


TARGET_SPLITS: dict[str, tuple[str, ...]] = {
    "ssnet-18-4": ("Toaster", "Laptop", "Pillow", "ToiletPaper"),
    "ssnet-14-8": ("Apple", "Toaster", "Television", "Laptop", "AlarmClock", "Pillow", "ToiletPaper", "Mirror"),
}
"""Named zero-shot splits of the 22 targets: the unseen types of SSNet's 18/4 and 14/8 splits (ICRA 2023; CIRN,
TDANet and AION reuse them). ``--holdout-targets`` and ``episodes --targets`` accept a name in place of types."""


def expand_target_splits(names: Sequence[str]) -> tuple[str, ...]:
    """``names`` with each split name of :data:`TARGET_SPLITS` replaced by its types (each type once, in order)."""
    out: list[str] = []
    for name in names:
        for t in TARGET_SPLITS.get(name, (name,)):
            if t not in out:
                out.append(t)
    return tuple(out)


def room_by_name(name: str, rooms: dict[str, RoomType] | None = None) -> RoomType:
    """Look a room type up by name or alias (``living-room`` and ``living_room`` are one room)."""
    rooms = DEFAULT_ROOMS if rooms is None else rooms
    key = name.strip().lower().replace("-", "_").replace(" ", "_")
    for room in rooms.values():
        if key == room.name or key in {a.replace("-", "_") for a in room.aliases}:
            return room
    raise KgtoolError(f"unknown room type {name!r}; known: {', '.join(rooms)}")


def room_of_floorplan(floorplan: int | str, rooms: dict[str, RoomType] | None = None) -> RoomType:
    """The room type a floorplan number (or ``FloorPlanN`` id) belongs to."""
    number = floorplan_number(floorplan)
    rooms = DEFAULT_ROOMS if rooms is None else rooms
    for room in rooms.values():
        if number in room.floorplans:
            return room
    raise KgtoolError(f"floorplan {floorplan} belongs to no known room type")


def floorplan_number(floorplan: int | str) -> int:
    """``FloorPlan12`` -> 12, ``12`` -> 12; a clear error otherwise."""
    if isinstance(floorplan, int):
        return floorplan
    text = str(floorplan).strip()
    if text.startswith("FloorPlan"):
        text = text[len("FloorPlan"):]
    text = text.removesuffix("_physics")
    if not text.isdigit():
        raise KgtoolError(f"{floorplan!r} is not a floorplan id (expected FloorPlan<N> or a number)")
    return int(text)


def parse_name_list(text: str | None) -> tuple[str, ...] | None:
    """A comma-separated list given on the command line (``"Mug, CD,"`` -> ``("Mug", "CD")``): each item
    stripped, empty ones dropped; None (the option not given) stays None."""
    if text is None:
        return None
    return tuple(n.strip() for n in text.split(",") if n.strip())


def parse_floorplan_list(text: str, label: str = "--floorplans", known_only: bool = True) -> tuple[int, ...]:
    """``"1-5,201,FloorPlan301"`` -> (1, 2, 3, 4, 5, 201, 301), in the order given, without repeats.

    With ``known_only`` every number must belong to one of the default room types.
    """
    out: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        if "-" in part and not part.startswith("-"):
            a, _, b = part.partition("-")
            lo, hi = floorplan_number(a.strip()), floorplan_number(b.strip())
            if hi < lo:
                raise KgtoolError(f"{label}: range {part!r} runs backwards")
            nums = list(range(lo, hi + 1))
        else:
            nums = [floorplan_number(part)]
        for n in nums:
            if known_only:
                room_of_floorplan(n)
            if n not in out:
                out.append(n)
    if not out:
        raise KgtoolError(f"{label}: no floorplan given")
    return tuple(out)


def format_ranges(numbers) -> str:
    """(1, 2, 3, 5, 7, 8) -> ``"1-3, 5, 7-8"``; ``"none"`` for no numbers."""
    nums = sorted(numbers)
    parts, i = [], 0
    while i < len(nums):
        j = i
        while j + 1 < len(nums) and nums[j + 1] == nums[j] + 1:
            j += 1
        parts.append(f"{nums[i]}" if i == j else f"{nums[i]}-{nums[j]}")
        i = j + 1
    return ", ".join(parts) or "none"


def floorplan_id(number: int) -> str:
    """AI2-THOR's name of a floorplan, ``12`` -> ``FloorPlan12`` (the inverse of :func:`floorplan_number`): a
    scene id, a folder or file name of the SAVN and ALFRED layouts, and how messages name a floorplan."""
    return f"FloorPlan{number}"


def load_rooms(path: Path | str | None) -> dict[str, RoomType]:
    """Read room definitions from ``.json`` or ``.toml``; ``None`` gives the paper's four rooms.

    Layout: ``{room: {"floorplans": [..], "train": [..], "val": [..], "test": [..], "targets": [..],
    "parents": [..]}}``. ``train`` defaults to the first two thirds of ``floorplans``, ``test`` to the rest,
    ``val`` to the last fifth of ``train``.
    """
    if path is None:
        return DEFAULT_ROOMS
    path = Path(path)
    if not path.is_file():
        raise KgtoolError(f"{path}: rooms file not found")

    try:
        if path.suffix.lower() == ".json":
            data = json.loads(read_text(path, "rooms file"))
        elif path.suffix.lower() == ".toml":
            data = tomllib.loads(read_text(path, "rooms file"))
        else:
            raise KgtoolError(f"{path}: unknown rooms format {path.suffix!r}; use .json or .toml")
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise KgtoolError(f"{path}: cannot parse rooms file: {exc}") from None
    if not isinstance(data, dict) or not data:
        raise KgtoolError(f"{path}: expected a mapping of room name to room definition")
    rooms: dict[str, RoomType] = {}
    for name, spec in data.items():
        try:
            plans = tuple(int(x) for x in spec["floorplans"])
            n_train = spec.get("train")
            train = tuple(int(x) for x in n_train) if n_train else plans[: (2 * len(plans)) // 3]
            test = tuple(int(x) for x in spec.get("test") or [p for p in plans if p not in train])
            val = tuple(int(x) for x in spec.get("val") or train[len(train) - max(1, len(train) // 5):])
            rooms[name] = RoomType(
                name, plans, train, val, test,
                tuple(spec.get("targets", ())), tuple(spec.get("parents", ())),
            )
        except (KeyError, TypeError, ValueError, OverflowError) as exc:  # int(inf): OverflowError
            raise KgtoolError(f"{path}: room {name!r} is malformed ({exc})") from None
    return rooms
