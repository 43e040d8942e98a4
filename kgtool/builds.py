"""Who writes a hidden build folder, and removing the folders whose writer is dead.

Every build folder (``<root>/<stage>/<name>/.building-*``) holds :data:`OWNER`, the process that writes it: pid,
host, boot id and the process's start time, so a pid reused by another process (or after a reboot) is not
mistaken for the writer. A folder is *stale* when its writer is gone: the owner's host is this machine and the
process no longer exists (or is another process now), or it has no owner record and has not been touched for
:data:`ORPHAN_AGE_S` (a build of an older kgtool). A folder owned by another host is never judged: it may be
written over a shared file system.

The folder's name carries the writer too (:func:`build_prefix`: a tag of the host, the pid and the process's
start time), because ``mkdir`` makes the name and the record follows a moment later: a kill in between left,
before names carried it, a folder nobody could judge for an hour. A folder with no record is judged by its name.

Removal renames a stale folder to ``.stale-*`` first (one atomic step, so two cleaners never fight and a kill
during the removal leaves a name that is always safe to delete), then deletes it.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import socket
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kgtool.jsonio import load_json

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


def _host_tag(host: str | None = None) -> str:
    return hashlib.sha1((host or socket.gethostname()).encode("utf-8")).hexdigest()[:8]


def build_prefix() -> str:
    """The name prefix of this process's build folders: ``.building-<host tag>-<pid>-<start ticks>-``."""
    pid = os.getpid()
    return f"{BUILD_PREFIX}{_host_tag()}-{pid}-{_start_ticks(pid) or 0}-"


_NAMED = re.compile(re.escape(BUILD_PREFIX) + r"([0-9a-f]{8})-(\d+)-(\d+)-")


def owner_from_name(folder: Path) -> dict[str, Any] | None:
    """The writer that a build folder's name records (:func:`build_prefix`), as an owner record; None for names
    without one (folders of an older kgtool)."""
    m = _NAMED.match(Path(folder).name)
    if m is None:
        return None
    host = socket.gethostname() if m[1] == _host_tag() else f"the host tagged {m[1]}"
    return {"pid": int(m[2]), "host": host, "start_ticks": int(m[3]) or None}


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
        data = load_json(Path(folder) / OWNER)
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
    if owner is not None:
        return _judge(folder, owner, "", f"is still writing it (since {owner.get('since')})", "is gone")
    named = owner_from_name(folder)
    if named is not None:
        return _judge(folder, named, ", named by the folder,", "is starting to write it",
                      "is gone (killed before it wrote its owner record)")
    age = _age_s(folder)
    if age >= ORPHAN_AGE_S:
        return BuildFolder(folder, "stale", f"no owner record, untouched for {age / 3600:.1f} h")
    return BuildFolder(folder, "unknown", f"no owner record, touched {age:.0f} s ago")


def _judge(folder: Path, owner: dict[str, Any], source: str, live: str, gone: str) -> BuildFolder:
    """A folder by its writer (a record inside, or its name): live, stale, or unknown on another host."""
    who = f"process {owner.get('pid')} on {owner.get('host')}{source}"
    alive = owner_alive(owner)
    if alive is None:
        return BuildFolder(folder, "unknown", f"{who.rstrip(',')} (another host: cannot check from here)", owner)
    return BuildFolder(folder, "live", f"{who} {live}", owner) if alive else \
        BuildFolder(folder, "stale", f"{who} {gone}", owner)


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
        if bf.path.name.startswith(STALE_PREFIX):
            shutil.rmtree(bf.path, ignore_errors=True)
        else:
            try:
                discard(bf.path)
            except OSError:  # another cleaner took it first
                continue
        removed.append(bf)
    return removed


def discard(folder: Path) -> None:
    """Delete a folder, renamed first to ``.stale-*`` beside it in one atomic step: a kill during the deletion
    leaves a name that the next build of the stage (or ``kgtool artifacts gc``) removes, never a half-deleted
    folder under its old name. The rename's OSError (the folder is gone) reaches the caller."""
    target = Path(folder).with_name(f"{STALE_PREFIX}{uuid.uuid4().hex[:12]}")
    os.rename(folder, target)
    shutil.rmtree(target, ignore_errors=True)
