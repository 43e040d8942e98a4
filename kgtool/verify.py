"""`kgtool artifacts verify` and `gc`: is every version still what its manifest says; what crashes left.

Verification re-hashes every output of a version (never the hash cache) and compares it with the manifest:
*missing* (listed, not on disk), *changed* (size or sha256 differs), *unexpected* (on disk, not listed), and a
*corrupt* manifest or a ``vN`` folder without one. A training run's version is also checked for its internal
consistency (*inconsistent*, :func:`run_findings`): a run written by two processes at once can hash fine and
still count episodes twice. It also lists the build folders that crashed builds left
(:mod:`kgtool.builds`) and unfinished training runs; those belong to no version, so they are reported without
counting as a mismatch.
"""

from __future__ import annotations

import csv
import json
import re
import socket
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from kgtool.artifacts import MANIFEST, Artifact, ArtifactStore, sha256_file
from kgtool.builds import BuildFolder, build_folders, folder_size, owner_alive, remove_stale
from kgtool.errors import KgtoolError
from kgtool.jsonio import load_json

_TMP_CACHE = re.compile(r"^\.hash-cache\.json\.(\d+)\.tmp$")


@dataclass
class Finding:
    """One mismatch of a version against its manifest."""

    kind: str  # missing | changed | unexpected | corrupt | inconsistent
    ref: str  # stage/name/vN (or the folder for a version that cannot be read)
    file: str  # path inside the version ("" for the whole version)
    detail: str = ""


@dataclass
class VerifyReport:
    """What ``verify_store`` found."""

    checked: list[tuple[str, int]] = field(default_factory=list)  # (ref, files re-hashed)
    findings: list[Finding] = field(default_factory=list)
    builds: list[BuildFolder] = field(default_factory=list)
    unfinished: list[tuple[Path, str]] = field(default_factory=list)  # (.inprogress folder, its status)

    @property
    def ok(self) -> bool:
        return not self.findings


def _safe_relative(rel: str) -> bool:
    p = PurePosixPath(rel)
    return bool(rel) and not p.is_absolute() and ".." not in p.parts and "\\" not in rel


def verify_version(path: Path, ref: str) -> tuple[list[Finding], int]:
    """Findings of one version folder and the number of its files that were re-hashed."""
    try:
        manifest = load_json(path / MANIFEST)
    except FileNotFoundError:
        return [Finding("corrupt", ref, "", f"{path} has no {MANIFEST}")], 0
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return [Finding("corrupt", ref, MANIFEST, f"unreadable ({type(exc).__name__})")], 0
    outputs = manifest.get("outputs") if isinstance(manifest, dict) else None
    if not isinstance(outputs, dict):
        return [Finding("corrupt", ref, MANIFEST, "no outputs table")], 0
    findings: list[Finding] = []
    hashed = 0
    for rel, rec in sorted(outputs.items()):
        if not _safe_relative(rel) or not isinstance(rec, dict):
            findings.append(Finding("corrupt", ref, MANIFEST, f"output entry {rel!r} is not a file inside the version"))
            continue
        f = path / rel
        if not f.is_file():
            findings.append(Finding("missing", ref, rel))
            continue
        size = f.stat().st_size
        try:
            digest = sha256_file(f)
        except OSError as exc:
            findings.append(Finding("changed", ref, rel, f"unreadable ({exc.strerror})"))
            continue
        hashed += 1
        if size != rec.get("size"):
            findings.append(Finding("changed", ref, rel, f"size {size} bytes, manifest says {rec.get('size')}"))
        elif digest != rec.get("sha256"):
            findings.append(Finding("changed", ref, rel, "sha256 differs from the manifest"))
    for f in sorted(p for p in path.rglob("*") if p.is_file() or p.is_symlink()):
        rel = f.relative_to(path).as_posix()
        if rel != MANIFEST and rel not in outputs:
            findings.append(Finding("unexpected", ref, rel))
    if manifest.get("stage") == "runs":
        findings.extend(run_findings(path, ref, manifest))
    return findings, hashed


def _episode_column(path: Path) -> list[str] | None:
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            return [row.get("episode") or "" for row in csv.DictReader(fh)]
    except (OSError, UnicodeDecodeError, csv.Error):
        return None


def run_findings(path: Path, ref: str, manifest: dict) -> list[Finding]:
    """A training run's version against itself: ``episodes.csv`` numbers every episode once, in order, 1 to the
    manifest's ``episodes_trained``; ``validation.csv`` validates only within the episodes trained, in order;
    the manifest's ``sessions`` are numbered 0, 1, ... and each starts where the one before ended (episode 0
    for the first). A file the version does not have (an imported release) is not checked."""
    found: list[Finding] = []
    trained = manifest.get("episodes_trained")
    trained = trained if isinstance(trained, int) else None
    rows = _episode_column(path / "episodes.csv") if (path / "episodes.csv").is_file() else None
    if rows is not None:
        bad = next((i for i, e in enumerate(rows) if e != str(i + 1)), None)
        if bad is not None:
            found.append(Finding("inconsistent", ref, "episodes.csv", f"row {bad + 1} is episode {rows[bad] or '?'}, "
                                 f"expected {bad + 1}: every episode must appear once and in order"))
        elif trained is not None and len(rows) != trained:
            found.append(Finding("inconsistent", ref, "episodes.csv",
                                 f"{len(rows)} episodes, the manifest says {trained} were trained"))
    vals = _episode_column(path / "validation.csv") if (path / "validation.csv").is_file() else None
    if vals is not None:
        last = -1
        for i, e in enumerate(vals):
            n = int(e) if e.isdigit() else None
            if n is None or n < last or (trained is not None and n > trained):
                found.append(Finding("inconsistent", ref, "validation.csv",
                                     f"row {i + 1} validates at episode {e or '?'}, outside the run's episodes "
                                     f"0-{trained if trained is not None else '?'} or out of order"))
                break
            last = n
    sessions = manifest.get("sessions")
    if isinstance(sessions, list) and sessions:
        found.extend(_session_findings(sessions, ref, trained))
    return found


