"""Typical object sizes and heights, for the built-in generator and for sources without bounding boxes.

``DEFAULT_SIZES[type] = (x, y, z)`` extents in metres of a typical instance, as it usually stands (x is the
width along a wall it is placed against, z its depth). The values are medians measured by kgtool on
AI2-THOR's default-layout metadata (axis-aligned boxes of 10 iTHOR scenes, ai2thor 5.x) where the type occurs
there, rounded, and typical iTHOR sizes otherwise. Users override them with a JSON file
``{"Type": [x, y, z]}`` (``kgtool scenes import --sizes FILE``).
"""

from __future__ import annotations

from pathlib import Path

from kgtool.errors import KgtoolError
from kgtool.jsonio import read_json

DEFAULT_SIZES: dict[str, tuple[float, float, float]] = {
    # furniture and fixtures
    "ArmChair": (0.76, 0.82, 0.73), "Bathtub": (1.60, 0.57, 0.75), "Bed": (1.50, 0.65, 2.10),
    "Blinds": (0.90, 1.00, 0.06), "Cabinet": (0.50, 0.73, 0.50), "Cart": (0.50, 0.90, 0.40),
    "Chair": (0.50, 0.97, 0.55), "CoffeeMachine": (0.30, 0.43, 0.35), "CounterTop": (1.50, 0.04, 0.60),
    "Curtains": (1.40, 1.40, 0.10), "Desk": (1.30, 0.76, 0.65), "Drawer": (0.45, 0.15, 0.45),
    "Dresser": (1.10, 0.85, 0.50), "FloorLamp": (0.45, 1.70, 0.45), "Footstool": (0.30, 0.30, 0.30),
    "Fridge": (0.80, 1.83, 0.80), "GarbageCan": (0.35, 0.50, 0.35), "HousePlant": (0.32, 0.60, 0.31),
    "LightSwitch": (0.10, 0.14, 0.03), "Microwave": (0.52, 0.32, 0.40), "Mirror": (0.70, 0.85, 0.04),
    "NightStand": (0.50, 0.60, 0.45), "Ottoman": (0.60, 0.45, 0.60), "Painting": (0.90, 0.70, 0.05),
    "Poster": (0.55, 0.75, 0.02), "Safe": (0.45, 0.45, 0.45), "Shelf": (0.80, 0.03, 0.32),
    "ShowerDoor": (0.90, 1.90, 0.05), "ShowerGlass": (0.90, 1.85, 0.05), "Sink": (0.60, 0.18, 0.50),
    "SinkBasin": (0.42, 0.14, 0.36), "Sofa": (2.10, 0.90, 0.95), "StoveBurner": (0.22, 0.02, 0.22),
    "StoveKnob": (0.06, 0.06, 0.04), "TableTop": (1.10, 0.76, 0.85), "Television": (1.00, 0.62, 0.12),
    "Toilet": (0.45, 0.80, 0.70), "TowelHolder": (0.50, 0.05, 0.10), "Window": (1.00, 1.20, 0.06),
    "Lamp": (0.30, 0.55, 0.30), "DeskLamp": (0.28, 0.50, 0.28), "Toaster": (0.27, 0.21, 0.35),
    # small objects
    "AlarmClock": (0.20, 0.12, 0.10), "Apple": (0.09, 0.10, 0.09), "BaseballBat": (0.08, 0.85, 0.08),
    "BasketBall": (0.24, 0.24, 0.24), "Book": (0.24, 0.04, 0.30), "Boots": (0.29, 0.52, 0.26),
    "Bowl": (0.20, 0.08, 0.20), "Box": (0.40, 0.25, 0.38), "Bread": (0.21, 0.14, 0.28),
    "ButterKnife": (0.20, 0.01, 0.03), "CD": (0.12, 0.01, 0.12), "Candle": (0.07, 0.12, 0.07),
    "CellPhone": (0.08, 0.01, 0.16), "Cloth": (0.20, 0.04, 0.22), "CreditCard": (0.09, 0.01, 0.06),
    "Cup": (0.09, 0.12, 0.09), "DishSponge": (0.11, 0.03, 0.07), "Egg": (0.05, 0.07, 0.05),
    "Fork": (0.03, 0.02, 0.20), "Glassbottle": (0.08, 0.28, 0.08), "HandTowel": (0.35, 0.40, 0.05),
    "Kettle": (0.20, 0.20, 0.21), "KeyChain": (0.10, 0.01, 0.08), "Knife": (0.03, 0.02, 0.30),
    "Ladle": (0.09, 0.06, 0.30), "Laptop": (0.38, 0.25, 0.30), "Lettuce": (0.19, 0.18, 0.20),
    "Mug": (0.11, 0.10, 0.09), "Newspaper": (0.38, 0.03, 0.26), "Pan": (0.27, 0.06, 0.45),
    "PaperTowelRoll": (0.12, 0.27, 0.12), "Pen": (0.02, 0.02, 0.15), "Pencil": (0.01, 0.01, 0.17),
    "PepperShaker": (0.05, 0.10, 0.05), "Pillow": (0.55, 0.15, 0.40), "Plate": (0.26, 0.02, 0.26),
    "Plunger": (0.15, 0.50, 0.15), "Pot": (0.31, 0.16, 0.28), "Potato": (0.10, 0.08, 0.10),
    "RemoteControl": (0.05, 0.02, 0.18), "SaltShaker": (0.05, 0.10, 0.05), "ScrubBrush": (0.13, 0.40, 0.13),
    "SoapBar": (0.08, 0.03, 0.06), "SoapBottle": (0.09, 0.20, 0.09), "Spatula": (0.07, 0.02, 0.30),
    "Spoon": (0.04, 0.02, 0.16), "SprayBottle": (0.10, 0.25, 0.07), "Statue": (0.15, 0.25, 0.15),
    "TeddyBear": (0.40, 0.40, 0.35), "TennisRacket": (0.30, 0.65, 0.06), "TissueBox": (0.22, 0.12, 0.12),
    "ToiletPaper": (0.11, 0.11, 0.11), "ToiletPaperRoll": (0.11, 0.11, 0.11), "Tomato": (0.10, 0.08, 0.10),
    "Towel": (0.45, 0.60, 0.05), "Vase": (0.16, 0.25, 0.16), "Watch": (0.06, 0.02, 0.06),
    "WateringCan": (0.40, 0.30, 0.15), "WineBottle": (0.08, 0.32, 0.08),
}


def load_size_table(path: Path | str | None) -> dict[str, tuple[float, float, float]]:
    """The default size table, updated from a JSON file ``{"Type": [x, y, z]}`` when one is given."""
    table = dict(DEFAULT_SIZES)
    if path is None:
        return table
    path = Path(path)
    data = read_json(path, "size table")
    if not isinstance(data, dict):
        raise KgtoolError(f"{path}: a size table is a JSON object {{\"Type\": [x, y, z]}}")
    for t, v in data.items():
        try:
            x, y, z = (float(a) for a in v)
            if not all(s > 0 and s < 100 for s in (x, y, z)):
                raise ValueError
        except (TypeError, ValueError):
            raise KgtoolError(f"{path}: size of {t!r} must be three positive numbers, got {v!r}") from None
        table[t] = (x, y, z)
    return table
