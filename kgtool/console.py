"""What every stage prints besides its results: the progress display and the standard "reusing" line.

``ProgressDisplay`` is the one progress display of kgtool. On a terminal it is a rich bar on stderr; when stderr
is not a terminal (a log file, CI) it prints one complete summary line per task every ``interval_s`` seconds and
a last one when the task ends, so a log never holds a line cut at the terminal width mid-number.
"""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from typing import IO, Any, Callable, Iterator


def reusing_message(ref: str, redo: str = "rebuilds") -> str:
    """The line a stage prints when it reuses an up-to-date version (``redo``: what --force would do)."""
    return f"reusing {ref} (inputs and parameters unchanged; --force {redo})"


def _size(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} GB"  # pragma: no cover - the loop always returns


def _clock(seconds: float) -> str:
    s = int(seconds)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


@dataclass
class _Task:
    description: str
    total: float | None
    completed: float
    unit: str
    detail: str
    started: float
    logged: float
    rich_id: Any = None
    finished: bool = False
    last_logged: tuple[float, float | None, str, str] | None = None  # what the last summary line showed

    def state(self) -> tuple[float, float | None, str, str]:
        return (self.completed, self.total, self.description, self.detail)

    def summary(self, now: float) -> str:
        fmt = _size if self.unit == "bytes" else (lambda v: f"{v:,.0f}")
        unit = "" if self.unit in ("", "bytes") else f" {self.unit}"
        done = fmt(self.completed)
        if self.total:
            line = f"{self.description}: {done}/{fmt(self.total)}{unit} ({100 * self.completed / self.total:.0f} %)"
        else:
            line = f"{self.description}: {done}{unit}"
        if self.detail:
            line += f", {self.detail}"
        return line + f" [{_clock(now - self.started)}]"


class ProgressDisplay:
    """``with ProgressDisplay(enabled) as p: t = p.task("counting", total=n); p.advance(t)``.

    ``enabled=False`` shows nothing. ``unit="bytes"`` shows sizes and a transfer speed; ``detail`` is free text
    after the counts (e.g. the training success rate). ``log(text)`` prints a line above the bar.
    """

    def __init__(self, enabled: bool = True, *, interval_s: float = 30.0, transient: bool = False,
                 stream: IO[str] | None = None, clock: Callable[[], float] = time.monotonic):
        self.enabled = enabled
        self.interval_s = interval_s
        self.transient = transient
        self._stream = stream
        self._clock = clock
        self._tasks: list[_Task] = []
        self._rich: Any = None

    @property
    def stream(self) -> IO[str]:
        return self._stream if self._stream is not None else sys.stderr

    @property
    def live(self) -> bool:
        """True when shown as a rich bar (a terminal), False for summary lines (or when disabled)."""
        return self._rich is not None

    def __enter__(self) -> "ProgressDisplay":
        if self.enabled and self.stream.isatty():
            from rich.console import Console  # lazy: rich
            from rich.progress import (  # lazy: rich
                BarColumn,
                DownloadColumn,
                MofNCompleteColumn,
                Progress,
                ProgressColumn,
                TextColumn,
                TimeElapsedColumn,
                TransferSpeedColumn,
            )

            class _Counts(ProgressColumn):  # bytes as sizes, anything else as "done/total"
                def __init__(self):
                    super().__init__()
                    self._bytes, self._n = DownloadColumn(), MofNCompleteColumn()

                def render(self, task):
                    return (self._bytes if task.fields.get("unit") == "bytes" else self._n).render(task)

            class _Speed(TransferSpeedColumn):
                def render(self, task):
                    return super().render(task) if task.fields.get("unit") == "bytes" else ""

            self._rich = Progress(TextColumn("{task.description}"), BarColumn(), _Counts(), _Speed(),
                                  TextColumn("{task.fields[detail]}"), TimeElapsedColumn(),
                                  console=Console(file=self.stream), transient=self.transient)
            self._rich.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._rich is not None:
            self._rich.stop()
            self._rich = None
        elif self.enabled:
            for t in self._tasks:
                self._finish(t)

    def task(self, description: str, total: float | None = None, *, completed: float = 0, unit: str = "",
             detail: str = "") -> _Task | None:
        """A new task (None when disabled); ``total`` None: unknown (a count without a percentage)."""
        if not self.enabled:
            return None
        now = self._clock()
        t = _Task(description, total, completed, unit, detail, now, now)
        if self._rich is not None:
            t.rich_id = self._rich.add_task(description, total=total, completed=completed, unit=unit, detail=detail)
        self._tasks.append(t)
        return t

    def update(self, task: _Task | None, *, advance: float = 0, completed: float | None = None,
               total: float | None = None, description: str | None = None, detail: str | None = None) -> None:
        """Move ``task`` on; on a log, a summary line once per interval."""
        if task is None:
            return
        if completed is not None:
            task.completed = completed
        task.completed += advance
        if total is not None:
            task.total = total
        if description is not None:
            task.description = description
        if detail is not None:
            task.detail = detail
        if self._rich is not None:
            self._rich.update(task.rich_id, completed=task.completed, total=task.total,
                              description=task.description, detail=task.detail)
            return
        now = self._clock()
        if now - task.logged >= self.interval_s:
            task.logged = now
            self._summary(task, now)

    def advance(self, task: _Task | None, k: float = 1, **kw: Any) -> None:
        """``update(task, advance=k, ...)``."""
        self.update(task, advance=k, **kw)

    def finish(self, task: _Task | None) -> None:
        """End a task now (its last summary line on a log); tasks still open end with the display."""
        if task is not None and self._rich is None and self.enabled:
            self._finish(task)

    def bytes_task(self, description: str) -> Callable[[int, int], None] | None:
        """A task reading a file: its ``update(done_bytes, total_bytes)``, or None when disabled."""
        task = self.task(description, None, unit="bytes")
        if task is None:
            return None
        return lambda done, total: self.update(task, completed=done, total=total)

    def log(self, text: str) -> None:
        """A line above the bar (or a plain line on a log)."""
        if self._rich is not None:
            self._rich.console.print(text, markup=False, highlight=False)
        elif self.enabled:
            self._print(text)

    def _finish(self, task: _Task) -> None:
        if not task.finished:
            task.finished = True
            if task.last_logged != task.state():  # the last line, unless it already showed this
                self._summary(task, self._clock())

    def _summary(self, task: _Task, now: float) -> None:
        task.last_logged = task.state()
        self._print(task.summary(now))

    def _print(self, line: str) -> None:
        print(line, file=self.stream, flush=True)


@contextmanager
def progress_bar(enabled: bool, description: str, total: float | None = None, *, unit: str = "",
                 transient: bool = True) -> Iterator[Callable[..., None]]:
    """One task under a ``ProgressDisplay``; yields ``advance(k=1)``."""
    with ProgressDisplay(enabled, transient=transient) as display:
        task = display.task(description, total, unit=unit)
        yield lambda k=1: display.advance(task, k)


@contextmanager
def byte_progress(enabled: bool, description: str, *,
                  transient: bool = True) -> Iterator[Callable[[int, int], None] | None]:
    """One file read under a ``ProgressDisplay``; yields ``update(done_bytes, total_bytes)`` (None: disabled)."""
    with ProgressDisplay(enabled, transient=transient) as display:
        yield display.bytes_task(description)
