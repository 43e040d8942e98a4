"""File hashes for the artifact store's fingerprints: ``sha256_file``, and a per-store cache of the sha256 of
large inputs keyed by (absolute path, size, mtime), so a multi-GB input is hashed once, not at every build."""

from __future__ import annotations

import hashlib
import json
import os
import threading
from pathlib import Path

from kgtool.jsonio import load_json

CACHE_FILE = ".hash-cache.json"
LARGE = 1 << 20  # files of at least this many bytes are remembered
_lock = threading.Lock()


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    """The sha256 hex digest of a file's bytes, read in chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


class HashCache:
    """The sha256 of large files under ``<store root>/.hash-cache.json`` (written atomically; a damaged cache
    reads as empty, so the worst it costs is hashing again)."""

    def __init__(self, root: Path):
        self.path = Path(root) / CACHE_FILE

    @staticmethod
    def _key(path: Path, st: os.stat_result) -> str:
        return f"{path.resolve()}|{st.st_size}|{st.st_mtime_ns}"

    def _read(self) -> dict[str, str]:
        try:
            return load_json(self.path) if self.path.is_file() else {}
        except (json.JSONDecodeError, OSError):
            return {}

    def known(self, path: Path) -> str | None:
        """The cached sha256 of a file for its current size and mtime, else None."""
        path = Path(path)
        key = self._key(path, path.stat())
        with _lock:
            return self._read().get(key)

    def remember(self, path: Path, digest: str, stat: os.stat_result | None = None) -> None:
        """Cache ``digest`` for ``path``; nothing when the file changed since ``stat`` (taken before reading)."""
        path = Path(path)
        st = path.stat()
        if stat is not None and (stat.st_size, stat.st_mtime_ns) != (st.st_size, st.st_mtime_ns):
            return
        with _lock:
            cache = self._read()
            cache[self._key(path, st)] = digest
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                tmp = self.path.with_name(f"{self.path.name}.{os.getpid()}.tmp")  # the name verify.gc knows
                tmp.write_text(json.dumps(cache))
                os.replace(tmp, self.path)
            except OSError:
                pass

    def sha256(self, path: Path) -> str:
        """A file's sha256, from the cache when it is there; large files are remembered. OSError propagates."""
        known = self.known(path)
        if known is not None:
            return known
        st = path.stat()
        digest = sha256_file(path)
        if st.st_size >= LARGE:
            self.remember(path, digest, st)
        return digest
