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

from dataclasses import dataclass
from typing import Callable

import numpy as np

from kgtool.errors import KgtoolError
from kgtool.scenes.calibration import ITHOR_REACHABLE_CELLS
from kgtool.scenes.layout import WALL_HEIGHT, G, Layout, largest_component, snap
from kgtool.scenes.model import Scene
from kgtool.scenes.recipes import RECIPES
from kgtool.sim.world import World
from kgtool.vocab import DEFAULT_ROOMS, DEFAULT_VOCABULARY, RoomType, floorplan_id, room_of_floorplan

__all__ = ["GENERATOR_VERSION", "GeneratorConfig", "generate_scene", "generate_scenes", "largest_component"]

GENERATOR_VERSION = 3  # 2: extra visible instances of pickupable targets; 3: each floorplan sized like iTHOR's
_LAYOUT_STREAM = 1  # the random stream of the layout draws (version 1's; version 2 kept its rooms)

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
    if room.name not in RECIPES:
        raise KgtoolError(f"the built-in generator has no recipe for room type {room.name!r}; "
                          f"known: {', '.join(RECIPES)}")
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
        L = Layout(rng, room.name, snap(w), snap(d), cut=bool(rng.random() < L_SHAPE_PROBABILITY[room.name]))
        RECIPES[room.name](L)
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
    raise KgtoolError(f"{floorplan_id(floorplan)}: the generator found no layout with {min_cells}+ reachable cells")


def _extra_instances(L: Layout, room: RoomType, rng: np.random.Generator) -> None:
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


def _scene(L: Layout, floorplan: int, room: str, reach: np.ndarray, seed: int) -> Scene:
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


def _ensure_visible(L: Layout, scene: Scene, floorplan: int, room: str, reach: np.ndarray, seed: int):
    """Move targets that no reachable state sees onto receptacles near the reachable floor; drop them after
    three tries. Returns the final scene and its World (reused by the caller)."""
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
