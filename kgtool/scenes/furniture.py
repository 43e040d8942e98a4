"""Furniture pieces more than one room recipe uses: chairs around a table, drawers across a piece's front."""

from __future__ import annotations

from kgtool.scenes.layout import Layout
from kgtool.scenes.model import SceneObject


def chairs(L: Layout, table: SceneObject, n: int) -> None:
    """``n`` chairs on free sides of ``table``, facing it."""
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


def with_drawers(L: Layout, furniture: SceneObject, n: int, wall: str | None) -> None:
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
