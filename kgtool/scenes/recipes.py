"""Room recipes of the built-in generator: what furniture and small objects each room type gets, and where
(``kgtool.scenes.generator`` drives them; ``kgtool.scenes.layout`` places things)."""

from __future__ import annotations

from typing import Callable

from kgtool.scenes.layout import Layout, Surface, snap
from kgtool.scenes.model import SceneObject
from kgtool.vocab import DEFAULT_ROOMS


def _counter_run(L: Layout, wall: str, length: float, start: float, stove: bool, sink: bool,
                 depth: float = 0.6, top: float = 0.9) -> list[Surface]:
    """A kitchen counter run along a wall: slab, cabinets and drawers below, stove and sink slots."""
    n = max(2, int(length // 0.6))
    slot = length / n
    rect = L.wall_rect(wall, start + length / 2, length, depth)
    if not L.free(rect, gap=0.0):
        return []
    L.blocks.append(rect)
    ia, ib = L.inward(wall)
    slots = list(range(n))
    stove_i = int(L.rng.integers(n)) if stove else -1
    sink_choices = [i for i in slots if abs(i - stove_i) > 1] or [i for i in slots if i != stove_i]
    sink_i = int(L.rng.choice(sink_choices)) if sink and sink_choices else -1
    ctr = L.add("CounterTop", ((rect[0] + rect[1]) / 2, top - 0.02, (rect[2] + rect[3]) / 2),
                (rect[1] - rect[0], 0.04, rect[3] - rect[2]))
    surfaces = []
    for i in slots:
        a = start + (i + 0.5) * slot
        srect = L.wall_rect(wall, a, slot - 0.02, depth - 0.04)
        cx, cz = (srect[0] + srect[1]) / 2, (srect[2] + srect[3]) / 2
        sx, sz = srect[1] - srect[0], srect[3] - srect[2]
        tags = {"counter"}
        if stove_i >= 0 and abs(i - stove_i) == 1:
            tags.add("near_stove")
        if sink_i >= 0 and abs(i - sink_i) == 1:
            tags.add("near_sink")
        if i == stove_i:
            for bx in (-0.13, 0.13):
                for bz in (-0.1, 0.12):
                    ox, oz = (bx, bz) if wall in "NS" else (bz, bx)
                    b = L.add("StoveBurner", (cx + ox, top + 0.01, cz + oz), (0.22, 0.02, 0.22))
                    L.surfaces.append(Surface(b.object_id, frozenset({"burner"}), b.center[0] - 0.1,
                                               b.center[0] + 0.1, b.center[2] - 0.1, b.center[2] + 0.1, top + 0.02))
            # knobs on the front face
            fx, fz = (cx + ia * 0, cz + ib * (sz / 2 + 0.01)) if wall in "NS" else (cx + ia * (sx / 2 + 0.01), cz)
            for k in range(4):
                off = (k - 1.5) * 0.1
                kx, kz = (fx + off, fz) if wall in "NS" else (fx, fz + off)
                L.add("StoveKnob", (kx, top - 0.08, kz), (0.06, 0.06, 0.04) if wall in "NS" else (0.04, 0.06, 0.06))
            continue
        if i == sink_i:
            s = L.add("Sink", (cx, top - 0.08, cz), (min(0.6, sx - 0.02), 0.18, min(0.5, sz)) if wall in "NS"
                      else (min(0.5, sx), 0.18, min(0.6, sz - 0.02)))
            basin = L.add("SinkBasin", (cx, top - 0.09, cz), (s.size[0] * 0.75, 0.14, s.size[2] * 0.75))
            L.surface_of(basin, {"sink"}, y=top - 0.16, height_limit=0.3)
            L.add("Cabinet", (cx, 0.35, cz), (sx, 0.62, sz))
            continue
        L.surfaces.append(Surface(ctr.object_id, frozenset(tags), srect[0] + 0.03, srect[1] - 0.03,
                                   srect[2] + 0.03, srect[3] - 0.03, top))
        if L.chance(0.4):
            d = L.add("Drawer", (cx, top - 0.14, cz), (sx - 0.02, 0.16, sz - 0.02))
            L.surface_of(d, {"drawer_in"}, inside=True, y=d.center[1] - 0.06, height_limit=0.1)
            c = L.add("Cabinet", (cx, 0.33, cz), (sx, 0.58, sz))
        else:
            c = L.add("Cabinet", (cx, 0.41, cz), (sx, 0.74, sz))
        L.surface_of(c, {"cabinet_in"}, inside=True, y=0.1, height_limit=0.4)
    # upper cabinets over part of the run
    for i in slots:
        if i != stove_i and L.chance(0.45):
            a = start + (i + 0.5) * slot
            uc = L.mount("Cabinet", 1.85, (slot - 0.02, 0.7, 0.35), wall=wall, along=a)
            if uc is not None:
                L.surface_of(uc, {"cabinet_in"}, inside=True, y=1.55, height_limit=0.5)
    return surfaces


KITCHEN_TARGETS = frozenset(DEFAULT_ROOMS["kitchen"].targets)
KITCHEN_FALLBACK = ["counter", "near_stove", "near_sink", "table", "shelf"]


def _kitchen(L: Layout) -> None:
    rng = L.rng
    walls = list("NSEW")
    rng.shuffle(walls)
    # the main run (stove and sink) on the wall with the longest free span
    spans = sorted(((b - a, a, b, w) for w in walls for a, b in L.free_spans(w, 0.6)), reverse=True)
    fridge_first = L.chance(0.5)
    main = walls[0]
    lo = 0.0
    if spans:
        span, a, b, main = spans[0]
        lo = a
        length = snap(max(1.8, min(span - 0.1, rng.uniform(0.6, 0.9) * span)))
        start = a + 0.05 if not fridge_first or span - length < 0.95 else a + 0.9
        length = min(length, b - start - 0.05)
        if length >= 1.2:
            _counter_run(L, main, length, start, stove=True, sink=True)
    # second run on an adjacent wall in half the kitchens
    if L.chance(0.55):
        side_walls = [w for w in "NSEW" if (w in "NS") != (main in "NS")]
        side_spans = sorted(((b - a, a, b, w) for w in side_walls for a, b in L.free_spans(w, 0.6)), reverse=True)
        if side_spans:
            span, a, b, side = side_spans[0]
            slen = snap(rng.uniform(0.4, 0.7) * span)
            if slen >= 1.2:
                sstart = a + 0.05 if L.chance(0.5) else b - 0.05 - slen
                _counter_run(L, side, slen, sstart, stove=False, sink=False)
    fr = (L.against_wall("Fridge", walls=main, along=lo + 0.45, tries=1) if fridge_first else None) or L.against_wall("Fridge")
    if fr is not None:
        f = fr[0]
        L.surface_of(f, {"fridge_in"}, inside=True, y=f.center[1] - 0.3, height_limit=0.35)
    # appliances and targets on the counter
    # the target appliances before the microwave, so that a short counter still has room for them (the
    # microwave then hangs on the wall), as in iTHOR's small kitchens
    missing = []
    if L.put("CoffeeMachine", ["counter", "near_sink"]) is None:
        missing.append("CoffeeMachine")
    if L.chance(0.95) and L.put("Toaster", ["near_stove", "counter"]) is None:
        missing.append("Toaster")
    mw = L.put("Microwave", ["counter"]) if L.chance(0.6) else None
    if mw is None:
        mw = L.mount("Microwave", 1.6, walls=main)
    if mw is not None:
        L.surface_of(mw, {"microwave_in"}, inside=True, y=mw.center[1] - mw.size[1] / 2 + 0.03, height_limit=0.2)
    # dining table
    if L.chance(0.85):
        t = L.in_room("TableTop", margin=0.75)
        if t is not None:
            L.surface_of(t, {"table"})
            _chairs(L, t, int(rng.integers(1, 5)))
    # shelves
    if L.chance(0.85):
        for k in range(int(rng.integers(1, 3))):
            s = L.mount("Shelf", 0.95 + 0.35 * k)
            if s is not None:
                L.surface_of(s, {"shelf"}, height_limit=0.3)
    L.against_wall("GarbageCan")
    if L.chance(0.85):
        L.mount("Window", 1.55)
    if L.chance(0.12):
        L.mount("Blinds", 2.0)
    L.mount("LightSwitch", 1.25)
    # small objects: (type, probability, receptacle tags in preference order)
    for t, p, tags in (
        ("Bread", 0.95, ["counter", "table"]), ("Mug", 0.95, ["counter", "table", "near_sink", "shelf"]),
        ("Apple", 0.95, ["counter", "table"]), ("Spatula", 0.95, ["near_stove", "counter"]),
        ("Tomato", 0.9, ["counter", "table", "sink"]), ("Potato", 0.9, ["counter", "table"]),
        ("Lettuce", 0.9, ["counter", "table"]), ("Egg", 0.95, ["counter", "sink"]),
        ("Plate", 0.9, ["counter", "table", "shelf"]), ("Bowl", 0.9, ["counter", "table", "shelf"]),
        ("Cup", 0.95, ["counter", "table", "near_sink"]), ("Fork", 0.9, ["counter", "table"]),
        ("Knife", 0.9, ["counter", "table"]), ("ButterKnife", 0.95, ["counter", "table"]),
        ("Spoon", 0.9, ["counter", "table", "sink"]), ("SaltShaker", 0.9, ["near_stove", "counter", "table"]),
        ("PepperShaker", 0.9, ["near_stove", "counter", "table"]), ("SoapBottle", 0.9, ["near_sink", "counter"]),
        ("DishSponge", 0.95, ["sink", "near_sink"]), ("Pan", 0.9, ["burner", "counter"]),
        ("Pot", 0.95, ["burner", "counter"]), ("Kettle", 0.5, ["burner", "counter"]),
        ("PaperTowelRoll", 0.35, ["counter"]), ("WineBottle", 0.35, ["counter", "table", "shelf"]),
        ("Glassbottle", 0.25, ["counter", "shelf"]), ("Ladle", 0.35, ["near_stove", "counter"]),
        ("HousePlant", 0.3, ["counter", "table"]), ("Vase", 0.15, ["shelf", "table", "counter"]),
        ("Statue", 0.15, ["shelf", "counter"]), ("CellPhone", 0.15, ["counter", "table"]),
        ("CreditCard", 0.12, ["counter", "table"]), ("Book", 0.1, ["shelf", "table"]),
        ("SprayBottle", 0.08, ["counter"]), ("Pen", 0.06, ["counter"]), ("Candle", 0.05, ["table"]),
    ):
        if L.chance(p) and L.put(t, tags) is None and t in KITCHEN_TARGETS:
            L.put(t, KITCHEN_FALLBACK)  # a full counter: any open surface, rather than no target
    for t in missing:
        L.put(t, ["table"])
    # hidden extras inside closed receptacles
    for t in ("Egg", "Apple", "Tomato", "Lettuce", "Bread", "Potato", "Cup", "WineBottle"):
        if L.chance(0.3):
            L.put(t, ["fridge_in"])
    for t in ("Plate", "Bowl", "Cup", "Mug", "Pot", "Pan"):
        if L.chance(0.25):
            L.put(t, ["cabinet_in"])
    for t in ("Fork", "Spoon", "Knife", "ButterKnife", "Spatula", "Ladle"):
        if L.chance(0.2):
            L.put(t, ["drawer_in"])


def _chairs(L: Layout, table: SceneObject, n: int) -> None:
    cx, _, cz = table.center
    sx, _, sz = table.size
    sides = [(0, 1), (0, -1), (1, 0), (-1, 0)]
    L.rng.shuffle(sides)
    for dx, dz in sides[:n]:
        w, h, d = L.jitter("Chair", 0.08)
        px = cx + dx * (sx / 2 + d / 2 - 0.1)
        pz = cz + dz * (sz / 2 + d / 2 - 0.1)
        ww, dd = (w, d) if dz else (d, w)
        rect = (px - ww / 2, px + ww / 2, pz - dd / 2, pz + dd / 2)
        # chairs are tucked under the table (their footprint overlaps it): only keep them off the walls
        if rect[0] > L.x0 + 0.3 and rect[1] < L.x1 - 0.3 and rect[2] > L.z0 + 0.3 and rect[3] < L.z1 - 0.3:
            L.blocks.append(rect)
            L.add("Chair", (px, h / 2, pz), (ww, h, dd))


def _with_drawers(L: Layout, furniture: SceneObject, n: int, wall: str | None) -> None:
    """Drawer boxes across the front of a dresser / night stand / desk."""
    cx, cy, cz = furniture.center
    sx, sy, sz = furniture.size
    top = cy + sy / 2
    h = min(0.2, (sy - 0.1) / max(n, 1))
    for k in range(n):
        y = top - 0.06 - h / 2 - k * (h + 0.02)
        if y - h / 2 < 0.05:
            break
        d = L.add("Drawer", (cx, y, cz), (sx * 0.9, h, sz * 0.9))
        L.surface_of(d, {"drawer_in"}, inside=True, y=y - h / 2 + 0.01, height_limit=h - 0.02)


def _living_room(L: Layout) -> None:
    rng = L.rng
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
    # television: on a dresser (drawers) or on the wall, opposite the sofa when possible
    walls = tv_wall or "NSEW"
    dr = L.against_wall("Dresser", (rng.uniform(1.0, 1.6), rng.uniform(0.5, 0.75), 0.5), walls=walls)
    if dr is None:
        dr = L.against_wall("Dresser", (rng.uniform(1.0, 1.4), 0.6, 0.5))
    if dr is not None:
        d = dr[0]
        L.surface_of(d, {"dresser"})
        _with_drawers(L, d, int(rng.integers(1, 3)), dr[1])
        if L.chance(0.9) and L.put("Television", ["dresser"]) is None:
            L.mount("Television", 1.45, walls=dr[1])
    elif L.chance(0.9):
        L.mount("Television", 1.3, walls=walls)
    for _ in range(int(rng.integers(1, 3))):
        if L.chance(0.7):
            a = L.in_room("ArmChair", margin=0.5) if L.chance(0.5) else (L.against_wall("ArmChair") or (None,))[0]
            if a is not None:
                L.surface_of(a, {"armchair"}, y=a.center[1] - 0.1, inset=0.15)
    # side tables (with a drawer most of the time)
    for _ in range(int(rng.integers(1, 3))):
        st = L.against_wall("TableTop", (0.6, 0.65, 0.5))
        if st is not None:
            L.surface_of(st[0], {"side_table", "table"})
            if L.chance(0.75):
                _with_drawers(L, st[0], 1, st[1])
    if L.chance(0.4):
        t = L.in_room("TableTop", margin=0.75)
        if t is not None:
            L.surface_of(t, {"table"})
            _chairs(L, t, int(rng.integers(2, 5)))
    for _ in range(int(rng.integers(1, 3))):
        if L.chance(0.75):
            L.against_wall("FloorLamp", gap=0.1)
    if L.chance(0.75):
        base = rng.uniform(0.6, 0.9)
        along_wall = "NSEW"[int(rng.integers(4))]
        s0 = L.mount("Shelf", base, walls=along_wall)
        if s0 is not None:
            L.surface_of(s0, {"shelf"}, height_limit=0.35)
            a = s0.center[0] if along_wall in "NS" else s0.center[2]
            s1 = L.mount("Shelf", base + 0.4, s0.size if along_wall in "NS" else (s0.size[2], s0.size[1], s0.size[0]),
                         wall=along_wall, along=a)
            if s1 is not None:
                L.surface_of(s1, {"shelf"}, height_limit=0.35)
    for _ in range(int(rng.integers(1, 4))):
        L.mount("Painting", rng.uniform(1.5, 1.8))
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


def _bedroom(L: Layout) -> None:
    rng = L.rng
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
                _with_drawers(L, ns[0], 1 if L.chance(0.7) else 2, wall)
    if L.chance(0.8):
        dk = L.against_wall("Desk", tries=80)
        if dk is not None:
            L.surface_of(dk[0], {"desk"})
            if L.chance(0.6):
                _with_drawers(L, dk[0], 1, dk[1])
            if L.chance(0.7):
                c = dk[0]
                ia, ib = L.inward(dk[1])
                w, h, d = L.jitter("Chair", 0.08)
                px = c.center[0] + ia * (c.size[0] / 2 + d / 2 - 0.1)
                pz = c.center[2] + ib * (c.size[2] / 2 + d / 2 - 0.1)
                rect = (px - w / 2, px + w / 2, pz - d / 2, pz + d / 2)
                L.blocks.append(rect)
                L.add("Chair", (px, h / 2, pz), (w, h, d))
    if L.chance(0.8):
        dr = L.against_wall("Dresser", tries=80)
        if dr is not None:
            L.surface_of(dr[0], {"dresser"})
            _with_drawers(L, dr[0], int(rng.integers(2, 4)), dr[1])
    if L.chance(0.8):
        for k in range(int(rng.integers(1, 3))):
            s = L.mount("Shelf", 0.8 + 0.4 * k)
            if s is not None:
                L.surface_of(s, {"shelf"}, height_limit=0.35)
    for _ in range(int(rng.integers(1, 3))):
        w = L.mount("Window", 1.45)
        if w is not None and L.chance(0.9):
            wall = L.last_wall
            along = w.center[0] if wall in "NS" else w.center[2]
            width = w.size[0] if wall in "NS" else w.size[2]
            L.mounted[wall].pop()  # the blinds hang in front of the window's top
            L.mount("Blinds", 1.45 + w.size[1] / 2 - 0.2, (width + 0.05, 0.4, 0.08), wall=wall, along=along)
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


def _bathroom(L: Layout) -> None:
    rng = L.rng
    walls = list("NSEW")
    rng.shuffle(walls)
    tub = None
    if L.chance(0.7):
        tub = L.against_wall("Bathtub", walls=walls[0] + walls[1], gap=0.0)
        if tub is not None:
            L.surface_of(tub[0], {"bathtub"}, inset=0.05)
            if L.chance(0.35):
                t, wall = tub
                ia, ib = L.inward(wall)
                if wall in "NS":
                    L.add("ShowerDoor", (t.center[0], 1.0, t.center[2] + ib * (t.size[2] / 2)), (t.size[0] * 0.6, 1.6, 0.04))
                else:
                    L.add("ShowerDoor", (t.center[0] + ia * (t.size[0] / 2), 1.0, t.center[2]), (0.04, 1.6, t.size[2] * 0.6))
    if tub is None:
        # a shower stall in a corner: glass side, glass door
        # reserve the stall's floor (placed like any floor object, then removed: it is space, not an object)
        res = L.against_wall("Cart", (0.9, 0.05, 0.9), walls=walls[0], gap=0.0)
        if res is not None:
            o, wall = res
            L.objects.remove(o)
            ia, ib = L.inward(wall)
            cx, _, cz = o.center
            if wall in "NS":
                L.add("ShowerDoor", (cx, 1.0, cz + ib * 0.45), (0.85, 1.9, 0.04))
                L.add("ShowerGlass", (cx - 0.45, 1.0, cz), (0.04, 1.85, 0.85))
            else:
                L.add("ShowerDoor", (cx + ia * 0.45, 1.0, cz), (0.04, 1.9, 0.85))
                L.add("ShowerGlass", (cx, 1.0, cz - 0.45), (0.85, 1.85, 0.04))
            L.surfaces.append(Surface(L.objects[-2].object_id, frozenset({"shower"}), cx - 0.35, cx + 0.35,
                                       cz - 0.35, cz + 0.35, 0.05))
    toilet = L.against_wall("Toilet", walls="".join(walls), gap=0.15)
    if toilet is not None:
        t, wall = toilet
        L.surfaces.append(Surface(t.object_id, frozenset({"toilet"}), t.center[0] - 0.12, t.center[0] + 0.12,
                                   t.center[2] - 0.12, t.center[2] + 0.12, t.center[1] + t.size[1] / 2))
        # toilet paper on a holder beside it
        a = (t.center[0] if wall in "NS" else t.center[2]) + (0.4 if L.chance(0.5) else -0.4)
        tp = L.mount("ToiletPaper", 0.7, wall=wall, along=a)
        if tp is None:
            L.put("ToiletPaper", ["toilet"])
    # vanity
    if L.chance(0.85):
        w = rng.uniform(0.9, 1.5)
        res = L.against_wall("CounterTop", (w, 0.04, 0.55), y_bottom=0.83, gap=0.1)
        if res is not None:
            ctr, wall = res
            cx, _, cz = ctr.center
            L.add("Cabinet", (cx, 0.42, cz), (ctr.size[0] - 0.02, 0.8, ctr.size[2] - 0.02))
            L.surface_of(L.objects[-1], {"cabinet_in"}, inside=True, y=0.1, height_limit=0.4)
            ia, ib = L.inward(wall)
            s = L.add("Sink", (cx, 0.8, cz), (0.5, 0.16, 0.4) if wall in "NS" else (0.4, 0.16, 0.5))
            L.add("SinkBasin", (cx, 0.79, cz), (s.size[0] * 0.8, 0.12, s.size[2] * 0.8))
            L.surfaces.append(Surface(L.objects[-1].object_id, frozenset({"sink"}), cx - 0.12, cx + 0.12,
                                       cz - 0.12, cz + 0.12, 0.75))
            # counter space left and right of the sink
            if wall in "NS":
                for xa, xb in ((ctr.center[0] - ctr.size[0] / 2 + 0.02, cx - 0.26), (cx + 0.26, ctr.center[0] + ctr.size[0] / 2 - 0.02)):
                    if xb - xa > 0.1:
                        L.surfaces.append(Surface(ctr.object_id, frozenset({"counter"}), xa, xb, cz - 0.25, cz + 0.25, 0.87))
            else:
                for za, zb in ((ctr.center[2] - ctr.size[2] / 2 + 0.02, cz - 0.26), (cz + 0.26, ctr.center[2] + ctr.size[2] / 2 - 0.02)):
                    if zb - za > 0.1:
                        L.surfaces.append(Surface(ctr.object_id, frozenset({"counter"}), cx - 0.25, cx + 0.25, za, zb, 0.87))
            if L.chance(0.5):
                L.add("Drawer", (cx + (0.3 if wall in "NS" else 0), 0.72, cz + (0 if wall in "NS" else 0.3)),
                      (0.3, 0.12, 0.45) if wall in "NS" else (0.45, 0.12, 0.3))
                L.surface_of(L.objects[-1], {"drawer_in"}, inside=True, y=0.67, height_limit=0.08)
            if L.chance(0.95):
                L.mount("Mirror", 1.5, (0.7, 0.8, 0.03), wall=wall, along=cx if wall in "NS" else cz)
    else:
        s = L.against_wall("Sink", (0.55, 0.85, 0.45))
        if s is not None:
            L.surface_of(s[0], {"sink"}, inset=0.1)
            if L.chance(0.9):
                L.mount("Mirror", 1.5, wall=s[1], along=s[0].center[0] if s[1] in "NS" else s[0].center[2])
    if L.chance(0.3):
        d = L.against_wall("Drawer", (0.45, 0.8, 0.4))
        if d is not None:
            L.surface_of(d[0], {"cabinet_top"})
    if L.chance(0.25):
        c = L.against_wall("Cabinet", (0.6, 0.85, 0.4))
        if c is not None:
            L.surface_of(c[0], {"cabinet_top"})
    # towels
    th = L.mount("TowelHolder", 1.2)
    if th is not None:
        L.add("Towel", (th.center[0], 0.95, th.center[2]), (th.size[0] * 0.9, 0.55, th.size[2] * 0.6) if th.size[0] > th.size[2]
              else (th.size[0] * 0.6, 0.55, th.size[2] * 0.9), th.object_id)
    if L.chance(0.8):
        h2 = L.mount("TowelHolder", 1.1, (0.3, 0.05, 0.1))
        if h2 is not None:
            L.add("HandTowel", (h2.center[0], 0.9, h2.center[2]), (h2.size[0] * 0.9, 0.35, h2.size[2] * 0.5) if h2.size[0] > h2.size[2]
                  else (h2.size[0] * 0.5, 0.35, h2.size[2] * 0.9), h2.object_id)
    if L.chance(0.3):
        s = L.mount("Shelf", 1.2)
        if s is not None:
            L.surface_of(s, {"shelf"}, height_limit=0.3)
    if L.chance(0.6):
        L.mount("Window", 1.6)
    L.mount("LightSwitch", 1.25)
    L.against_wall("GarbageCan", gap=0.02)
    for t, p in (("Plunger", 0.9), ("ScrubBrush", 0.9)):
        if L.chance(p):
            L.against_wall(t, gap=0.02)
    for t, p, tags in (
        ("SoapBar", 0.97, ["counter", "bathtub", "sink", "shower", "cabinet_top"]),
        ("SoapBottle", 0.9, ["counter", "bathtub", "toilet", "cabinet_top"]),
        ("SprayBottle", 0.95, ["counter", "toilet", "cabinet_top", "bathtub", "shelf"]),
        ("ToiletPaper", 0.35, ["counter", "toilet", "shelf", "cabinet_top"]),
        ("Candle", 0.9, ["counter", "bathtub", "toilet", "shelf"]), ("Cloth", 0.9, ["counter", "bathtub", "cabinet_top"]),
        ("TissueBox", 0.3, ["counter", "toilet", "shelf"]), ("DishSponge", 0.15, ["bathtub", "counter"]),
        ("PaperTowelRoll", 0.1, ["counter"]), ("ToiletPaperRoll", 0.1, ["counter", "shelf"]),
        ("Towel", 0.2, ["counter", "cabinet_top"]),
    ):
        if L.chance(p):
            L.put(t, tags)
    for t in ("ToiletPaper", "SoapBar", "SprayBottle", "Cloth"):
        if L.chance(0.2):
            L.put(t, ["cabinet_in", "drawer_in"])


RECIPES: dict[str, Callable[[Layout], None]] = {
    "kitchen": _kitchen, "living_room": _living_room, "bedroom": _bedroom, "bathroom": _bathroom,
}
