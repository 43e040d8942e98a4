"""Top-down maps of a scene (``kgtool scenes show``): reachable grid, walls, objects by type, an agent pose."""

from __future__ import annotations

import math
from pathlib import Path

from kgtool.figures import pyplot
from kgtool.scenes.model import Scene


def draw_map(scene: Scene, path: Path, world=None, state: int | None = None, label_small: bool = True) -> Path:
    """Write a PNG map of ``scene``. With ``world`` and ``state``: the agent, its view cone (visibility
    distance, field of view) and the objects visible from that state highlighted."""
    plt = pyplot()
    from matplotlib.patches import Polygon, Rectangle, Wedge  # lazy: matplotlib

    r = scene.reachable
    objs = list(scene.objects)
    xs = [*r[:, 0], *(o.center[0] for o in objs)]
    zs = [*r[:, 1], *(o.center[2] for o in objs)]
    bounds = scene.extras.get("room_bounds")
    if bounds:
        xs += [bounds[0], bounds[1]]
        zs += [bounds[2], bounds[3]]
    w, h = max(xs) - min(xs) + 1.0, max(zs) - min(zs) + 1.0
    scale = 9.0 / max(w, h)
    fig, ax = plt.subplots(figsize=(max(4.0, w * scale + 1), max(4.0, h * scale + 0.6)), dpi=120)
    g = scene.grid_size
    for x, z in r.tolist():
        ax.add_patch(Rectangle((x - g / 2, z - g / 2), g, g, facecolor="#dfeedd", edgecolor="#c5dcc2", lw=0.4))
    ax.plot(r[:, 0], r[:, 1], ".", color="#7a9c76", ms=2)
    for occ in scene.extras.get("occluders") or []:
        (cx, _, cz), (sx, _, sz) = occ["center"], occ["size"]
        ax.add_patch(Rectangle((cx - sx / 2, cz - sz / 2), sx, sz, facecolor="#555555", edgecolor="none"))
    visible_ids: set[str] = set()
    if world is not None and state is not None:
        visible_ids = {o.object_id for o, _ in world.visible(state)}
    cmap = plt.get_cmap("tab20")
    types = sorted({o.type for o in objs})
    colour = {t: cmap(i % 20) for i, t in enumerate(types)}
    # large things first so that small ones are drawn on top
    for o in sorted(objs, key=lambda o: -o.size[0] * o.size[2]):
        cx, cy, cz = o.center
        sx, _, sz = o.size
        seen = o.object_id in visible_ids
        ax.add_patch(Rectangle((cx - sx / 2, cz - sz / 2), sx, sz, facecolor=colour[o.type],
                               alpha=0.9 if seen else 0.45,
                               edgecolor="red" if seen else "black", lw=1.6 if seen else 0.4))
        small = sx * sz < 0.05
        if label_small or not small or seen:
            ax.annotate(o.type, (cx, cz), fontsize=4.5 if small else 6, ha="center", va="center",
                        color="darkred" if seen else "black", fontweight="bold" if seen else "normal")
    title = f"{scene.scene_id} ({scene.room_type}, {scene.source}): {len(r)} reachable cells, {len(objs)} objects"
    if world is not None and state is not None:
        x, _, z, rot, hor = world.pose(state)
        d = world.config.visibility_distance
        half = world.config.fov / 2
        # matplotlib angles: counter-clockwise from +x; AI2-THOR rotation: clockwise from +z
        heading = 90.0 - rot
        ax.add_patch(Wedge((x, z), d, heading - half, heading + half, facecolor="gold", alpha=0.25, edgecolor="orange"))
        fx, fz = math.sin(math.radians(rot)), math.cos(math.radians(rot))  # heading on the floor
        px, pz = fz, -fx  # to the agent's right
        ax.add_patch(Polygon([(x + 0.25 * fx, z + 0.25 * fz), (x - 0.1 * fx + 0.1 * px, z - 0.1 * fz + 0.1 * pz),
                              (x - 0.1 * fx - 0.1 * px, z - 0.1 * fz - 0.1 * pz)], color="darkorange"))
        title += f"\nagent at {world.states[state]}: {len(visible_ids)} objects visible"
    ax.set_title(title, fontsize=8)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_aspect("equal")
    ax.set_xlim(min(xs) - 0.5, max(xs) + 0.5)
    ax.set_ylim(min(zs) - 0.5, max(zs) + 0.5)
    ax.grid(True, lw=0.2)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)
    return path
