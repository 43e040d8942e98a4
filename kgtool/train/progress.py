"""The progress display of a training run (a bar on a terminal, one summary line a minute in a log)."""

from __future__ import annotations

from kgtool.console import ProgressDisplay


class TrainProgress:
    """The training progress line: episodes of the budget, or seconds of ``--minutes``; log lines above it."""

    def __init__(self, enabled: bool, total: int | None, minutes: float | None, start: int):
        self.enabled = enabled
        self.by_time = total is None
        if total is None:
            assert minutes is not None  # a run without an episode budget has --minutes
            self.total = float(minutes * 60)
        else:
            self.total = float(total)
        self._p = ProgressDisplay(enabled).__enter__()  # a bar on a terminal, one summary line a minute in a log
        self._p.interval_s = 60.0
        self._task = self._p.task("train", self.total, completed=0 if self.by_time else start,
                                  unit="s" if self.by_time else "episodes", detail="starting")

    def update(self, text: str, episodes: int, elapsed: float) -> None:
        self._p.update(self._task, detail=text, completed=min(self.total, elapsed if self.by_time else episodes))

    def log(self, text: str) -> None:
        self._p.log(text)

    def stop(self) -> None:
        self._p.__exit__(None, None, None)
