"""A small rich progress display on stderr (nothing when disabled), used by the rendering, pretraining and
feature-extraction loops."""

from __future__ import annotations

import sys
from typing import Any


class Progress:
    """``with Progress(enabled) as p: t = p.task("what", total); p.advance(t, k)``."""

    def __init__(self, enabled: bool = True):
        self.enabled = enabled
        self._progress: Any = None

    def __enter__(self) -> "Progress":
        if self.enabled:
            from rich.console import Console
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress as RichProgress, TextColumn,
                                       TimeElapsedColumn, TimeRemainingColumn)

            self._progress = RichProgress(
                TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[rate]}"),
                TimeElapsedColumn(), TimeRemainingColumn(), console=Console(file=sys.stderr), transient=False,
            )
            self._progress.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        if self._progress is not None:
            self._progress.__exit__(*exc)

    def task(self, description: str, total: int) -> Any:
        if self._progress is None:
            return None
        return self._progress.add_task(description, total=total, rate="")

    def advance(self, task: Any, k: int = 1, description: str | None = None, rate: str | None = None) -> None:
        if self._progress is None or task is None:
            return
        kw: dict[str, Any] = {}
        if description is not None:
            kw["description"] = description
        if rate is not None:
            kw["rate"] = rate
        self._progress.update(task, advance=k, **kw)
