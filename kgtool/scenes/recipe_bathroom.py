"""The built-in generator's bathroom recipe."""

from __future__ import annotations

from kgtool.scenes.layout import Layout, Surface


def bathroom(L: Layout) -> None:
    """The bathroom recipe: toilet, bathtub and shower, counter with sink, cabinets and drawers, then the small
    objects."""
    rng = L.rng
    walls = list("NSEW")
    rng.shuffle(walls)
    _bath_or_shower(L, walls)
    _toilet(L, walls)
    _vanity(L)
    _drawers_and_cabinet(L)
    _towels_shelf_window(L)
    _fixtures_and_small_objects(L)


def _bath_or_shower(L: Layout, walls: list[str]) -> None:
    """A bathtub against one of the first two walls (perhaps with a shower door), else a corner shower stall."""
    tub = None
    if L.chance(0.7):
        tub = L.against_wall("Bathtub", walls=walls[0] + walls[1], gap=0.0)
        if tub is not None:
            L.surface_of(tub[0], {"bathtub"}, inset=0.05)
            if L.chance(0.35):
                t, wall = tub
                ia, ib = L.inward(wall)
                if wall in "NS":
                    L.add("ShowerDoor", (t.center[0], 1.0, t.center[2] + ib * (t.size[2] / 2)),
                          (t.size[0] * 0.6, 1.6, 0.04))
                else:
                    L.add("ShowerDoor", (t.center[0] + ia * (t.size[0] / 2), 1.0, t.center[2]),
                          (0.04, 1.6, t.size[2] * 0.6))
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


def _toilet(L: Layout, walls: list[str]) -> None:
    """The toilet, with toilet paper on a holder beside it (else on the toilet)."""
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


def _vanity(L: Layout) -> None:
    """A counter with a sink, cabinet, perhaps a drawer, and a mirror above; else a standing sink."""
    if L.chance(0.85):
        w = L.rng.uniform(0.9, 1.5)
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
                for xa, xb in ((ctr.center[0] - ctr.size[0] / 2 + 0.02, cx - 0.26),
                               (cx + 0.26, ctr.center[0] + ctr.size[0] / 2 - 0.02)):
                    if xb - xa > 0.1:
                        L.surfaces.append(Surface(ctr.object_id, frozenset({"counter"}), xa, xb, cz - 0.25, cz + 0.25,
                                                  0.87))
            else:
                for za, zb in ((ctr.center[2] - ctr.size[2] / 2 + 0.02, cz - 0.26),
                               (cz + 0.26, ctr.center[2] + ctr.size[2] / 2 - 0.02)):
                    if zb - za > 0.1:
                        L.surfaces.append(Surface(ctr.object_id, frozenset({"counter"}), cx - 0.25, cx + 0.25, za, zb,
                                                  0.87))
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


def _drawers_and_cabinet(L: Layout) -> None:
    """Perhaps a chest of drawers and a cabinet against the walls."""
    if L.chance(0.3):
        d = L.against_wall("Drawer", (0.45, 0.8, 0.4))
        if d is not None:
            L.surface_of(d[0], {"cabinet_top"})
    if L.chance(0.25):
        c = L.against_wall("Cabinet", (0.6, 0.85, 0.4))
        if c is not None:
            L.surface_of(c[0], {"cabinet_top"})


def _towels_shelf_window(L: Layout) -> None:
    """The towel on its holder, perhaps a hand towel, a shelf and a window."""
    # towels
    th = L.mount("TowelHolder", 1.2)
    if th is not None:
        L.add("Towel", (th.center[0], 0.95, th.center[2]),
              (th.size[0] * 0.9, 0.55, th.size[2] * 0.6) if th.size[0] > th.size[2]
              else (th.size[0] * 0.6, 0.55, th.size[2] * 0.9), th.object_id)
    if L.chance(0.8):
        h2 = L.mount("TowelHolder", 1.1, (0.3, 0.05, 0.1))
        if h2 is not None:
            L.add("HandTowel", (h2.center[0], 0.9, h2.center[2]),
                  (h2.size[0] * 0.9, 0.35, h2.size[2] * 0.5) if h2.size[0] > h2.size[2]
                  else (h2.size[0] * 0.5, 0.35, h2.size[2] * 0.9), h2.object_id)
    if L.chance(0.3):
        shelf = L.mount("Shelf", 1.2)
        if shelf is not None:
            L.surface_of(shelf, {"shelf"}, height_limit=0.3)
    if L.chance(0.6):
        L.mount("Window", 1.6)


def _fixtures_and_small_objects(L: Layout) -> None:
    """Light switch, garbage can, plunger and brush, then the small objects on their surfaces and in the cabinets."""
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
        ("Candle", 0.9, ["counter", "bathtub", "toilet", "shelf"]),
        ("Cloth", 0.9, ["counter", "bathtub", "cabinet_top"]),
        ("TissueBox", 0.3, ["counter", "toilet", "shelf"]), ("DishSponge", 0.15, ["bathtub", "counter"]),
        ("PaperTowelRoll", 0.1, ["counter"]), ("ToiletPaperRoll", 0.1, ["counter", "shelf"]),
        ("Towel", 0.2, ["counter", "cabinet_top"]),
    ):
        if L.chance(p):
            L.put(t, tags)
    for t in ("ToiletPaper", "SoapBar", "SprayBottle", "Cloth"):
        if L.chance(0.2):
            L.put(t, ["cabinet_in", "drawer_in"])
