"""The working geometry of one built-in room being generated (``kgtool.scenes.generator``): the shell and
its walls, floor footprints, placement against walls, in the room and on wall mounts, receptacle surfaces and
small objects put on them, and the reachable grid."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

from kgtool.scenes.model import GRID_SIZE, SceneObject, make_object_id
from kgtool.scenes.sizes import DEFAULT_SIZES

WALL_HEIGHT = 2.6
WALL_THICKNESS = 0.1
AGENT_RADIUS = 0.2
G = GRID_SIZE


def snap(v: float) -> float:
    return round(v / G) * G


@dataclass
class Surface:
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


class Layout:
    """The working state of one room being generated."""

    def __init__(self, rng: np.random.Generator, room: str, width: float, depth: float, cut: bool):
        self.rng = rng
        self.room = room
        self.x0 = -snap(width / 2)
        self.x1 = self.x0 + width
        self.z0 = -snap(depth / 2)
        self.z1 = self.z0 + depth
        self.blocks: list[tuple[float, float, float, float]] = []  # floor footprints (and the cut corner)
        self.objects: list[SceneObject] = []
        self.surfaces: list[Surface] = []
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
            cw = snap(rng.uniform(1.0, width * 0.4))
            cd = snap(rng.uniform(1.0, depth * 0.4))
            right, top = rng.random() < 0.5, rng.random() < 0.5
            xa, xb = (self.x1 - cw, self.x1) if right else (self.x0, self.x0 + cw)
            za, zb = (self.z1 - cd, self.z1) if top else (self.z0, self.z0 + cd)
            self.cut = (xa, xb, za, zb)
            self.blocks.append(self.cut)
            self.occluders.append({"center": [(xa + xb) / 2, WALL_HEIGHT / 2, (za + zb) / 2],
                                   "size": [xb - xa, WALL_HEIGHT, zb - za]})

    # ---------------------------------------------------------------- objects
    def add(self, otype: str, center: Sequence[float], size: Sequence[float],
            receptacle: str | None = None) -> SceneObject:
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
            xa = (self.rng.uniform(self.x0 + margin, self.x1 - margin - w) if self.x1 - self.x0 > w + 2 * margin
                  else None)
            za = (self.rng.uniform(self.z0 + margin, self.z1 - margin - d) if self.z1 - self.z0 > d + 2 * margin
                  else None)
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
                   y: float | None = None, height_limit: float = 2.0) -> Surface:
        cx, cy, cz = o.center
        sx, sy, sz = o.size
        s = Surface(o.object_id, frozenset(tags), cx - sx / 2 + inset, cx + sx / 2 - inset,
                     cz - sz / 2 + inset, cz + sz / 2 - inset,
                     (cy + sy / 2) if y is None else y, inside, height_limit)
        self.surfaces.append(s)
        return s

    def put(self, otype: str, tags: Sequence[str], tries: int = 60,
            among: Sequence[Surface] | None = None) -> SceneObject | None:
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
    from scipy.ndimage import label  # lazy: scipy

    labels, n = label(ok)
    if n == 0:
        return np.zeros((0, 2))
    counts = np.bincount(labels.ravel())
    counts[0] = 0
    keep = labels == int(np.argmax(counts))
    return np.stack([gx[keep], gz[keep]], axis=1)