def _session_findings(sessions: list, ref: str, trained: int | None) -> list[Finding]:
    for i, s in enumerate(sessions):
        if not isinstance(s, dict) or s.get("session") != i or not isinstance(s.get("start_episode"), int):
            return [Finding("inconsistent", ref, MANIFEST, f"sessions[{i}] is not session {i} with a start episode")]
        start, prev = s["start_episode"], sessions[i - 1] if i else None
        if prev is None:
            ok, after = start == 0, "the run's start (episode 0)"
        elif isinstance(prev.get("end_episode"), int):
            ok, after = start == prev["end_episode"], f"session {i - 1}, which ended at episode {prev['end_episode']}"
        else:  # killed: no end recorded; the next session restarts from a checkpoint the killed one wrote
            ok, after = (start >= prev["start_episode"],
                         f"session {i - 1}, which started at episode {prev['start_episode']}")
        if not ok:
            return [Finding("inconsistent", ref, MANIFEST, f"sessions[{i}] starts at episode {start}, after {after}: "
                            "the run's history is not contiguous")]
    last = sessions[-1].get("end_episode")
    if trained is not None and isinstance(last, int) and last != trained:
        return [Finding("inconsistent", ref, MANIFEST,
                        f"the last session ends at episode {last}, the manifest says {trained} were trained")]
    return []


def _all_versions(store: ArtifactStore, report: VerifyReport) -> list[Artifact]:
    """Every version, and a finding for each ``vN`` folder that is not one (no manifest)."""
    found = []
    root = store.root
    stages = sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")) if root.is_dir() else []
    for s in stages:
        for n in sorted(p for p in s.iterdir() if p.is_dir() and not p.name.startswith(".")):
            for v in sorted(p for p in n.iterdir() if p.is_dir() and re.fullmatch(r"v\d+", p.name)):
                ref = f"{s.name}/{n.name}/{v.name}"
                if not (v / MANIFEST).is_file():
                    report.findings.append(Finding("corrupt", ref, "", f"{v} has no {MANIFEST}"))
                else:
                    found.append(Artifact(s.name, n.name, int(v.name[1:]), v))
    return found


def _resolve_any(store: ArtifactStore, ref: str) -> Artifact:
    """A reference as ``kgtool artifacts show`` takes it: stage, stage/name, stage/name/vN or a version folder."""
    if (Path(ref) / MANIFEST).is_file():
        try:
            stage = load_json(Path(ref) / MANIFEST)["stage"]
        except (OSError, ValueError, KeyError, TypeError):
            return Artifact("?", "?", 0, Path(ref))  # verify reports the corrupt manifest
        return store.resolve(ref, stage)
    parts = [p for p in ref.strip("/").split("/") if p]
    if not parts:
        raise KgtoolError("empty artifact reference")
    return store.resolve("/".join(parts[1:]) or None, parts[0])


def verify_store(store: ArtifactStore, ref: str | None = None) -> VerifyReport:
    """Re-hash one version (``ref``) or every version of the store; list build folders and unfinished runs."""
    report = VerifyReport()
    if ref is None:
        versions = _all_versions(store, report)
        report.builds = build_folders(store.root)
    else:
        a = _resolve_any(store, ref)
        versions = [a]
        report.builds = [b for b in build_folders(store.root, a.stage) if b.path.parent == a.path.parent]
    for a in versions:
        ref_text = a.ref if a.stage != "?" else str(a.path)
        findings, hashed = verify_version(a.path, ref_text)
        report.findings.extend(findings)
        report.checked.append((ref_text, hashed))
    runs = store.root / "runs"
    if runs.is_dir():
        for name_dir in sorted(p for p in runs.iterdir() if p.is_dir() and not p.name.startswith(".")):
            inprog = name_dir / ".inprogress"
            if inprog.is_dir() and (ref is None or name_dir == versions[0].path.parent):
                try:
                    status = load_json(inprog / "state.json").get("status", "?")
                except (OSError, ValueError, AttributeError):
                    status = "?"
                report.unfinished.append((inprog, str(status)))
    return report


@dataclass
class GcResult:
    removed: list[tuple[BuildFolder, int]]  # (folder, bytes freed)
    kept: list[BuildFolder]  # live or unknown


def collect_garbage(store: ArtifactStore, dry_run: bool = False) -> GcResult:
    """Remove the stale build folders (and hash-cache temporaries) that dead processes left; never a version."""
    found = build_folders(store.root)
    sizes = {b.path: folder_size(b.path) for b in found if b.state == "stale"}
    if dry_run:
        removed = [b for b in found if b.state == "stale"]
    else:
        removed = remove_stale(store.root)
        host = socket.gethostname()
        for p in store.root.glob(".hash-cache.json.*.tmp") if store.root.is_dir() else []:
            m = _TMP_CACHE.match(p.name)
            if m and not owner_alive({"pid": int(m.group(1)), "host": host}):
                p.unlink(missing_ok=True)
    gone = {b.path for b in removed}
    return GcResult([(b, sizes.get(b.path, 0)) for b in removed], [b for b in found if b.path not in gone])
