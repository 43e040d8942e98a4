"""One writer per training run: an exclusive lock that the training process holds while it writes the run.

The lock is ``runs/<name>/.writer.lock``, a POSIX record lock (``fcntl.lockf``) on that file, taken without
waiting before the process looks at (let alone writes) the run's ``.inprogress`` folder and held until the run
is a version or stays unfinished. It closes the race of two ``kgtool train`` of one name (two ``--resume``, a
``--resume`` and a ``--force``) atomically: taking it is one step of the kernel, and exactly one process gets it.
The kernel drops it when its process ends, however it ends, so the folder of a killed writer resumes at once;
worker processes forked by the writer do not inherit it.

The lock file holds the writer's record (``kgtool.builds.process_identity``: pid, host, boot id, start ticks,
since), so a refused process names the writer; the run's ``state.json`` carries the same record as ``writer``.
The lock file is never deleted: removing a lock file that another process has open would let two processes
lock two different files of one name.

A POSIX lock is the process's, not the open file's: closing any descriptor of the file in the holding process
drops it. So this module keeps the set of runs this process writes, refuses a second writer inside the process
too, and is the only code that opens the lock file.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import time
from pathlib import Path
from typing import Any

from kgtool.builds import process_identity
from kgtool.errors import KgtoolError
from kgtool.jsonio import load_json

LOCK_NAME = ".writer.lock"
_HELD: set[str] = set()  # lock files this process holds


class RunWriter:
    """The writer lock of run ``name`` under ``runs_root`` (``<out>/runs``); :meth:`acquire` or refuse."""

    def __init__(self, runs_root: Path, name: str):
        self.name = name
        self.name_dir = Path(runs_root) / name
        self.path = self.name_dir / LOCK_NAME
        self.record: dict[str, Any] | None = None
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> dict[str, Any]:
        """Take the lock and write this process's record into it; the record. A live writer: KgtoolError
        naming it (pid, host, since), with how to wait for it or stop it; nothing is written then."""
        if self._fd is not None:
            return self.record or {}
        key = str(self.path.absolute())
        if key in _HELD:
            raise KgtoolError(f"{self.name_dir / '.inprogress'}: run {self.name!r} is already being trained by this "
                              "process")
        self.name_dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)  # this process holds no lock on the file: closing drops nothing
            if exc.errno in (errno.EACCES, errno.EAGAIN):
                raise KgtoolError(self.refusal(read_record(self.path))) from None
            raise KgtoolError(f"{self.path}: cannot lock the run for writing ({exc.strerror}); the file system "
                              "must support POSIX locks") from None
        self._fd = fd
        _HELD.add(key)
        self.record = process_identity()
        data = (json.dumps(self.record) + "\n").encode("utf-8")
        os.ftruncate(fd, 0)
        os.pwrite(fd, data, 0)
        return self.record

    def release(self) -> None:
        """Drop the lock; the file and its record stay (the next writer overwrites the record)."""
        if self._fd is None:
            return
        _HELD.discard(str(self.path.absolute()))
        fd, self._fd = self._fd, None
        os.close(fd)  # closing drops the POSIX lock

    def __enter__(self) -> "RunWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.release()

    def refusal(self, record: dict[str, Any] | None) -> str:
        """The one line that names a live writer and says how to wait for it or stop it."""
        where = self.name_dir / ".inprogress"
        if not record:
            return (f"{where}: run {self.name!r} is being written by another process that is just starting "
                    f"(its record is not written yet); try again in a moment")
        pid, host, since = record.get("pid"), record.get("host"), record.get("since")
        here = host == socket.gethostname()
        how = (f"wait for it to end (`tail --pid={pid} -f /dev/null`) or stop it with `kill -INT {pid}` (it keeps a "
               f"checkpoint), then `kgtool train --resume {self.name}` continues the run") if here else \
            (f"wait for it to end or stop it on {host}, then `kgtool train --resume {self.name}` continues the run")
        return f"{where}: run {self.name!r} is being trained by process {pid} on {host} since {since}; {how}"


def read_record(path: Path, wait_s: float = 1.0) -> dict[str, Any] | None:
    """The writer record in a lock file; a writer that has just taken the lock writes it a moment later, so an
    empty or partial record is read again for up to ``wait_s``. None when there is none."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            data = load_json(path)
            if isinstance(data, dict):
                return data
        except (OSError, ValueError):
            pass
        if time.monotonic() >= deadline:
            return None
        time.sleep(0.05)

