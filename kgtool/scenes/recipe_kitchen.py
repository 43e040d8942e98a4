"""The built-in generator's kitchen recipe (and its counter runs)."""

from __future__ import annotations

from kgtool.scenes.furniture import chairs
from kgtool.scenes.layout import Layout, Surface, snap
from kgtool.vocab import DEFAULT_ROOMS


def counter_run(L: Layout, wall: str, length: float, start: float, stove: bool, sink: bool,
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
    surfaces: list[Surface] = []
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


def kitchen(L: Layout) -> None:
    """The kitchen recipe: counter runs with stove and sink, fridge, table and chairs, shelves, then the small
    objects."""
    rng = L.rng
    walls = list("NSEW")
    rng.shuffle(walls)
    main, lo, fridge_first = _main_run(L, walls)
    _side_run(L, main)
    _fridge(L, main, lo, fridge_first)
    missing = _counter_appliances(L, main)
    _table_shelves_wall_things(L)
    _small_objects(L, missing)
    _hidden_extras(L)


def _main_run(L: Layout, walls: list[str]) -> tuple[str, float, bool]:
    """The main counter run (stove and sink) on the wall with the longest free span, leaving room at its start
    when the fridge comes first; gives that wall, the span's start and whether the fridge comes first."""
    spans = sorted(((b - a, a, b, w) for w in walls for a, b in L.free_spans(w, 0.6)), reverse=True)
    fridge_first = L.chance(0.5)
    main = walls[0]
    lo = 0.0
    if spans:
        span, a, b, main = spans[0]
        lo = a
        length = snap(max(1.8, min(span - 0.1, L.rng.uniform(0.6, 0.9) * span)))
        start = a + 0.05 if not fridge_first or span - length < 0.95 else a + 0.9
        length = min(length, b - start - 0.05)
        if length >= 1.2:
            counter_run(L, main, length, start, stove=True, sink=True)
    return main, lo, fridge_first


def _side_run(L: Layout, main: str) -> None:
    """In about half the kitchens, a second run on a wall adjacent to the main one."""
    if L.chance(0.55):
        side_walls = [w for w in "NSEW" if (w in "NS") != (main in "NS")]
        side_spans = sorted(((b - a, a, b, w) for w in side_walls for a, b in L.free_spans(w, 0.6)), reverse=True)
        if side_spans:
            span, a, b, side = side_spans[0]
            slen = snap(L.rng.uniform(0.4, 0.7) * span)
            if slen >= 1.2:
                sstart = a + 0.05 if L.chance(0.5) else b - 0.05 - slen
                counter_run(L, side, slen, sstart, stove=False, sink=False)


def _fridge(L: Layout, main: str, lo: float, fridge_first: bool) -> None:
    """The fridge: at the main run's start when it comes first (else, or if that fails, against any wall)."""
    fr = ((L.against_wall("Fridge", walls=main, along=lo + 0.45, tries=1) if fridge_first else None)
          or L.against_wall("Fridge"))
    if fr is not None:
        f = fr[0]
        L.surface_of(f, {"fridge_in"}, inside=True, y=f.center[1] - 0.3, height_limit=0.35)


def _counter_appliances(L: Layout, main: str) -> list[str]:
    """Coffee machine, toaster and microwave; gives the target appliances no counter had room for."""
    # the target appliances before the microwave, so that a short counter still has room for them (the
    # microwave then hangs on the wall), as in iTHOR's small kitchens
    missing: list[str] = []
    if L.put("CoffeeMachine", ["counter", "near_sink"]) is None:
        missing.append("CoffeeMachine")
    if L.chance(0.95) and L.put("Toaster", ["near_stove", "counter"]) is None:
        missing.append("Toaster")
    mw = L.put("Microwave", ["counter"]) if L.chance(0.6) else None
    if mw is None:
        mw = L.mount("Microwave", 1.6, walls=main)
    if mw is not None:
        L.surface_of(mw, {"microwave_in"}, inside=True, y=mw.center[1] - mw.size[1] / 2 + 0.03, height_limit=0.2)
    return missing


def _table_shelves_wall_things(L: Layout) -> None:
    """Dining table and chairs, shelves, garbage can, window, blinds and light switch."""
    # dining table
    if L.chance(0.85):
        t = L.in_room("TableTop", margin=0.75)
        if t is not None:
            L.surface_of(t, {"table"})
            chairs(L, t, int(L.rng.integers(1, 5)))
    # shelves
    if L.chance(0.85):
        for k in range(int(L.rng.integers(1, 3))):
            s = L.mount("Shelf", 0.95 + 0.35 * k)
            if s is not None:
                L.surface_of(s, {"shelf"}, height_limit=0.3)
    L.against_wall("GarbageCan")
    if L.chance(0.85):
        L.mount("Window", 1.55)
    if L.chance(0.12):
        L.mount("Blinds", 2.0)
    L.mount("LightSwitch", 1.25)


def _small_objects(L: Layout, missing: list[str]) -> None:
    """The small objects on their surfaces (a target without room on any open surface), then the appliances
    ``missing`` on the table."""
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


def _hidden_extras(L: Layout) -> None:
    """Hidden extras inside the fridge, cabinets and drawers."""
    for t in ("Egg", "Apple", "Tomato", "Lettuce", "Bread", "Potato", "Cup", "WineBottle"):
        if L.chance(0.3):
            L.put(t, ["fridge_in"])
    for t in ("Plate", "Bowl", "Cup", "Mug", "Pot", "Pan"):
        if L.chance(0.25):
            L.put(t, ["cabinet_in"])
    for t in ("Fork", "Spoon", "Knife", "ButterKnife", "Spatula", "Ladle"):
        if L.chance(0.2):
            L.put(t, ["drawer_in"])
