"""The built-in scene generator: 120 iTHOR-style floorplans, deterministic from a seed.

Each floorplan is a room of its type (kitchen 1-30, living room 201-230, bedroom 301-330, bathroom 401-430):

1. **Shell**: a rectangle (sides on the 0.25 m lattice; since version 3 sized so that FloorPlanN has about
   as many reachable cells as iTHOR's FloorPlanN, :data:`kgtool.scenes.calibration.ITHOR_REACHABLE_CELLS`,
   see docs/scenes.md), in some rooms with one corner cut out (an L-shaped room).
   Walls are 2.6 m high boxes recorded in ``scene.extras["occluders"]``; they block the line of sight.
2. **Furniture** against the walls and in the room, by room-type recipes: kitchens get counter runs (a thin
   ``CounterTop`` slab at 0.90 m over ``Cabinet`` and ``Drawer`` boxes, with a stove slot of four
   ``StoveBurner`` and ``StoveKnob`` and a ``Sink`` slot), a fridge, upper cabinets, often a table with
   chairs and wall shelves; living rooms a sofa facing a television, armchairs, coffee and side tables,
   dressers with drawers, floor lamps, paintings; bedrooms a bed with night stands, a desk, a dresser,
   shelves, windows with blinds; bathrooms a toilet, a vanity counter with sink and mirror, a bathtub or a
   shower with a glass door, towel holders.
3. **Small objects** on or in receptacles by type-specific rules (a toaster on the counter next to the
   stove, a pan on a burner, soap by the sink or the bathtub, a pillow on the bed or the sofa, a remote on
   the sofa or the coffee table, a laptop on a desk or table, an alarm clock on a night stand...), extra
   instances inside fridges, cabinets and drawers (hidden, as in iTHOR with closed doors), plus distractor
   types of the 101-type vocabulary; then (version 2) a second visible instance of some pickupable targets
   (:data:`EXTRA_INSTANCE_PROBABILITY`, calibrated on ALFRED's target visibility).
4. **Reachable grid**: lattice points at least 0.2 m (the agent's radius) from walls and furniture, the
   largest 4-connected component.
5. **Checks**: every room's targets and parents are placed in most floorplans of their room type, and every
   target type present is visible from at least one reachable state (with the default SimConfig); an
   object that is not is moved to another receptacle, and dropped after a few tries.

Only the 101 vocabulary type names are used. The output depends only on (seed, floorplan, GENERATOR_VERSION).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable, Sequence

import numpy as np

from kgtool.errors import KgtoolError
from kgtool.scenes.calibration import ITHOR_REACHABLE_CELLS
from kgtool.scenes.model import GRID_SIZE, Scene, SceneObject, make_object_id
from kgtool.scenes.sizes import DEFAULT_SIZES
from kgtool.vocab import DEFAULT_ROOMS, DEFAULT_VOCABULARY, RoomType, room_of_floorplan

GENERATOR_VERSION = 3  # 2: extra visible instances of pickupable targets; 3: each floorplan sized like iTHOR's
_LAYOUT_STREAM = 1  # the random stream of the layout draws (version 1's; version 2 kept its rooms)
WALL_HEIGHT = 2.6
WALL_THICKNESS = 0.1
AGENT_RADIUS = 0.2
G = GRID_SIZE

# Room-side ranges in metres (min, max) per room type, calibrated against ALFRED's reachable cells; for the
# floorplans of ITHOR_REACHABLE_CELLS the draw gives only the aspect, and the size follows iTHOR's floorplan.
ROOM_SIDES: dict[str, tuple[float, float]] = {
    "kitchen": (3.0, 5.75), "living_room": (3.5, 7.0), "bedroom": (2.75, 4.75), "bathroom": (2.25, 3.75),
}
# Sizing a floorplan to its iTHOR reachable cells: the first try assumes that this share of the room's floor
# lattice is reachable, later tries rescale the sides by sqrt(target / reached) until within SIZE_TOLERANCE;
# after SIZE_ATTEMPTS tries the closest layout is kept.
CELL_FILL = {"kitchen": 0.45, "living_room": 0.55, "bedroom": 0.45, "bathroom": 0.45}
SIZE_TOLERANCE = 0.1
SIZE_ATTEMPTS = 12
LARGE_ROOM_PROBABILITY = {"kitchen": 0.12, "living_room": 0.12, "bedroom": 0.1, "bathroom": 0.0}
L_SHAPE_PROBABILITY = {"kitchen": 0.3, "living_room": 0.4, "bedroom": 0.2, "bathroom": 0.15}
# Per room type and pickupable target, the chance that each instance standing on an open receptacle gets one
# more visible instance, put by the same rule. iTHOR's floorplans as ALFRED arranges them hold 1.2-2.9 visible
# instances of such a target where built-in rooms held about one; these values bring the share of states from
# which each target is visible to ALFRED's (docs/scenes.md, "Target visibility"). Fixtures, appliances and
# furniture (Toaster, Painting, ArmChair...) stay single, as in iTHOR.
EXTRA_INSTANCE_PROBABILITY: dict[str, dict[str, float]] = {
    "kitchen": {"Spatula": 1.0, "Bread": 1.0, "Apple": 0.5},
    "living_room": {"RemoteControl": 1.0, "Vase": 1.0},
    "bedroom": {"AlarmClock": 1.0, "CD": 0.5},
}


def _snap(v: float) -> float:
    return round(v / G) * G


@dataclass
class _Surface:
    owner: str  # objectId of the receptacle
    tags: frozenset[str]
    xmin: float
    xmax: float
    zmin: float
    zmax: float
    y: float  # height of the surface (objects stand on it)
    inside: bool = False  # an interior (fridge, cabinet, drawer): what is put there is hidden
    height_limit: float = 2.0
    placed: list[tuple[float, float, float, float]] = field(default_factory=list)


class _Layout:
    """The working state of one room being generated."""

    def __init__(self, rng: np.random.Generator, room: str, width: float, depth: float, cut: bool):
        self.rng = rng
        self.room = room
        self.x0 = -_snap(width / 2)
        self.x1 = self.x0 + width
        self.z0 = -_snap(depth / 2)
        self.z1 = self.z0 + depth
        self.blocks: list[tuple[float, float, float, float]] = []  # floor footprints (and the cut corner)
        self.objects: list[SceneObject] = []
        self.surfaces: list[_Surface] = []
        self.mounted: dict[str, list[tuple[float, float, float, float]]] = {w: [] for w in "NSEW"}
        self.occluders: list[dict] = []
        self.cut: tuple[float, float, float, float] | None = None
        self.last_wall = "S"
        self.put_tags: dict[str, tuple[str, ...]] = {}  # objectId -> the receptacle tags it was put with
        t = WALL_THICKNESS
        for cx, cz, sx, sz in (((self.x0 + self.x1) / 2, self.z0 - t / 2, width + 2 * t, t),
                               ((self.x0 + self.x1) / 2, self.z1 + t / 2, width + 2 * t, t),
                               (self.x0 - t / 2, (self.z0 + self.z1) / 2, t, depth),
                               (self.x1 + t / 2, (self.z0 + self.z1) / 2, t, depth)):
            self.occluders.append({"center": [cx, WALL_HEIGHT / 2, cz], "size": [sx, WALL_HEIGHT, sz]})
        if cut and min(width, depth) >= 3.0:
            cw = _snap(rng.uniform(1.0, width * 0.4))
            cd = _snap(rng.uniform(1.0, depth * 0.4))
            right, top = rng.random() < 0.5, rng.random() < 0.5
            xa, xb = (self.x1 - cw, self.x1) if right else (self.x0, self.x0 + cw)
            za, zb = (self.z1 - cd, self.z1) if top else (self.z0, self.z0 + cd)
            self.cut = (xa, xb, za, zb)
            self.blocks.append(self.cut)
            self.occluders.append({"center": [(xa + xb) / 2, WALL_HEIGHT / 2, (za + zb) / 2],
                                   "size": [xb - xa, WALL_HEIGHT, zb - za]})

    # ---------------------------------------------------------------- objects
    def add(self, otype: str, center: Sequence[float], size: Sequence[float], receptacle: str | None = None) -> SceneObject:
        cx, cy, cz = (float(round(v, 4)) for v in center)
        oid = make_object_id(otype, (cx, cy, cz))
        existing = {o.object_id for o in self.objects}
        bump = 0
        while oid in existing:  # two instances with the same rounded centre: nudge the id
            bump += 1
            oid = make_object_id(otype, (cx + 0.01 * bump, cy, cz))
        o = SceneObject(oid, otype, (cx, cy, cz), tuple(float(round(v, 4)) for v in size), receptacle)  # type: ignore[arg-type]
        self.objects.append(o)
        return o

    def jitter(self, otype: str, scale: float = 0.12) -> tuple[float, float, float]:
        x, y, z = DEFAULT_SIZES[otype]
        f = 1.0 + self.rng.uniform(-scale, scale, size=3)
        return (x * f[0], y * f[1], z * f[2])

    # ---------------------------------------------------------------- geometry helpers
    def free(self, rect: tuple[float, float, float, float], gap: float = 0.05) -> bool:
        xa, xb, za, zb = rect
        if xa < self.x0 - 1e-9 or xb > self.x1 + 1e-9 or za < self.z0 - 1e-9 or zb > self.z1 + 1e-9:
            return False
        for (ba, bb, bc, bd) in self.blocks:
            if xa < bb + gap and xb > ba - gap and za < bd + gap and zb > bc - gap:
                return False
        return True

    def wall_rect(self, wall: str, along: float, width: float, depth: float, offset: float = 0.0):
        """Footprint (xmin, xmax, zmin, zmax) of something ``width`` wide, ``depth`` deep against a wall."""
        if wall == "S":
            return (along - width / 2, along + width / 2, self.z0 + offset, self.z0 + offset + depth)
        if wall == "N":
            return (along - width / 2, along + width / 2, self.z1 - offset - depth, self.z1 - offset)
        if wall == "W":
            return (self.x0 + offset, self.x0 + offset + depth, along - width / 2, along + width / 2)
        return (self.x1 - offset - depth, self.x1 - offset, along - width / 2, along + width / 2)

    def free_spans(self, wall: str, depth: float, step: float = 0.05) -> list[tuple[float, float]]:
        """Intervals along a wall where a ``depth``-deep strip against it is free of blocks."""
        lo, hi = self.wall_span(wall)
        xs = np.arange(lo, hi + 1e-9, step)
        ok = [self.free(self.wall_rect(wall, a, step * 0.98, depth), gap=0.0) if lo + step / 2 <= a <= hi - step / 2
              else False for a in xs]
        spans, start = [], None
        for a, good in zip(xs, ok):
            if good and start is None:
                start = a - step / 2
            if not good and start is not None:
                spans.append((start, a - step / 2))
                start = None
        if start is not None:
            spans.append((start, hi))
        return spans

    def wall_span(self, wall: str) -> tuple[float, float]:
        return (self.x0, self.x1) if wall in "NS" else (self.z0, self.z1)

    def inward(self, wall: str) -> tuple[float, float]:
        return {"S": (0.0, 1.0), "N": (0.0, -1.0), "W": (1.0, 0.0), "E": (-1.0, 0.0)}[wall]

    def against_wall(self, otype: str, size: Sequence[float] | None = None, walls: str = "NSEW",
                     y_bottom: float = 0.0, block: bool = True, tries: int = 40, gap: float = 0.05,
                     along: float | None = None, offset: float = 0.0):
        """Place a floor-standing object with its back to a wall; returns (object, wall) or None."""
        w, h, d = size or self.jitter(otype)
        for _ in range(tries):
            wall = walls[int(self.rng.integers(len(walls)))]
            lo, hi = self.wall_span(wall)
            if hi - lo < w + 0.1:
                continue
            a = along if along is not None else self.rng.uniform(lo + w / 2 + 0.05, hi - w / 2 - 0.05)
            rect = self.wall_rect(wall, a, w, d, offset)
            if not self.free(rect, gap):
                continue
            return self._finish_rect(otype, rect, h, y_bottom, block), wall
        return None

    def _finish_rect(self, otype, rect, h, y_bottom, block) -> SceneObject:
        xa, xb, za, zb = rect
        if block:
            self.blocks.append(rect)
        return self.add(otype, ((xa + xb) / 2, y_bottom + h / 2, (za + zb) / 2), (xb - xa, h, zb - za))

    def in_room(self, otype: str, size: Sequence[float] | None = None, margin: float = 0.6, tries: int = 60,
                block: bool = True):
        """Place a floor-standing object away from the walls."""
        w, h, d = size or self.jitter(otype)
        if self.rng.random() < 0.5:
            w, d = d, w
        for _ in range(tries):
            xa = self.rng.uniform(self.x0 + margin, self.x1 - margin - w) if self.x1 - self.x0 > w + 2 * margin else None
            za = self.rng.uniform(self.z0 + margin, self.z1 - margin - d) if self.z1 - self.z0 > d + 2 * margin else None
            if xa is None or za is None:
                return None
            rect = (xa, xa + w, za, za + d)
            if self.free(rect, gap=0.55):
                return self._finish_rect(otype, rect, h, 0.0, block)
        return None

    def mount(self, otype: str, y_center: float, size: Sequence[float] | None = None, walls: str = "NSEW",
              tries: int = 40, along: float | None = None, wall: str | None = None) -> SceneObject | None:
        """Hang a flat object on a wall (no floor footprint)."""
        w, h, d = size or self.jitter(otype)
        for _ in range(tries):
            wl = wall or walls[int(self.rng.integers(len(walls)))]
            lo, hi = self.wall_span(wl)
            if hi - lo < w + 0.2:
                continue
            a = along if along is not None else self.rng.uniform(lo + w / 2 + 0.1, hi - w / 2 - 0.1)
            ya, yb = y_center - h / 2, y_center + h / 2
            if any(a - w / 2 < b1 + 0.05 and a + w / 2 > b0 - 0.05 and ya < y1 + 0.05 and yb > y0 - 0.05
                   for b0, b1, y0, y1 in self.mounted[wl]):
                if along is not None:
                    return None
                continue
            rect = self.wall_rect(wl, a, w, d)
            if self.cut is not None:
                xa, xb, za, zb = self.cut
                if rect[0] < xb and rect[1] > xa and rect[2] < zb and rect[3] > za:
                    if along is not None:
                        return None
                    continue
            self.mounted[wl].append((a - w / 2, a + w / 2, ya, yb))
            self.last_wall = wl
            return self.add(otype, ((rect[0] + rect[1]) / 2, y_center, (rect[2] + rect[3]) / 2),
                            (rect[1] - rect[0], h, rect[3] - rect[2]))
        return None

    def surface_of(self, o: SceneObject, tags: Iterable[str], inside: bool = False, inset: float = 0.03,
                   y: float | None = None, height_limit: float = 2.0) -> _Surface:
        cx, cy, cz = o.center
        sx, sy, sz = o.size
        s = _Surface(o.object_id, frozenset(tags), cx - sx / 2 + inset, cx + sx / 2 - inset,
                     cz - sz / 2 + inset, cz + sz / 2 - inset,
                     (cy + sy / 2) if y is None else y, inside, height_limit)
        self.surfaces.append(s)
        return s

    def put(self, otype: str, tags: Sequence[str], tries: int = 60,
            among: Sequence[_Surface] | None = None) -> SceneObject | None:
        """Put a small object on (or in) a receptacle surface carrying one of ``tags`` (in preference order
        weighted 1, 1/2, 1/3...), optionally only among some surfaces."""
        cands = [s for s in (self.surfaces if among is None else among) if s.tags & set(tags)]
        if not cands:
            return None
        rank = {t: i for i, t in enumerate(tags)}
        weights = np.array([1.0 / (1 + min(rank[t] for t in s.tags & set(tags))) for s in cands])
        w, h, d = self.jitter(otype)
        for _ in range(tries):
            s = cands[int(self.rng.choice(len(cands), p=weights / weights.sum()))]
            ww, dd = (w, d) if self.rng.random() < 0.5 else (d, w)
            if s.xmax - s.xmin < ww or s.zmax - s.zmin < dd or h > s.height_limit:
                if s.xmax - s.xmin >= dd and s.zmax - s.zmin >= ww and h <= s.height_limit:
                    ww, dd = dd, ww
                else:
                    continue
            xa = self.rng.uniform(s.xmin, s.xmax - ww)
            za = self.rng.uniform(s.zmin, s.zmax - dd)
            rect = (xa, xa + ww, za, za + dd)
            if any(xa < p1 + 0.02 and xa + ww > p0 - 0.02 and za < q1 + 0.02 and za + dd > q0 - 0.02
                   for p0, p1, q0, q1 in s.placed):
                continue
            s.placed.append(rect)
            o = self.add(otype, (xa + ww / 2, s.y + h / 2 + 0.001, za + dd / 2), (ww, h, dd), s.owner)
            self.put_tags[o.object_id] = tuple(tags)
            return o
        return None

    def remove(self, o: SceneObject) -> None:
        self.objects = [x for x in self.objects if x.object_id != o.object_id]
        for s in self.surfaces:
            s.placed = [r for r in s.placed if not (r[0] <= o.center[0] <= r[1] and r[2] <= o.center[2] <= r[3])]

    def chance(self, p: float) -> bool:
        return bool(self.rng.random() < p)

    # ---------------------------------------------------------------- reachable grid
    def reachable(self) -> np.ndarray:
        xs = np.arange(round(self.x0 / G) + 1, round(self.x1 / G)) * G
        zs = np.arange(round(self.z0 / G) + 1, round(self.z1 / G)) * G
        gx, gz = np.meshgrid(xs, zs, indexing="ij")
        ok = (gx - self.x0 >= AGENT_RADIUS - 1e-9) & (self.x1 - gx >= AGENT_RADIUS - 1e-9)
        ok &= (gz - self.z0 >= AGENT_RADIUS - 1e-9) & (self.z1 - gz >= AGENT_RADIUS - 1e-9)
        for xa, xb, za, zb in self.blocks:
            dx = np.maximum(np.maximum(xa - gx, gx - xb), 0)
            dz = np.maximum(np.maximum(za - gz, gz - zb), 0)
            ok &= np.hypot(dx, dz) >= AGENT_RADIUS - 1e-9
        return largest_component(ok, gx, gz)


def largest_component(ok: np.ndarray, gx: np.ndarray, gz: np.ndarray) -> np.ndarray:
    """(x, z) of the cells in the largest 4-connected region of the boolean grid ``ok``."""
    from scipy.ndimage import label

    labels, n = label(ok)
    if n == 0:
        return np.zeros((0, 2))
    counts = np.bincount(labels.ravel())
    counts[0] = 0
    keep = labels == int(np.argmax(counts))
    return np.stack([gx[keep], gz[keep]], axis=1)


# ====================================================================== room recipes
def _counter_run(L: _Layout, wall: str, length: float, start: float, stove: bool, sink: bool,
                 depth: float = 0.6, top: float = 0.9) -> list[_Surface]:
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
                    L.surfaces.append(_Surface(b.object_id, frozenset({"burner"}), b.center[0] - 0.1,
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
        L.surfaces.append(_Surface(ctr.object_id, frozenset(tags), srect[0] + 0.03, srect[1] - 0.03,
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


def _kitchen(L: _Layout) -> None:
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
        length = _snap(max(1.8, min(span - 0.1, rng.uniform(0.6, 0.9) * span)))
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
            slen = _snap(rng.uniform(0.4, 0.7) * span)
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


def _chairs(L: _Layout, table: SceneObject, n: int) -> None:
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


def _with_drawers(L: _Layout, furniture: SceneObject, n: int, wall: str | None) -> None:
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


def _living_room(L: _Layout) -> None:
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


def _bedroom(L: _Layout) -> None:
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


def _bathroom(L: _Layout) -> None:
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
            L.surfaces.append(_Surface(L.objects[-2].object_id, frozenset({"shower"}), cx - 0.35, cx + 0.35,
                                       cz - 0.35, cz + 0.35, 0.05))
    toilet = L.against_wall("Toilet", walls="".join(walls), gap=0.15)
    if toilet is not None:
        t, wall = toilet
        L.surfaces.append(_Surface(t.object_id, frozenset({"toilet"}), t.center[0] - 0.12, t.center[0] + 0.12,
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
            L.surfaces.append(_Surface(L.objects[-1].object_id, frozenset({"sink"}), cx - 0.12, cx + 0.12,
                                       cz - 0.12, cz + 0.12, 0.75))
            # counter space left and right of the sink
            if wall in "NS":
                for xa, xb in ((ctr.center[0] - ctr.size[0] / 2 + 0.02, cx - 0.26), (cx + 0.26, ctr.center[0] + ctr.size[0] / 2 - 0.02)):
                    if xb - xa > 0.1:
                        L.surfaces.append(_Surface(ctr.object_id, frozenset({"counter"}), xa, xb, cz - 0.25, cz + 0.25, 0.87))
            else:
                for za, zb in ((ctr.center[2] - ctr.size[2] / 2 + 0.02, cz - 0.26), (cz + 0.26, ctr.center[2] + ctr.size[2] / 2 - 0.02)):
                    if zb - za > 0.1:
                        L.surfaces.append(_Surface(ctr.object_id, frozenset({"counter"}), cx - 0.25, cx + 0.25, za, zb, 0.87))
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


_RECIPES: dict[str, Callable[[_Layout], None]] = {
    "kitchen": _kitchen, "living_room": _living_room, "bedroom": _bedroom, "bathroom": _bathroom,
}


@dataclass(frozen=True)
class GeneratorConfig:
    """Parameters of the built-in scene generator."""

    seed: int = 0  # master seed; each floorplan draws from (seed, floorplan)
    floorplans: tuple[int, ...] = ()  # which floorplans to generate; empty = all 120 of the default rooms
    visibility_check: bool = True  # move (then drop) targets that no reachable state sees
    version: int = GENERATOR_VERSION  # generator version (recorded; changes the output when bumped)


def generate_scene(floorplan: int, seed: int = 0, visibility_check: bool = True,
                   rooms: dict[str, RoomType] | None = None) -> Scene:
    """Generate one built-in floorplan (deterministic in ``seed`` and ``floorplan``)."""
    scene, _ = _generate(floorplan, seed, visibility_check, rooms)
    return scene


def _generate(floorplan: int, seed: int, visibility_check: bool, rooms: dict[str, RoomType] | None = None):
    rooms = DEFAULT_ROOMS if rooms is None else rooms
    room = room_of_floorplan(floorplan, rooms)
    if room.name not in _RECIPES:
        raise KgtoolError(f"the built-in generator has no recipe for room type {room.name!r}; "
                          f"known: {', '.join(_RECIPES)}")
    lo, hi = ROOM_SIDES[room.name]
    min_cells = {"kitchen": 25, "living_room": 60, "bedroom": 35, "bathroom": 18}[room.name]
    target = ITHOR_REACHABLE_CELLS.get(floorplan)
    min_cells = min(min_cells, target) if target else min_cells
    scale, best = 1.0, None
    for attempt in range(SIZE_ATTEMPTS if target else 20):
        rng = np.random.default_rng([seed, floorplan, attempt, _LAYOUT_STREAM])
        big = 1.35 if rng.random() < LARGE_ROOM_PROBABILITY[room.name] else 1.0  # iTHOR's long upper tail of room sizes
        w = lo + (hi - lo) * rng.beta(1.6, 2.4)
        d = lo + (hi - lo) * rng.beta(1.6, 2.4)
        if target:  # the draw gives the aspect; the size follows iTHOR's floorplan
            if attempt == 0:
                scale = float(np.sqrt(target * G * G / (CELL_FILL[room.name] * w * d)))
            w, d = max(1.5, w * scale), max(1.5, d * scale)
        else:
            w, d = big * w, big * d
        L = _Layout(rng, room.name, _snap(w), _snap(d), cut=bool(rng.random() < L_SHAPE_PROBABILITY[room.name]))
        _RECIPES[room.name](L)
        # its own stream, so that the extra instances leave the layout and every other object as they were
        _extra_instances(L, room, np.random.default_rng([seed, floorplan, attempt, _LAYOUT_STREAM, 2]))
        reach = L.reachable()
        if len(reach) < min_cells:
            if target:
                scale *= 1.15
            continue
        if target:
            miss = abs(len(reach) / target - 1.0)
            if best is None or miss < best[0]:
                best = (miss, L, reach)
            if miss > SIZE_TOLERANCE and attempt < SIZE_ATTEMPTS - 1:
                scale *= float(np.clip(np.sqrt(target / len(reach)), 0.7, 1.4))
                continue
            _, L, reach = best
        scene = _scene(L, floorplan, room.name, reach, seed)
        world = None
        if visibility_check:
            scene, world = _ensure_visible(L, scene, floorplan, room.name, reach, seed)
        return scene, world
    if best is not None:
        _, L, reach = best
        scene = _scene(L, floorplan, room.name, reach, seed)
        return _ensure_visible(L, scene, floorplan, room.name, reach, seed) if visibility_check else (scene, None)
    raise KgtoolError(f"FloorPlan{floorplan}: the generator found no layout with {min_cells}+ reachable cells")


def _extra_instances(L: _Layout, room: RoomType, rng: np.random.Generator) -> None:
    """One more visible instance, with EXTRA_INSTANCE_PROBABILITY, of each pickupable target standing on an
    open receptacle, put by the rule that placed it (the same receptacle kinds)."""
    table = EXTRA_INSTANCE_PROBABILITY.get(room.name, {})
    if not table:
        return
    inside = {s.owner for s in L.surfaces if s.inside}
    main, L.rng = L.rng, rng
    try:
        for t in room.targets:
            p = table.get(t, 0.0)
            for o in [o for o in L.objects if o.type == t and o.receptacle and o.receptacle not in inside]:
                tags = L.put_tags.get(o.object_id)
                if p > 0 and tags and rng.random() < p:
                    L.put(t, [g for g in tags if not g.endswith("_in")])
    finally:
        L.rng = main


def _scene(L: _Layout, floorplan: int, room: str, reach: np.ndarray, seed: int) -> Scene:
    for o in L.objects:
        if o.type not in DEFAULT_VOCABULARY:
            raise AssertionError(f"generator used a type outside the vocabulary: {o.type}")
    extras = {
        "room_bounds": [L.x0, L.x1, L.z0, L.z1], "floor_y": 0.0, "wall_height": WALL_HEIGHT,
        "occluders": L.occluders, "generator": {"seed": seed, "version": GENERATOR_VERSION},
    }
    if L.cut is not None:
        extras["cut"] = list(L.cut)
    return Scene(floorplan, room, reach, tuple(L.objects), source="builtin", extras=extras)


def _ensure_visible(L: _Layout, scene: Scene, floorplan: int, room: str, reach: np.ndarray, seed: int):
    """Move targets that no reachable state sees onto receptacles near the reachable floor; drop them after
    three tries. Returns the final scene and its World (reused by the caller)."""
    from kgtool.sim.world import World

    targets = {t for r in DEFAULT_ROOMS.values() for t in r.targets}
    near = []
    for s in L.surfaces:
        if s.inside:
            continue
        dx = np.maximum(np.maximum(s.xmin - reach[:, 0], reach[:, 0] - s.xmax), 0)
        dz = np.maximum(np.maximum(s.zmin - reach[:, 1], reach[:, 1] - s.zmax), 0)
        if np.hypot(dx, dz).min() <= 1.0 and s.y < 1.45:
            near.append(s)
    near_tags = sorted({t for s in near for t in s.tags})
    for round_ in range(4):
        world = World(scene)
        missing = [t for t in sorted({o.type for o in scene.objects} & targets) if not world.goal_mask(t).any()]
        if not missing:
            return scene, world
        for t in missing:
            inside = {s.owner for s in L.surfaces if s.inside}
            movable = [o for o in L.objects if o.type == t and o.receptacle is not None]
            if not movable or round_ == 3:
                for o in (o for o in L.objects if o.type == t):
                    L.remove(o)  # fixed in place (furniture, wall-mounted) or out of tries: drop it
                continue
            for o in movable:
                if o.receptacle not in inside:
                    L.remove(o)
            L.put(t, near_tags, among=near)
        scene = _scene(L, floorplan, room, reach, seed)
    return scene, World(scene)


def generate_scenes(cfg: GeneratorConfig = GeneratorConfig(), progress: Callable[[int], None] | None = None,
                    with_worlds: bool = False):
    """Generate the built-in set. Returns a list of Scenes (or (Scene, World | None) pairs with ``with_worlds``)."""
    plans = cfg.floorplans or tuple(fp for r in DEFAULT_ROOMS.values() for fp in r.floorplans)
    out = []
    for fp in plans:
        scene, world = _generate(fp, cfg.seed, cfg.visibility_check)
        out.append((scene, world) if with_worlds else scene)
        if progress is not None:
            progress(1)
    return out
