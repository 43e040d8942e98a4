"""The build-m stage's configuration: the one place its options are named, defaulted, documented and checked.

``MConfig.check`` checks what needs nothing else (radius, distance, counting unit);
``kgtool.rewards.stage.plan_rooms`` checks it against the vocabulary and the rooms before any scene is loaded,
and ``resolve_config`` fills in the room's defaults against the scene source, once per room.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from kgtool.errors import KgtoolError

DISTANCES = ("3d", "floor")
COUNT_UNITS = ("targets", "pairs")


def check_counting(radius: float, distance: str, count: str, prefix: str = "") -> None:
    """The one check of the counting parameters; ``prefix`` ``"--"`` names them as options in the message."""
    if not (isinstance(radius, (int, float)) and not isinstance(radius, bool) and math.isfinite(radius)
            and radius > 0):
        shown = f"{radius:g}" if isinstance(radius, (int, float)) else repr(radius)
        raise KgtoolError(f"{prefix}radius must be a positive number of metres, not {shown}")
    if distance not in DISTANCES:
        raise KgtoolError(f"unknown {prefix}distance {distance!r}; use {' or '.join(DISTANCES)}")
    if count not in COUNT_UNITS:
        raise KgtoolError(f"unknown {prefix}count {count!r}; use {' or '.join(COUNT_UNITS)}")


@dataclass(frozen=True)
class MConfig:
    """Parameters of one partial reward matrix (``kgtool build-m``)."""

    room: str = "kitchen"
    """Room type (kitchen, living_room, bedroom, bathroom, or one of a --rooms file)."""
    radius: float = 1.0
    """A target instance is near a parent instance when their centres are at most this many metres apart."""
    distance: str = "3d"
    """"3d": Euclidean distance between object centres; "floor": distance on the x-z floor plane."""
    count: str = "targets"
    """"targets": target instances with >= 1 instance of the parent type near; "pairs": target-parent pairs."""
    targets: tuple[str, ...] | None = None
    """Target types (rows); default the paper's list for the room."""
    parents: tuple[str, ...] | None = None
    """Parent types (columns); default the paper's list for the room."""
    floorplans: tuple[int, ...] | None = None
    """Floorplans to count over; default the room's `split` floorplans present in the source."""
    split: str = "train"
    """Which split gives the default floorplans (train = the first 20, as in the paper)."""

    def check(self) -> None:
        """Check the fields that need nothing else (radius, distance, counting unit); one line on error.

        The stage calls it after the room and split checks (``kgtool.rewards.stage``), so that a bad room is
        reported first."""
        check_counting(self.radius, self.distance, self.count, prefix="--")
