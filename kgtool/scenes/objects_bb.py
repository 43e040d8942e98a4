"""MJOLNIR's per-state boxes, ``objects_bb.json``, in both layouts kgtool meets.

* the release's (cassieqiuyd/MJOLNIR reads it in ``MJOLNIR_O.list_from_raw_obj``): ``{state key: {object
  type: [x1, y1, x2, y2, x1, y1, x2, y2, ...]}}``, one flat list per type with the visible instances one after
  another, and an entry (``{}`` when nothing is visible) for every state, since the release indexes each;
* kgtool's older SAVN export: ``{state key: {objectId: [x1, y1, x2, y2]}}`` for the states where something is
  visible.

:func:`release_boxes` writes the first from a World; :func:`read_boxes` reads either (even mixed) into
``{state key: {objectId: box}}``, assigning a type's boxes to its visible instances in object order (the order
:func:`release_boxes` writes them in).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, Sequence

from kgtool.errors import KgtoolError
from kgtool.scenes.model import parse_object_id

_TYPE_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


def release_boxes(world: Any, digits: int = 3) -> dict[str, dict[str, list[float]]]:
    """``{state key: {type: flat boxes}}`` for every state of ``world``, instances in object order."""
    states, objects = world.states, world.objects
    ptr, obj, box = world.visible_ptr, world.visible_obj, world.visible_box
    out: dict[str, dict[str, list[float]]] = {}
    for s in range(world.n_states):
        a, b = int(ptr[s]), int(ptr[s + 1])
        row: dict[str, list[float]] = {}
        for j in sorted(range(a, b), key=lambda j: int(obj[j])):
            row.setdefault(objects[int(obj[j])].type, []).extend(round(float(v), digits) for v in box[j])
        out[states[s]] = row
    return out


def _numbers(value: Any, where: str) -> list[float]:
    if not isinstance(value, list) or not value or len(value) % 4:
        n = len(value) if isinstance(value, list) else None
        what = f"{n} numbers" if n is not None else "not a list"
        raise KgtoolError(f"{where}: {what}; expected 4 numbers per instance (x1, y1, x2, y2)")
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise KgtoolError(f"{where}: {v!r} is not a finite number")
        out.append(float(v))
    return out


def key_kind(key: str) -> str:
    """``objectId`` (``Type|x|y|z``), ``type`` (an identifier such as ``CounterTop``) or ``bad``."""
    if "|" in key:
        return "objectId"
    return "type" if _TYPE_NAME.match(key) else "bad"


def read_boxes(path: Path, boxes: Any, id_map: dict[str, str], source_type: dict[str, str],
               visible: dict[str, Sequence[str]], warnings: list[str] | None = None
               ) -> dict[str, dict[str, list[float]]]:
    """``objects_bb.json`` (either layout) -> ``{state key: {scene objectId: [x1, y1, x2, y2]}}``.

    ``id_map``: source objectId -> scene objectId (objects dropped by the type map are absent, their boxes
    ignored), in the scene's object order; ``source_type``: source objectId -> its type in the file;
    ``visible``: source objectId -> the state keys it is visible from. A type whose box count differs from
    the number of its instances visible there keeps no stored boxes in that state (the simulator projects
    them); the count of such cases is one warning.
    """
    if not isinstance(boxes, dict):
        raise KgtoolError(f"{path}: expected an object "
                          "{state key: {object type or objectId: [x1, y1, x2, y2, ...]}}")
    instances: dict[tuple[str, str], list[str]] = {}
    for oid in id_map:
        for k in visible.get(oid, ()):
            instances.setdefault((str(k), source_type[oid]), []).append(oid)
    out: dict[str, dict[str, list[float]]] = {}
    mismatched = 0
    for k, per in boxes.items():
        if not isinstance(per, dict):
            raise KgtoolError(f"{path}: state {k!r}: expected {{object type or objectId: [x1, y1, x2, y2, ...]}}")
        row: dict[str, list[float]] = {}
        for key, value in per.items():
            kind = key_kind(str(key))
            where = f"{path}: state {k}, {key}"
            if kind == "bad":
                raise KgtoolError(f"{path}: state {k}: key {key!r} is neither an object type nor an objectId")
            nums = _numbers(value, where)
            if kind == "objectId":
                try:
                    parse_object_id(str(key))
                except KgtoolError as exc:
                    raise KgtoolError(f"{path}: state {k}: {exc}") from None
                if len(nums) != 4:
                    raise KgtoolError(f"{where}: {len(nums)} numbers for one objectId; expected 4 (x1, y1, x2, y2)")
                if key in id_map:
                    row[id_map[key]] = nums
                continue
            ids = [i for i in instances.get((str(k), str(key)), ()) if i in id_map]
            if len(ids) * 4 != len(nums):
                mismatched += bool(ids)
                continue
            for n, oid in enumerate(ids):
                row[id_map[oid]] = nums[4 * n:4 * n + 4]
        out[str(k)] = row
    if mismatched and warnings is not None:
        warnings.append(f"{path}: {mismatched} (state, type) box lists do not match the number of instances "
                        f"visible there; those boxes are projected from the objects instead")
    return out
