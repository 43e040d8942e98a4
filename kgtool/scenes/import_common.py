"""What the real-scene importers share: room of a floorplan, box sizes, checked numbers and objects, the
checked :class:`~kgtool.scenes.model.Scene`.

The importers (:mod:`kgtool.scenes.import_alfred`, :mod:`kgtool.scenes.import_thor`,
:mod:`kgtool.scenes.import_savn`) each return a list of :class:`kgtool.scenes.model.Scene`. Problems with the
input raise :class:`KgtoolError` with one line naming the file and the item at fault. Types are mapped onto the
vocabulary with :class:`kgtool.scenes.typemap.TypeMapper` (what could not be mapped is counted in
``mapper.unmapped`` for the caller to report). Boxes come from the source when it has them, otherwise from the
size table :data:`kgtool.scenes.sizes.DEFAULT_SIZES` centred on the object's position.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from kgtool.errors import KgtoolError
from kgtool.scenes.model import AGENT_Y, Scene, SceneObject
from kgtool.vocab import floorplan_id, room_of_floorplan

# AGENT_Y is re-exported: the importers take it from here with the rest
__all__ = ["AGENT_Y", "FALLBACK_SIZE", "checked_scene", "dedupe", "finite", "json_object", "room_name", "size_of"]

FALLBACK_SIZE = (0.3, 0.3, 0.3)


def room_name(floorplan: int) -> str:
    """The room type of a floorplan number (one error line for a number outside every room)."""
    try:
        return room_of_floorplan(floorplan).name
    except KgtoolError:
        raise KgtoolError(f"{floorplan_id(floorplan)}: unknown floorplan (not in any room type: kitchens 1-30, "
                          f"living rooms 201-230, bedrooms 301-330, bathrooms 401-430)") from None


def size_of(t: str, sizes: dict[str, tuple[float, float, float]]) -> tuple[float, float, float]:
    """The box size of type ``t`` from ``sizes`` (a small default box for types it lacks)."""
    return tuple(sizes.get(t, FALLBACK_SIZE))  # type: ignore[return-value]


def checked_scene(floorplan: int, room: str, reachable: np.ndarray, objects: list[SceneObject], source: str,
                  where: Path, extras: dict[str, Any], grid_size: float = 0.25) -> Scene:
    """A :class:`Scene`, its own check failures named after the source file ``where``."""
    try:
        return Scene(floorplan, room, reachable, tuple(objects), source=source, extras=extras, grid_size=grid_size)
    except KgtoolError as exc:
        raise KgtoolError(f"{where}: {exc}") from None


def dedupe(objects: list[SceneObject]) -> list[SceneObject]:
    """The objects without repeats (same type at the same centre to the centimetre, or the same object id)."""
    seen: set[tuple[str, tuple[float, ...]]] = set()
    out: list[SceneObject] = []
    for o in objects:
        key = (o.type, tuple(round(c, 2) for c in o.center))
        if key in seen:
            continue
        ids = {x.object_id for x in out}
        if o.object_id in ids:
            continue
        seen.add(key)
        out.append(o)
    return out


def finite(values, where: str, n: int | None = None) -> tuple[float, ...]:
    """``values`` as floats, all finite (and ``n`` of them when given); one error line otherwise."""
    try:
        vals = tuple(float(v) for v in values)
    except (TypeError, ValueError, OverflowError):
        raise KgtoolError(f"{where}: position is not numeric ({str(values)[:80]})") from None
    if not all(math.isfinite(v) for v in vals):
        raise KgtoolError(f"{where}: NaN or infinite position {str(values)[:80]}")
    if n is not None and len(vals) != n:
        raise KgtoolError(f"{where}: expected {n} numbers, got {len(vals)}")
    return vals


def json_object(value: Any, where: str) -> dict:
    """A JSON object of a source file (``{}`` when absent); anything else is one error line."""
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise KgtoolError(f"{where}: expected a JSON object, got {type(value).__name__}")
    return value
