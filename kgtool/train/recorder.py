"""What a training run records in its folder: ``episodes.csv``, ``validation.csv`` and TensorBoard scalars.

The training loop (:mod:`kgtool.train.loop`) decides what happened; :class:`Recorder` is the one place that
knows the files' columns and number formats, so a run resumed by another kgtool appends rows of the same form.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from kgtool.train.run_folder import EPISODE_FIELDS, VAL_FIELDS, graph_active_columns, train_sr_columns, truncate_csv


class Recorder:
    """The logs of a run folder: a row of ``episodes.csv`` per episode, a row of ``validation.csv`` per
    validation, TensorBoard scalars under ``tensorboard/`` (none when tensorboard is not installed).

    ``validation.csv`` can be written at any time; ``episodes.csv`` and TensorBoard between :meth:`open` and
    :meth:`close` (one training session).
    """

    def __init__(self, run_dir: Path, types: Sequence[str]):
        """``types``: the object types by index (an episode record's ``target``)."""
        self.run_dir = run_dir
        self.types = types
        self._fh: IO[str] | None = None
        self._rows: csv.DictWriter | None = None
        self._tb: Any = None  # torch.utils.tensorboard.SummaryWriter

    def open(self, episodes: int) -> None:
        """Start a session at ``episodes`` trained: append to ``episodes.csv`` (its header first when new) and
        open TensorBoard's writer, which drops the events a killed session wrote after that episode."""
        path = self.run_dir / "episodes.csv"
        new_file = not path.is_file()
        self._fh = open(path, "a", newline="", encoding="utf-8")
        self._rows = csv.DictWriter(self._fh, fieldnames=EPISODE_FIELDS)
        if new_file:
            self._rows.writeheader()
        try:
            from torch.utils.tensorboard import SummaryWriter  # lazy: torch
        except ImportError:  # pragma: no cover - tensorboard is a dependency
            return
        self._tb = SummaryWriter(str(self.run_dir / "tensorboard"), purge_step=episodes or None)

    def episode(self, rank: int, rec: Mapping[str, Any], episode: int, frames: int, wall_s: float) -> None:
        """One row of ``episodes.csv``: worker ``rank``'s episode record, the run's episode and frame counts
        with it, the run's wall seconds."""
        assert self._rows is not None, "Recorder.open first"
        self._rows.writerow({
            "episode": episode, "worker": rank, "room": rec["room"], "floorplan": rec["floorplan"],
            "target": self.types[rec["target"]], "start": rec["start"], "success": int(rec["success"]),
            "length": rec["length"], "optimal_length": rec["optimal_length"], "spl": f"{rec['spl']:.4f}",
            "reward": f"{rec['reward']:.4f}", "frames": frames, "wall_s": f"{wall_s:.2f}",
        })

    def flush(self) -> None:
        """Put the rows so far on disk (after each batch: a kill loses no counted episode's row)."""
        if self._fh is not None:
            self._fh.flush()

    def scalars(self, values: Mapping[str, float], step: int) -> None:
        """TensorBoard scalars by tag at ``step`` (the run's episodes)."""
        if self._tb is not None:
            for tag, value in values.items():
                self._tb.add_scalar(tag, value, step)

    def batch(self, records: Sequence[Mapping[str, Any]], recent_success: Sequence[bool], step: int) -> None:
        """The ``train/`` scalars of a batch of episodes: its means, and the success rate of the recent ones."""
        if self._tb is None or not records:
            return
        self.scalars({"train/success": float(np.mean([r["success"] for r in records])),
                      "train/reward": float(np.mean([r["reward"] for r in records])),
                      "train/length": float(np.mean([r["length"] for r in records])),
                      "train/success_moving": float(np.mean(recent_success))}, step)

    def validation(self, val: dict[str, Any], *, episode: int, checkpoint: str, best: bool, frames: int,
                   wall_s: float, cpu_s: float | None) -> None:
        """One row of ``validation.csv``: validation ``val`` (``kgtool.train.validation.Validator.run``) at
        ``episode``, the checkpoint it judged and whether that became the best, the run's cost so far."""
        path = self.run_dir / "validation.csv"
        if path.is_file() and path.read_text(encoding="utf-8").split("\n", 1)[0] != ",".join(VAL_FIELDS):
            truncate_csv(path, VAL_FIELDS, 10**15)  # a run from before the cost columns
        with open(path, "a", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=VAL_FIELDS)
            if fh.tell() == 0:
                w.writeheader()
            w.writerow({"episode": episode, "sr": f"{val['sr']:.4f}", "spl": f"{val['spl']:.4f}",
                        "length": f"{val['length']:.2f}", "reward": f"{val['reward']:.4f}",
                        "episodes": val["episodes"], "checkpoint": checkpoint, "best": int(best),
                        "frames": frames, "wall_s": f"{wall_s:.1f}",
                        "cpu_s": "" if cpu_s is None else f"{cpu_s:.1f}", **train_sr_columns(val),
                        **graph_active_columns(val)})

    def close_episodes(self) -> None:
        """Close ``episodes.csv`` (the session's episodes are all counted); TensorBoard stays open."""
        if self._fh is not None:
            self._fh.close()
            self._fh, self._rows = None, None

    def close(self) -> None:
        """End the session: ``episodes.csv`` and TensorBoard's writer closed."""
        self.close_episodes()
        if self._tb is not None:
            self._tb.close()
            self._tb = None
