"""The built-in generator's living-room recipe."""

from __future__ import annotations

from kgtool.scenes.furniture import chairs, with_drawers
from kgtool.scenes.layout import Layout


def living_room(L: Layout) -> None:
    """The living-room recipe: sofa, armchair, tables and chairs, television, dressers and shelves, then the small
    objects."""
    tv_wall = _sofa_and_coffee_table(L)
    _dresser_and_television(L, tv_wall)
    _seats_and_tables(L)
    _lamps_shelves_wall_things(L)
    _small_objects(L)


def _sofa_and_coffee_table(L: Layout) -> str | None:
    """The sofa, and most of the time a coffee table in front of it; gives the wall opposite the sofa (None
    without a sofa)."""
    sofa = L.against_wall("Sofa")
    tv_wall = None
    if sofa is not None:
        s, wall = sofa
        L.surface_of(s, {"sofa"}, y=s.center[1] - 0.05, inset=0.12)
        tv_wall = {"N": "S", "S": "N", "E": "W", "W": "E"}[wall]
        if L.chance(0.85):
            ia, ib = L.inward(wall)
            w, h, d = L.jitter("TableTop")
            h = 0.45
            if wall in "EW":
                w, d = d, w
            px = s.center[0] + ia * (s.size[0] / 2 + 0.55 + w / 2)
            pz = s.center[2] + ib * (s.size[2] / 2 + 0.55 + d / 2)
            rect = (px - w / 2, px + w / 2, pz - d / 2, pz + d / 2)
            if L.free(rect, gap=0.3):
                L.blocks.append(rect)
                ct = L.add("TableTop", (px, h / 2, pz), (w, h, d))
                L.surface_of(ct, {"coffee_table", "table"})
    return tv_wall


def _dresser_and_television(L: Layout, tv_wall: str | None) -> None:
    """The television on a dresser (drawers) or on the wall, opposite the sofa when possible."""
    walls = tv_wall or "NSEW"
    dr = L.against_wall("Dresser", (L.rng.uniform(1.0, 1.6), L.rng.uniform(0.5, 0.75), 0.5), walls=walls)
    if dr is None:
        dr = L.against_wall("Dresser", (L.rng.uniform(1.0, 1.4), 0.6, 0.5))
    if dr is not None:
        d = dr[0]
        L.surface_of(d, {"dresser"})
        with_drawers(L, d, int(L.rng.integers(1, 3)), dr[1])
        if L.chance(0.9) and L.put("Television", ["dresser"]) is None:
            L.mount("Television", 1.45, walls=dr[1])
    elif L.chance(0.9):
        L.mount("Television", 1.3, walls=walls)


def _seats_and_tables(L: Layout) -> None:
    """Armchairs, side tables (with a drawer most of the time), perhaps a table with chairs."""
    for _ in range(int(L.rng.integers(1, 3))):
        if L.chance(0.7):
            a = L.in_room("ArmChair", margin=0.5) if L.chance(0.5) else (L.against_wall("ArmChair") or (None,))[0]
            if a is not None:
                L.surface_of(a, {"armchair"}, y=a.center[1] - 0.1, inset=0.15)
    # side tables (with a drawer most of the time)
    for _ in range(int(L.rng.integers(1, 3))):
        st = L.against_wall("TableTop", (0.6, 0.65, 0.5))
        if st is not None:
            L.surface_of(st[0], {"side_table", "table"})
            if L.chance(0.75):
                with_drawers(L, st[0], 1, st[1])
    if L.chance(0.4):
        t = L.in_room("TableTop", margin=0.75)
        if t is not None:
            L.surface_of(t, {"table"})
            chairs(L, t, int(L.rng.integers(2, 5)))


def _lamps_shelves_wall_things(L: Layout) -> None:
    """Floor lamps, two shelves one above the other, paintings, window, curtains, switch and the floor extras."""
    for _ in range(int(L.rng.integers(1, 3))):
        if L.chance(0.75):
            L.against_wall("FloorLamp", gap=0.1)
    if L.chance(0.75):
        base = L.rng.uniform(0.6, 0.9)
        along_wall = "NSEW"[int(L.rng.integers(4))]
        s0 = L.mount("Shelf", base, walls=along_wall)
        if s0 is not None:
            L.surface_of(s0, {"shelf"}, height_limit=0.35)
            a = s0.center[0] if along_wall in "NS" else s0.center[2]
            s1 = L.mount("Shelf", base + 0.4, s0.size if along_wall in "NS" else (s0.size[2], s0.size[1], s0.size[0]),
                         wall=along_wall, along=a)
            if s1 is not None:
                L.surface_of(s1, {"shelf"}, height_limit=0.35)
    for _ in range(int(L.rng.integers(1, 4))):
        L.mount("Painting", L.rng.uniform(1.5, 1.8))
    if L.chance(0.9):
        L.mount("Window", 1.5)
    if L.chance(0.25):
        L.mount("Curtains", 1.5)
    L.mount("LightSwitch", 1.25)
    L.against_wall("GarbageCan")
    if L.chance(0.7):
        L.against_wall("HousePlant", (0.4, 0.9, 0.4))
    if L.chance(0.15):
        L.in_room("Ottoman", margin=0.5)
    if L.chance(0.3):
        L.against_wall("Chair")


def _small_objects(L: Layout) -> None:
    """The small objects on their surfaces, then what goes in the drawers."""
    for t, p, tags in (
        ("Laptop", 0.95, ["coffee_table", "table", "sofa", "dresser"]),
        ("RemoteControl", 0.95, ["sofa", "coffee_table", "armchair", "table"]),
        ("Vase", 0.9, ["shelf", "table", "dresser", "side_table"]),
        ("Pillow", 0.95, ["sofa", "armchair"]), ("Pillow", 0.5, ["sofa"]),
        ("KeyChain", 0.9, ["table", "dresser", "shelf", "sofa"]), ("CreditCard", 0.9, ["table", "dresser", "sofa"]),
        ("Box", 0.8, ["table", "dresser", "shelf"]), ("Statue", 0.8, ["shelf", "table", "dresser"]),
        ("Newspaper", 0.5, ["coffee_table", "sofa", "table"]), ("Watch", 0.45, ["table", "dresser", "shelf"]),
        ("WateringCan", 0.35, ["table", "shelf"]), ("TissueBox", 0.3, ["table", "dresser", "shelf"]),
        ("Book", 0.3, ["shelf", "table"]), ("CellPhone", 0.3, ["table", "sofa"]),
        ("Candle", 0.2, ["table", "shelf"]), ("Plate", 0.25, ["table"]), ("Bowl", 0.15, ["table"]),
        ("Lamp", 0.2, ["side_table"]), ("DeskLamp", 0.2, ["side_table", "dresser"]),
        ("Pen", 0.1, ["table"]), ("Pencil", 0.1, ["table"]), ("Mug", 0.1, ["table"]),
    ):
        if L.chance(p):
            L.put(t, tags)
    for t in ("CreditCard", "KeyChain", "RemoteControl", "CD"):
        if L.chance(0.15):
            L.put(t, ["drawer_in"])
