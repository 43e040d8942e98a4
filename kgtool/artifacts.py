"""The versioned artifact store that every stage writes through.

Layout: ``<root>/<stage>/<name>/v<N>/`` holding the stage's files and ``manifest.json``. A build happens in a
hidden temporary folder beside the versions and becomes ``v<N>`` by one atomic rename, so an error or Ctrl-C
never leaves a partial version. A finished version is never modified.

Reuse: each build has a *fingerprint*, the sha256 of the stage, its parameters, the sha256 of every input and
the identity of every upstream artifact. When a version with the same fingerprint exists the build is skipped
and that version returned (``force=True`` rebuilds).

Typical use from a stage function::

    build = store.begin("graph", "default", params=asdict(cfg), inputs={"relationships": path})
    if build.existing is not None and not force:
        return build.existing
    with build as workdir:            # a temporary folder
        np.save(workdir / "adjacency.npy", adj)
        build.extra["stats"] = stats  # copied into the manifest
    artifact = build.artifact         # the finished version
"""

from __future__ import annotations

import datetime as _dt
import errno
import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Mapping, Sequence

from kgtool import __version__
from kgtool.builds import OWNER, build_prefix, remove_stale, write_owner
from kgtool.errors import KgtoolError
from kgtool.hashes import HashCache, sha256_file
from kgtool.jsonio import load_json

MANIFEST = "manifest.json"
DEFAULT_ROOT = Path("outputs")


@dataclass(frozen=True)
class Artifact:
    """One finished version of a stage's output."""

    stage: str
    name: str
    version: int
    path: Path

    @property
    def ref(self) -> str:
        return f"{self.stage}/{self.name}/v{self.version}"

    @property
    def manifest(self) -> dict[str, Any]:
        return read_manifest(self.path)

    def file(self, relative: str) -> Path:
        """Path of a file inside the version folder; a clear error when it is missing."""
        p = self.path / relative
        if not p.exists():
            raise KgtoolError(f"artifact {self.ref} has no {relative} ({self.path})")
        return p

    def identity(self) -> dict[str, Any]:
        """How a downstream manifest names this artifact."""
        return {
            "stage": self.stage, "name": self.name, "version": self.version, "path": str(self.path),
            "fingerprint": self.manifest.get("fingerprint"),
        }


def read_manifest(version_dir: Path) -> dict[str, Any]:
    path = Path(version_dir) / MANIFEST
    try:
        return load_json(path)
    except FileNotFoundError:
        raise KgtoolError(f"{version_dir}: not an artifact version (no {MANIFEST})") from None
    except json.JSONDecodeError as exc:
        raise KgtoolError(f"{path}: corrupt manifest ({exc.msg} at line {exc.lineno})") from None


def canonical_json(data: Any) -> str:
    return json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)


