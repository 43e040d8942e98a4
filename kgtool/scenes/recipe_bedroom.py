"""The built-in generator's bedroom recipe."""

from __future__ import annotations

from kgtool.scenes.furniture import with_drawers
from kgtool.scenes.layout import Layout


def bedroom(L: Layout) -> None:
    """The bedroom recipe: bed, night stands, dresser, desk and shelves, then the small objects."""
    _bed_and_night_stands(L)
    _desk(L)
    _dresser_and_shelves(L)
    _windows_and_wall_things(L)
    _small_objects(L)


def _bed_and_night_stands(L: Layout) -> None:
    """The bed against a wall, with one or two night stands beside its head."""
    bed = L.against_wall("Bed", gap=0.1)
    if bed is not None:
        b, wall = bed
        L.surface_of(b, {"bed"}, inset=0.15)
        # night stands beside the head of the bed
        lo_, hi_ = (b.center[0] - b.size[0] / 2, b.center[0] + b.size[0] / 2) if wall in "NS" else \
            (b.center[2] - b.size[2] / 2, b.center[2] + b.size[2] / 2)
        for side in ([lo_ - 0.3, hi_ + 0.3] if L.chance(0.6) else [lo_ - 0.3 if L.chance(0.5) else hi_ + 0.3]):
            ns = L.against_wall("NightStand", walls=wall, along=side, tries=1, gap=0.02)
            if ns is not None:
                L.surface_of(ns[0], {"nightstand"})
                with_drawers(L, ns[0], 1 if L.chance(0.7) else 2, wall)


def _desk(L: Layout) -> None:
    """Perhaps a desk, with drawers and a chair pulled up to it."""
    if L.chance(0.8):
        dk = L.against_wall("Desk", tries=80)
        if dk is not None:
            L.surface_of(dk[0], {"desk"})
            if L.chance(0.6):
                with_drawers(L, dk[0], 1, dk[1])
            if L.chance(0.7):
                c = dk[0]
                ia, ib = L.inward(dk[1])
                w, h, d = L.jitter("Chair", 0.08)
                px = c.center[0] + ia * (c.size[0] / 2 + d / 2 - 0.1)
                pz = c.center[2] + ib * (c.size[2] / 2 + d / 2 - 0.1)
                rect = (px - w / 2, px + w / 2, pz - d / 2, pz + d / 2)
                L.blocks.append(rect)
                L.add("Chair", (px, h / 2, pz), (w, h, d))


def _dresser_and_shelves(L: Layout) -> None:
    """Perhaps a dresser with two or three drawers, and one or two shelves."""
    if L.chance(0.8):
        dr = L.against_wall("Dresser", tries=80)
        if dr is not None:
            L.surface_of(dr[0], {"dresser"})
            with_drawers(L, dr[0], int(L.rng.integers(2, 4)), dr[1])
    if L.chance(0.8):
        for k in range(int(L.rng.integers(1, 3))):
            s = L.mount("Shelf", 0.8 + 0.4 * k)
            if s is not None:
                L.surface_of(s, {"shelf"}, height_limit=0.35)


def _windows_and_wall_things(L: Layout) -> None:
    """Windows with blinds, mirror, light switch, garbage can, pictures, an armchair and a safe."""
    for _ in range(int(L.rng.integers(1, 3))):
        window = L.mount("Window", 1.45)
        if window is not None and L.chance(0.9):
            wall = L.last_wall
            along = window.center[0] if wall in "NS" else window.center[2]
            width = window.size[0] if wall in "NS" else window.size[2]
            L.mounted[wall].pop()  # the blinds hang in front of the window's top
            L.mount("Blinds", 1.45 + window.size[1] / 2 - 0.2, (width + 0.05, 0.4, 0.08), wall=wall, along=along)
    if L.chance(0.8):
        L.mount("Mirror", 1.4)
    L.mount("LightSwitch", 1.25)
    L.against_wall("GarbageCan")
    if L.chance(0.4):
        L.mount("Painting", 1.7)
    if L.chance(0.2):
        L.mount("Poster", 1.6)
    if L.chance(0.2):
        L.against_wall("ArmChair")
    if L.chance(0.15):
        L.against_wall("Safe")


def _small_objects(L: Layout) -> None:
    """The small objects on their surfaces, the sports things on the floor, and what goes in the drawers."""
    for t, p, tags in (
        ("Pillow", 0.97, ["bed"]), ("Pillow", 0.5, ["bed"]),
        ("AlarmClock", 0.95, ["nightstand", "desk", "dresser", "shelf"]),
        ("DeskLamp", 0.85, ["desk", "nightstand", "dresser"]),
        ("CD", 0.95, ["desk", "shelf", "dresser", "nightstand"]),
        ("Book", 0.95, ["bed", "desk", "shelf", "nightstand"]), ("Laptop", 0.9, ["bed", "desk", "dresser"]),
        ("CellPhone", 0.9, ["bed", "desk", "nightstand", "dresser"]),
        ("KeyChain", 0.85, ["dresser", "desk", "nightstand", "shelf"]),
        ("CreditCard", 0.85, ["desk", "dresser", "nightstand", "shelf"]),
        ("Pen", 0.8, ["desk", "shelf", "dresser"]), ("Pencil", 0.8, ["desk", "shelf", "dresser"]),
        ("Mug", 0.5, ["desk", "shelf", "nightstand"]), ("Bowl", 0.35, ["desk", "shelf"]),
        ("TeddyBear", 0.3, ["bed"]), ("Box", 0.35, ["desk", "shelf", "dresser"]),
        ("Cloth", 0.15, ["bed", "dresser"]), ("HousePlant", 0.2, ["desk", "dresser"]),
        ("TissueBox", 0.15, ["nightstand", "desk"]), ("Lamp", 0.3, ["nightstand", "dresser"]),
        ("Statue", 0.12, ["shelf", "dresser"]), ("Vase", 0.1, ["shelf", "dresser"]),
        ("Watch", 0.1, ["dresser", "nightstand"]), ("Television", 0.1, ["dresser"]),
    ):
        if L.chance(p):
            L.put(t, tags)
    for t, p in (("BaseballBat", 0.4), ("BasketBall", 0.35), ("TennisRacket", 0.3), ("Boots", 0.1)):
        if L.chance(p):
            L.against_wall(t, block=True, gap=0.02)
    for t in ("CD", "Pen", "Pencil", "KeyChain", "CreditCard", "Watch"):
        if L.chance(0.15):
            L.put(t, ["drawer_in"])
