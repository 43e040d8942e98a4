"""Where ``kgtool scenes scrape`` gets its controller: AI2-THOR's, or the simulator double.

A *controller source* has ``identity() -> dict`` (what produces the data, part of the artifact's fingerprint;
cheap, it starts nothing) and ``start(config, first_scene) -> controller``. The controller answers
``reset(scene=...)``, ``step(action=..., **args)`` and ``stop()`` as ``ai2thor.controller.Controller`` does.
"""

from __future__ import annotations

from typing import Any

from kgtool.errors import KgtoolError
from kgtool.sim.thor_double import ThorDouble

INSTALL_HINT = "install it with: pip install 'kgtool[thor]' (ai2thor 5.x)"
PLATFORMS = ("x11", "cloud")


class AI2ThorSource:
    """A live ``ai2thor.controller.Controller`` with the scrape's camera settings.

    ``config.platform`` ``cloud`` uses AI2-THOR's CloudRendering (headless, Vulkan, no X server); ``x11`` (the
    default) needs an X server (``config.x_display``, else ``$DISPLAY``; docs/scenes.md shows Xvfb)."""

    def __init__(self, platform: str = "x11", x_display: str | None = None):
        if platform not in PLATFORMS:
            raise KgtoolError(f"unknown platform {platform!r}; use one of: {', '.join(PLATFORMS)}")
        self.platform, self.x_display = platform, x_display

    def identity(self) -> dict[str, Any]:
        try:
            import ai2thor  # lazy: ai2thor
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.split(".")[0] == "ai2thor":
                raise KgtoolError(f"AI2-THOR is not installed; {INSTALL_HINT}") from None
            raise
        return {"controller": "ai2thor", "ai2thor": getattr(ai2thor, "__version__", "unknown")}

    def start(self, config, first_scene: str):
        from ai2thor.controller import Controller  # lazy: ai2thor

        kwargs: dict[str, Any] = dict(
            scene=first_scene, gridSize=config.grid_size, fieldOfView=config.fov,
            visibilityDistance=config.visibility_distance, width=config.width, height=config.height,
            rotateStepDegrees=config.rotation_step, snapToGrid=True, renderInstanceSegmentation=True,
        )
        if self.platform == "cloud":
            from ai2thor.platform import CloudRendering  # lazy: ai2thor

            kwargs["platform"] = CloudRendering
        elif self.x_display:
            kwargs["x_display"] = self.x_display
        try:
            return Controller(**kwargs)
        except ValueError as exc:  # AI2-THOR's answer to a scene its build does not have
            raise KgtoolError(f"AI2-THOR: {' '.join(str(exc).split())[:300]}") from None
        except Exception as exc:  # Unity failed to start: one line with AI2-THOR's reason
            raise KgtoolError(f"AI2-THOR did not start ({type(exc).__name__}: {' '.join(str(exc).split())[:240]}); "
                              f"a machine without a display needs --platform cloud or an X server "
                              f"(docs/scenes.md)") from None


class DoubleSource:
    """:class:`kgtool.sim.thor_double.ThorDouble` over a loaded scene set: for tests and dry runs (the data
    it produces is kgtool's simulator, not AI2-THOR)."""

    def __init__(self, scene_set, **double_kwargs: Any):
        self.scene_set = scene_set
        self.double_kwargs = double_kwargs

    def identity(self) -> dict[str, Any]:
        a = self.scene_set.artifact
        return {"controller": "kgtool-double", "scenes": a.ref if a is not None else None,
                "scenes_fingerprint": a.manifest.get("fingerprint") if a is not None else None}

    def start(self, config, first_scene: str):
        ctrl = ThorDouble(self.scene_set.scenes, gridSize=config.grid_size, fieldOfView=config.fov,
                          visibilityDistance=config.visibility_distance, width=config.width, height=config.height,
                          rotateStepDegrees=config.rotation_step, horizons=config.horizons, **self.double_kwargs)
        ctrl.reset(first_scene)
        return ctrl
