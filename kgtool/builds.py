"""Who writes a hidden build folder, and removing the folders whose writer is dead.

Every build folder (``<root>/<stage>/<name>/.building-*``) holds :data:`OWNER`, the process that writes it: pid,
host, boot id and the process's start time, so a pid reused by another process (or after a reboot) is not
mistaken for the writer. A folder is *stale* when its writer is gone: the owner's host is this machine and the
process no longer exists (or is another process now), or it has no owner record and has not been touched for
:data:`ORPHAN_AGE_S` (a build of an older kgtool, or a kill in the microseconds before the record was written).
A folder owned by another host is never judged: it may be written over a shared file system.

Removal renames a stale folder to ``.stale-*`` first (one atomic step, so two cleaners never fight and a kill
during the removal leaves a name that is always safe to delete), then deletes it.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

OWNER = ".kgtool-build-owner.json"
BUILD_PREFIX = ".building-"
STALE_PREFIX = ".stale-"
ORPHAN_AGE_S = 3600.0


def _boot_id() -> str | None:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return None


def _start_ticks(pid: int) -> int | None:
    """The start time of process ``pid`` in clock ticks since boot (Linux), None when unknown or gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    try:  # the command name (field 2) may hold spaces and parentheses: split after its last ")"
        return int(stat[stat.rindex(")") + 2:].split()[19])
    except (ValueError, IndexError):
        return None


def process_identity() -> dict[str, Any]:
    """This process as an owner record."""
    pid = os.getpid()
    return {"pid": pid, "host": socket.gethostname(), "boot_id": _boot_id(), "start_ticks": _start_ticks(pid),
            "since": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def write_owner(folder: Path) -> None:
    """Record this process as the writer of ``folder``."""
    (Path(folder) / OWNER).write_text(json.dumps(process_identity()) + "\n", encoding="utf-8")


def read_owner(folder: Path) -> dict[str, Any] | None:
    try:
        data = json.loads((Path(folder) / OWNER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def owner_alive(owner: dict[str, Any]) -> bool | None:
    """True when the recorded process still runs, False when it is gone, None when this machine cannot tell."""
    if owner.get("host") != socket.gethostname():
        return None
    boot = _boot_id()
    if owner.get("boot_id") and boot and owner["boot_id"] != boot:
        return False  # recorded before the last reboot
    try:
        pid = int(owner.get("pid") or 0)
    except (TypeError, ValueError):
        return False
    if pid <= 0:
        return False
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # exists, another user's
    except OSError:
        return False
    recorded, now = owner.get("start_ticks"), _start_ticks(pid)
    if recorded is not None and now is not None and int(recorded) != now:
        return False  # the pid belongs to another process now
    return True


@dataclass(frozen=True)
class BuildFolder:
    """A hidden build folder and what is known of its writer."""

    path: Path
    state: str  # "live" (its writer runs), "stale" (writer gone: removable), "unknown" (cannot tell: kept)
    reason: str
    owner: dict[str, Any] | None = None


def _age_s(folder: Path) -> float:
    try:
        newest = max([folder.stat().st_mtime] + [p.stat().st_mtime for p in folder.iterdir()])
    except OSError:
        return 0.0
    return time.time() - newest


def classify(folder: Path) -> BuildFolder:
    """Judge one ``.building-*`` or ``.stale-*`` folder."""
    folder = Path(folder)
    if folder.name.startswith(STALE_PREFIX):
        return BuildFolder(folder, "stale", "left by an interrupted removal")
    owner = read_owner(folder)
    if owner is None:
        age = _age_s(folder)
        if age >= ORPHAN_AGE_S:
            return BuildFolder(folder, "stale", f"no owner record, untouched for {age / 3600:.1f} h")
        return BuildFolder(folder, "unknown", f"no owner record, touched {age:.0f} s ago")
    who = f"process {owner.get('pid')} on {owner.get('host')}"
    alive = owner_alive(owner)
    if alive is None:
        return BuildFolder(folder, "unknown", f"{who} (another host: cannot check from here)", owner)
    if alive:
        return BuildFolder(folder, "live", f"{who} is still writing it (since {owner.get('since')})", owner)
    return BuildFolder(folder, "stale", f"{who} is gone", owner)


def build_folders(root: Path, stage: str | None = None) -> list[BuildFolder]:
    """Every build folder under ``root`` (or under one stage), judged."""
    root = Path(root)
    stages = [root / stage] if stage else ([p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")]
                                           if root.is_dir() else [])
    found = []
    for s in stages:
        if not s.is_dir():
            continue
        for name_dir in sorted(p for p in s.iterdir() if p.is_dir() and not p.name.startswith(".")):
            for child in sorted(name_dir.iterdir()):
                if child.is_dir() and child.name.startswith((BUILD_PREFIX, STALE_PREFIX)):
                    found.append(classify(child))
    return found


def folder_size(folder: Path) -> int:
    total = 0
    for p in Path(folder).rglob("*"):
        try:
            if p.is_file() and not p.is_symlink():
                total += p.stat().st_size
        except OSError:
            pass
    return total


def remove_stale(root: Path, stage: str | None = None) -> list[BuildFolder]:
    """Delete the stale build folders under ``root`` (or one stage); never a live or an unknown one."""
    removed = []
    for bf in build_folders(root, stage):
        if bf.state != "stale":
            continue
        target = bf.path
        if not bf.path.name.startswith(STALE_PREFIX):
            target = bf.path.with_name(f"{STALE_PREFIX}{uuid.uuid4().hex[:12]}")
            try:
                os.rename(bf.path, target)  # another cleaner may have taken it first
            except OSError:
                continue
        shutil.rmtree(target, ignore_errors=True)
        removed.append(bf)
    return removed