def _git_commit(here: Path | None = None) -> str | None:
    """The commit of kgtool's checkout (``here``: another folder), ``-dirty`` when tracked files changed; None
    outside a git checkout. Never writes to the repository."""
    try:
        here = Path(__file__).resolve().parent if here is None else Path(here)
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5, check=False
        )
        if out.returncode == 0:
            commit = out.stdout.strip()
            # --no-optional-locks: a plain status refreshes the index under .git/index.lock, and a kgtool
            # killed meanwhile (SIGKILL reaches the whole process group) left that lock in the checkout
            dirty = subprocess.run(
                ["git", "--no-optional-locks", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                capture_output=True, text=True, timeout=5, check=False,
            ).stdout.strip()
            return commit + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return None


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


class ArtifactStore:
    """All artifact versions under one root folder (``outputs/`` by default)."""

    def __init__(self, root: Path | str = DEFAULT_ROOT):
        self.root = Path(root)
        self.hash_cache = HashCache(self.root)

    # ----- reading -----
    def versions(self, stage: str, name: str) -> list[Artifact]:
        folder = self.root / stage / name
        found = []
        if folder.is_dir():
            for child in folder.iterdir():
                if child.is_dir() and child.name.startswith("v") and child.name[1:].isdigit():
                    if (child / MANIFEST).is_file():
                        found.append(Artifact(stage, name, int(child.name[1:]), child))
        return sorted(found, key=lambda a: a.version)

    def names(self, stage: str) -> list[str]:
        folder = self.root / stage
        if not folder.is_dir():
            return []
        return sorted(c.name for c in folder.iterdir() if c.is_dir() and not c.name.startswith("."))

    def list(self, stage: str | None = None) -> list[Artifact]:
        stages = [stage] if stage else sorted(
            c.name for c in self.root.iterdir() if c.is_dir() and not c.name.startswith(".")
        ) if self.root.is_dir() else []
        return [a for s in stages for n in self.names(s) for a in self.versions(s, n)]

    def latest(self, stage: str, name: str | None = None) -> Artifact:
        """The newest version of ``stage/name``; with no name, the newest version across the stage's names."""
        candidates = self.versions(stage, name) if name else self.list(stage)
        if not candidates:
            what = f"{stage}/{name}" if name else stage
            raise KgtoolError(f"no {what} artifact under {self.root}; run the stage that builds it first")
        if name:
            return candidates[-1]
        return max(candidates, key=lambda a: (a.manifest.get("created", ""), a.version))

    def resolve(self, ref: str | Path | None, stage: str, default_name: str | None = None) -> Artifact:
        """Resolve a reference to a finished version.

        Accepted forms: ``None`` (latest of ``stage/default_name``, or of the stage), ``name``, ``name/vN``,
        ``stage/name``, ``stage/name/vN``, ``stage/name/latest``, or a path to a version folder.
        """
        if ref is None:
            return self.latest(stage, default_name)
        text = str(ref)
        as_path = Path(text)
        if (as_path / MANIFEST).is_file():
            m = read_manifest(as_path)
            if m.get("stage") != stage:
                raise KgtoolError(f"{as_path} is a {m.get('stage')} artifact, expected {stage}")
            return Artifact(m["stage"], m["name"], int(m["version"]), as_path)
        parts = [p for p in text.strip("/").split("/") if p]
        if parts and parts[0] == stage:
            parts = parts[1:]
        if not parts or len(parts) > 2:
            raise KgtoolError(f"cannot read artifact reference {text!r}; use NAME, NAME/vN or a version folder")
        name = parts[0]
        if len(parts) == 1 or parts[1] == "latest":
            return self.latest(stage, name)
        if not (parts[1].startswith("v") and parts[1][1:].isdigit()):
            raise KgtoolError(f"cannot read artifact version {parts[1]!r} in {text!r}; use vN")
        version = int(parts[1][1:])
        for a in self.versions(stage, name):
            if a.version == version:
                return a
        raise KgtoolError(f"no artifact {stage}/{name}/v{version} under {self.root}")

    # ----- writing -----
    def begin(
        self,
        stage: str,
        name: str,
        params: Mapping[str, Any],
        inputs: Mapping[str, Path | str | None] | None = None,
        upstream: Sequence[Artifact] | None = None,
    ) -> "Build":
        """Prepare a build: hash the inputs, compute the fingerprint, look for a reusable version."""
        for part in (stage, name):
            if not part or "/" in part or part.startswith("."):
                raise KgtoolError(f"invalid artifact stage/name {part!r}")
        input_records = {}
        for role, p in (inputs or {}).items():
            if p is None:
                continue
            input_records[role] = self.describe_input(Path(p))
        upstream = list(upstream or [])
        fingerprint = hashlib.sha256(
            canonical_json(
                {
                    "stage": stage,
                    "params": dict(params),
                    "inputs": {k: v["sha256"] for k, v in input_records.items()},
                    "upstream": [u.manifest.get("fingerprint") or u.ref for u in upstream],
                }
            ).encode()
        ).hexdigest()
        existing = None
        for a in reversed(self.versions(stage, name)):
            if a.manifest.get("fingerprint") == fingerprint:
                existing = a
                break
        return Build(self, stage, name, dict(params), input_records, upstream, fingerprint, existing)

    def describe_input(self, path: Path) -> dict[str, Any]:
        """Path, size and sha256 of an input file, or of a folder (hash over its files' names and hashes)."""
        if not path.exists():
            raise KgtoolError(f"{path}: input not found")
        if path.is_dir():
            h = hashlib.sha256()
            size = 0
            for f in sorted(p for p in path.rglob("*") if p.is_file()):
                rel = f.relative_to(path).as_posix()
                digest = self._cached_sha256(f)
                size += f.stat().st_size
                h.update(f"{rel}\0{digest}\n".encode())
            return {"path": str(path), "kind": "folder", "size": size, "sha256": h.hexdigest()}
        return {"path": str(path), "size": path.stat().st_size, "sha256": self._cached_sha256(path)}

    def _cached_sha256(self, path: Path) -> str:
        try:
            return self.hash_cache.sha256(path)
        except OSError as exc:
            raise KgtoolError(f"{path}: cannot read ({exc.strerror})") from None

    def known_sha256(self, path: Path) -> str | None:
        """The cached sha256 of a file when the hash cache has it for its current size and mtime, else None.

        Lets a stage that streams a large input anyway hash it on the way instead of reading it twice.
        """
        return self.hash_cache.known(path)

    def remember_sha256(self, path: Path, digest: str, stat: os.stat_result | None = None) -> None:
        """Put a sha256 computed while streaming ``path`` into the hash cache (nothing when the file changed
        since ``stat``, its ``os.stat`` from before it was read)."""
        self.hash_cache.remember(path, digest, stat)


@dataclass
class Build:
    """A version being built. Use as a context manager; the body writes into the yielded folder."""

    store: ArtifactStore
    stage: str
    name: str
    params: dict[str, Any]
    inputs: dict[str, Any]
    upstream: list[Artifact]
    fingerprint: str
    existing: Artifact | None
    extra: dict[str, Any] = field(default_factory=dict)
    artifact: Artifact | None = None
    _tmp: Path | None = None

    def __enter__(self) -> Path:
        parent = self.store.root / self.stage / self.name
        parent.mkdir(parents=True, exist_ok=True)
        remove_stale(self.store.root, self.stage)  # what killed builds of this stage left (never a live one)
        self._tmp = Path(tempfile.mkdtemp(prefix=build_prefix(), dir=parent))  # the name says who writes it
        os.chmod(self._tmp, 0o777 & ~_current_umask())  # mkdtemp makes 0700; versions are for everyone
        try:
            write_owner(self._tmp)
        except BaseException:
            shutil.rmtree(self._tmp, ignore_errors=True)
            raise
        return self._tmp

    def __exit__(self, exc_type, exc, tb) -> Literal[False]:
        assert self._tmp is not None
        if exc_type is not None:
            full = self._disk_full(exc)
            shutil.rmtree(self._tmp, ignore_errors=True)
            if full:
                raise KgtoolError(self._disk_full_message()) from None
            return False
        try:
            self.artifact = self._finish(self._tmp)
        except BaseException as err:
            full = self._disk_full(err)
            shutil.rmtree(self._tmp, ignore_errors=True)
            if full:
                raise KgtoolError(self._disk_full_message()) from None
            raise
        return False

    def _disk_full(self, exc: BaseException | None) -> bool:
        """Whether a write failed because the disk (or quota) is full: the user's to fix, so one line."""
        if not isinstance(exc, OSError):
            return False
        if exc.errno in (errno.ENOSPC, errno.EDQUOT):
            return True
        if exc.errno is None:  # numpy's short write ("N requested and M written") carries no errno
            try:
                return shutil.disk_usage(self._tmp or self.store.root).free < 1 << 20
            except OSError:
                return False
        return False

    def _disk_full_message(self) -> str:
        where = self.store.root / self.stage / self.name
        return (f"{where}: no space left on the device (errno ENOSPC) while writing {self.stage}/{self.name}; the "
                "build was discarded, nothing was kept")

    def _finish(self, tmp: Path) -> Artifact:
        (tmp / OWNER).unlink(missing_ok=True)  # the writer's record is not part of the version
        outputs = {}
        for f in sorted(p for p in tmp.rglob("*") if p.is_file()):
            rel = f.relative_to(tmp).as_posix()
            if rel == MANIFEST:
                continue
            outputs[rel] = {"size": f.stat().st_size, "sha256": sha256_file(f)}
        parent = tmp.parent
        while True:
            version = max([a.version for a in self.store.versions(self.stage, self.name)] + [0]) + 1
            manifest = {
                "stage": self.stage,
                "name": self.name,
                "version": version,
                "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                "kgtool_version": __version__,
                "git_commit": _git_commit(),
                "fingerprint": self.fingerprint,
                "params": self.params,
                "inputs": self.inputs,
                "upstream": [u.identity() for u in self.upstream],
                "outputs": outputs,
                **self.extra,
            }
            (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2, default=str) + "\n", encoding="utf-8")
            target = parent / f"v{version}"
            try:
                os.rename(tmp, target)  # atomic; fails if another build took this number first
            except OSError:
                if target.exists():
                    continue
                raise
            return Artifact(self.stage, self.name, version, target)
