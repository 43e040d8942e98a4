"""Opening a GloVe file as a stream of bytes: plain, .gz, .bz2, .xz or a .zip member, a UTF-8 BOM dropped,
the file's sha256 computed on the bytes as they are read (in a helper thread)."""

from __future__ import annotations

import bz2
import gzip
import hashlib
import io
import lzma
import os
import queue
import threading
import zipfile
from pathlib import Path
from typing import Callable
from zlib import error as zlib_error

from kgtool.errors import KgtoolError

TEXT_SUFFIXES = (".txt", ".vec", ".text")


class Hasher:
    """sha256 of a byte stream, computed in a helper thread (hashlib releases the GIL on large buffers)."""

    def __init__(self) -> None:
        self._h = hashlib.sha256()
        self._q: queue.Queue = queue.Queue(maxsize=8)
        self._stop = threading.Event()
        self._error: str | None = None
        self._t = threading.Thread(target=self._run, name="kgtool-sha256", daemon=True)
        self._t.start()

    def _run(self) -> None:
        while (data := self._q.get()) is not None:
            if not self._stop.is_set():
                self._h.update(data)

    def feed(self, data: bytes) -> None:
        if data:
            self._q.put(data)

    def hash_file(self, path: Path) -> None:
        """Hash a whole file in the helper thread instead (a .zip member is not the whole file)."""

        def run() -> None:
            try:
                with open(path, "rb") as fh:
                    while not self._stop.is_set() and (block := fh.read(1 << 20)):
                        self._h.update(block)
            except OSError as exc:  # close() reports it; a thread's traceback would reach the user's terminal
                self._error = f"{path}: cannot read ({exc.strerror})"

        self._q.put(None)
        self._t.join()
        self._t = threading.Thread(target=run, name="kgtool-sha256-file", daemon=True)
        self._t.start()

    def close(self) -> str:
        self._q.put(None)
        self._t.join()
        if self._error:
            raise KgtoolError(self._error)
        return self._h.hexdigest()

    def abandon(self) -> None:
        """Stop after an error: the thread drops what is queued and ends."""
        self._stop.set()
        self._q.put(None)


class Tee(io.RawIOBase):
    """A raw binary file whose reads are also fed to a hasher (what gzip decompresses from)."""

    def __init__(self, fh: io.RawIOBase, hasher: Hasher | None):
        self._fh, self._hasher = fh, hasher

    def readable(self) -> bool:
        return True

    def readinto(self, b) -> int:
        n = self._fh.readinto(b)
        if n and self._hasher is not None:
            self._hasher.feed(bytes(memoryview(b)[:n]))
        return n or 0

    def tell(self) -> int:
        return self._fh.tell()


def open_stream(path: Path, member: str | None, hasher: Hasher | None):
    """(binary stream of the text, compression, member name, total bytes for progress, position function)."""
    name = path.name.lower()
    if name.endswith(".zip"):
        try:
            zf = zipfile.ZipFile(path)
        except zipfile.BadZipFile:
            raise KgtoolError(f"{path}: not a valid zip archive") from None
        infos = [i for i in zf.infolist() if not i.is_dir()]
        texts = [i for i in infos if i.filename.lower().endswith(TEXT_SUFFIXES)]
        if member is not None:
            chosen = [i for i in infos if i.filename == member or Path(i.filename).name == member]
            if not chosen:
                zf.close()
                raise KgtoolError(f"{path}: no member {member!r} in the zip (it holds: "
                                  f"{', '.join(i.filename for i in infos) or 'nothing'})")
            info = chosen[0]
        elif len(texts) == 1:
            info = texts[0]
        elif not texts:
            zf.close()
            raise KgtoolError(f"{path}: the zip holds no text member (.txt/.vec); it holds: "
                              f"{', '.join(i.filename for i in infos) or 'nothing'}")
        else:
            zf.close()
            raise KgtoolError(f"{path}: the zip holds several text members ({', '.join(i.filename for i in texts)}); "
                              f"choose one with --member")
        if hasher is not None:
            hasher.hash_file(path)
        stream = zf.open(info)
        counter = {"n": 0}

        def read(n: int) -> bytes:
            try:
                data = stream.read(n)
            except (zipfile.BadZipFile, OSError, EOFError, zlib_error) as exc:
                raise KgtoolError(f"{path}: corrupt zip member {info.filename} ({exc})") from None
            counter["n"] += len(data)
            return data

        def close() -> None:
            stream.close()
            zf.close()

        return read, close, "zip", info.filename, info.file_size, lambda: counter["n"]
    if name.endswith(".bin"):
        raise KgtoolError(f"{path}: binary word2vec files are not read; convert it to the text format first")
    raw = open(path, "rb", buffering=0)
    if name.endswith((".gz", ".bz2", ".xz")):
        teed = io.BufferedReader(Tee(raw, hasher), 1 << 20)
        gz: gzip.GzipFile | bz2.BZ2File | lzma.LZMAFile
        if name.endswith(".gz"):
            gz = gzip.GzipFile(fileobj=teed, mode="rb")
            kind = "gzip"
        elif name.endswith(".bz2"):
            gz, kind = bz2.BZ2File(teed, mode="rb"), "bzip2"
        else:
            gz, kind = lzma.LZMAFile(teed, mode="rb"), "xz"

        def close_gz() -> None:
            gz.close()
            raw.close()

        def read_gz(n: int) -> bytes:
            try:
                return gz.read(n)
            except (OSError, EOFError, ValueError, zlib_error, lzma.LZMAError) as exc:
                raise KgtoolError(f"{path}: corrupt {kind} data ({exc})") from None

        return read_gz, close_gz, kind, None, os.fstat(raw.fileno()).st_size, raw.tell

    def read_raw(n: int) -> bytes:
        data = raw.read(n)
        if hasher is not None:
            hasher.feed(data)
        return data

    return read_raw, raw.close, "none", None, os.fstat(raw.fileno()).st_size, raw.tell


def without_bom(path: Path, read: Callable[[int], bytes]) -> Callable[[int], bytes]:
    """``read`` with a leading UTF-8 byte-order mark dropped (else the first token is never found); a UTF-16
    file is one error line. The sha256 is of the file's bytes as they are, BOM included."""
    first = [True]

    def wrapped(n: int) -> bytes:
        data = read(n)
        if first[0]:
            first[0] = False
            if data.startswith((b"\xff\xfe", b"\xfe\xff")):
                raise KgtoolError(f"{path}: UTF-16 text (byte-order mark {data[:2].hex()}); save it as UTF-8")
            if data.startswith(b"\xef\xbb\xbf"):
                data = data[3:]
        return data

    return wrapped
