"""The scene data model (``Scene``, ``SceneObject``, object ids): defined by the simulator layer in
``kgtool.sim.scene`` and kept here under its documented name, so that scenes code and the other stages read as
``from kgtool.scenes.model import Scene``."""

from kgtool.sim.scene import (
    AGENT_Y,
    GRID_SIZE,
    Scene,
    SceneObject,
    make_object_id,
    parse_object_id,
)

__all__ = ["AGENT_Y", "GRID_SIZE", "Scene", "SceneObject", "make_object_id", "parse_object_id"]
