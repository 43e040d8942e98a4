"""The progress display of the rendering, pretraining and feature-extraction loops (kgtool.console's, with the
interface these loops use)."""

from __future__ import annotations

from typing import Any

from kgtool.console import ProgressDisplay


class Progress:
    """``with Progress(enabled) as p: t = p.task("what", total); p.advance(t, k)``."""

    def __init__(self, enabled: bool = True):
        self.enabled = enabled
        self._display = ProgressDisplay(enabled)

    def __enter__(self) -> "Progress":
        self._display.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self._display.__exit__(*exc)

    def task(self, description: str, total: int) -> Any:
        return self._display.task(description, total)

    def advance(self, task: Any, k: int = 1, description: str | None = None, rate: str | None = None) -> None:
        self._display.advance(task, k, description=description, detail=rate)
