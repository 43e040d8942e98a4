"""Streaming reader for Visual Genome's top-level JSON files (``relationships.json``, ``objects.json``).

A VG file is one JSON list of image records, ``[{"image_id": 1, "relationships": [...]}, ...]`` (v1.0 uses
``id`` instead of ``image_id``). The whole file is never in memory: the reader pulls the bytes in chunks
(``CHUNK`` at a time, decompressing ``.gz`` / ``.zip`` on the fly), decodes UTF-8 incrementally, finds the
top-level list itself and hands each image record to ``json.JSONDecoder.raw_decode`` - the C decoder - one
record at a time. Memory is bounded by the chunk size plus the largest single image record, independently
of the file's size, and the speed is the C decoder's.

Every problem is a :class:`KgtoolError` naming the file, the image record (1-based), the line and the byte
offset: missing file, not JSON, truncated JSON, not VG's schema (not a list of image records), non-UTF-8
bytes.
"""

from __future__ import annotations

import codecs
import gzip
import json
import re
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Protocol

from kgtool.errors import KgtoolError

CHUNK = 4 << 20  # bytes read per step
MAX_RECORD = 512 << 20  # an image record larger than this is not Visual Genome
_WS = " \t\r\n"
_ERROR_MARGIN = 1 << 20  # a decode error this far before the end of the buffer is not a truncation


class ReadableStream(Protocol):
    """What the reader needs of a stream: ``read`` and ``close`` (a file, a gzip or zip member, a counter)."""

    def read(self, n: int = -1, /) -> bytes: ...

    def close(self) -> None: ...


@dataclass
class ByteSource:
    """An opened input: a binary stream of the (decompressed) JSON bytes and how far through the file it is."""

    stream: ReadableStream
    total: int  # bytes to expect for progress (compressed file size for .gz, member size for .zip)
    position: Callable[[], int]  # bytes of ``total`` consumed so far
    closers: tuple
    compression: str

    def close(self) -> None:
        for c in self.closers:
            try:
                c.close()
            except Exception:  # closing is best effort
                pass


def open_source(path: Path, member_hint: str | None = None) -> ByteSource:
    """Open a ``.json``, ``.json.gz`` or ``.json.zip`` file (recognised by its first bytes, not its name)."""
    path = Path(path)
    if not path.exists():
        raise KgtoolError(f"{path}: file not found")
    if path.is_dir():
        raise KgtoolError(f"{path}: is a folder, expected a Visual Genome .json / .json.gz / .json.zip file")
    try:
        raw = open(path, "rb")
    except OSError as exc:
        raise KgtoolError(f"{path}: cannot read ({exc.strerror})") from None
    head = raw.read(4)
    raw.seek(0)
    size = path.stat().st_size
    if head[:2] == b"\x1f\x8b":
        gz = gzip.GzipFile(fileobj=raw, mode="rb")
        return ByteSource(gz, size, raw.tell, (gz, raw), "gzip")
    if head == b"PK\x03\x04":
        try:
            zf = zipfile.ZipFile(raw)
        except zipfile.BadZipFile as exc:
            raw.close()
            raise KgtoolError(f"{path}: not a readable zip archive ({exc})") from None
        members = [i for i in zf.infolist() if not i.is_dir() and i.filename.lower().endswith(".json")
                   and not Path(i.filename).name.startswith(".")]
        if not members:
            raw.close()
            raise KgtoolError(f"{path}: the zip archive holds no .json file")
        chosen = members[0]
        if len(members) > 1:
            wanted = [m for m in members if member_hint and Path(m.filename).name == member_hint]
            if not wanted:
                stem = path.name.split(".")[0]
                wanted = [m for m in members if Path(m.filename).stem == stem]
            if len(wanted) != 1:
                names = ", ".join(m.filename for m in members[:6])
                raw.close()
                raise KgtoolError(f"{path}: the zip archive holds several .json files ({names}); extract one")
            chosen = wanted[0]
        member = zf.open(chosen)
        counter = _CountingReader(member)
        return ByteSource(counter, chosen.file_size, lambda: counter.count, (member, zf, raw), "zip")
    return ByteSource(raw, size, raw.tell, (raw,), "none")


class _CountingReader:
    """Counts the bytes read through it (progress for zip members)."""

    def __init__(self, inner: ReadableStream):
        self.inner = inner
        self.count = 0

    def read(self, n: int = -1) -> bytes:
        data = self.inner.read(n)
        self.count += len(data)
        return data

    def close(self) -> None:
        self.inner.close()


@dataclass
class ReadPosition:
    """Where the reader is, for error messages."""

    record: int = 0  # 1-based index of the image record being read
    line: int = 1
    byte: int = 0


def iter_records(
    path: Path,
    kind: str = "relationships",
    on_progress: Callable[[int, int], None] | None = None,
    position: ReadPosition | None = None,
) -> Iterator[dict]:
    """Yield the image records of a VG top-level JSON list, one dict at a time, in file order.

    ``kind`` names the list key every record must hold (``relationships`` or ``objects``); a record without
    it, or a top level that is not a list of objects, is "not Visual Genome's schema". ``on_progress(done,
    total)`` is called after each chunk. ``position`` (optional) is updated so that callers can name the
    record in their own error messages.

    Kept whole for speed: the buffer, its position and the chunk reader are locals shared with two local
    closures (``fill``, ``skip_ws``), so that the per-record and per-whitespace steps read no attributes; a
    reader object with methods would pay an attribute lookup on each. It reads objects.json and every file the
    fast path gives up on; benchmarks/vg_benchmark.py timed it as the whole counting pass before the fast path
    existed (BENCHMARKS.md, "build-graph": "with only the exact reader").
    """
    path = Path(path)
    src = open_source(path, member_hint=f"{kind}.json")
    pos_info = position if position is not None else ReadPosition()
    decoder = json.JSONDecoder()
    raw_decode = decoder.raw_decode
    utf8 = codecs.getincrementaldecoder("utf-8")("strict")
    buf = ""
    pos = 0  # index into buf
    eof = False
    bytes_in = 0  # decompressed bytes fed to the UTF-8 decoder
    lines_before = 0  # newlines in the text dropped from the front of buf
    record = 0

    def fill() -> bool:
        """Append the next chunk to buf; False at end of file."""
        nonlocal buf, pos, eof, bytes_in, lines_before
        if eof:
            return False
        try:
            data = src.stream.read(CHUNK)
        except (OSError, EOFError, zlib.error, zipfile.BadZipFile) as exc:
            raise KgtoolError(f"{path}: cannot decompress/read ({exc})") from None
        final = not data
        pending = len(utf8.getstate()[0])
        try:
            text = utf8.decode(data, final=final)
        except UnicodeDecodeError as exc:
            offset = bytes_in - pending + exc.start
            raise KgtoolError(
                f"{path}: not UTF-8 text: invalid byte 0x{exc.object[exc.start]:02x} at byte offset {offset}"
                f" (image record {max(record, 1)})"
            ) from None
        bytes_in += len(data)
        if pos:
            lines_before += buf.count("\n", 0, pos)
            buf = buf[pos:]
            pos = 0
        buf = buf + text if buf else text
        if on_progress is not None:
            on_progress(src.position(), src.total)
        if final:
            eof = True
        return not final or bool(text)

    def where(at: int) -> str:
        line = lines_before + buf.count("\n", 0, at) + 1
        return f"line {line}"

    def skip_ws() -> str:
        """Advance pos over whitespace; the next character ('' at end of file)."""
        nonlocal pos
        while True:
            n = len(buf)
            while pos < n and buf[pos] in _WS:
                pos += 1
            if pos < n:
                return buf[pos]
            if not fill():
                return ""

    try:
        fill()
        if buf.startswith("\ufeff"):
            pos = 1
        first = skip_ws()
        if first == "":
            raise KgtoolError(f"{path}: empty file (expected a JSON list of image records)")
        if first != "[":
            what = ("a JSON object" if first == "{" else "not JSON" if first not in '"-0123456789tfn'
                    else "a JSON scalar")
            raise KgtoolError(
                f"{path}: not Visual Genome's schema: the file is {what}, expected a list of image records"
                f" [{{\"image_id\": ..., \"{kind}\": [...]}}, ...]"
            )
        pos += 1
        expect_comma = False
        while True:
            c = skip_ws()
            if c == "":
                raise KgtoolError(
                    f"{path}: truncated JSON: the file ends inside the top-level list after {record} image"
                    f" records ({where(len(buf))})"
                )
            if c == "]":
                pos += 1
                if skip_ws() != "":
                    raise KgtoolError(f"{path}: invalid JSON: extra data after the top-level list ({where(pos)})")
                return
            if expect_comma:
                if c != ",":
                    raise KgtoolError(
                        f"{path}: invalid JSON after image record {record}: expected ',' or ']' ({where(pos)})"
                    )
                pos += 1
                c = skip_ws()
                if c == "":
                    raise KgtoolError(f"{path}: truncated JSON after image record {record} ({where(len(buf))})")
                if c == "]":
                    raise KgtoolError(
                        f"{path}: invalid JSON: a comma after the last image record ({record}) ({where(pos)})"
                    )
            record += 1
            pos_info.record = record
            if c != "{":
                raise KgtoolError(
                    f"{path}: not Visual Genome's schema: image record {record} is not a JSON object"
                    f" ({where(pos)})"
                )
            while True:
                try:
                    obj, end = raw_decode(buf, pos)
                    break
                except json.JSONDecodeError as exc:
                    if eof:
                        if buf[exc.pos:].strip(_WS) == "" or _is_truncation(exc):
                            raise KgtoolError(
                                f"{path}: truncated JSON: the file ends inside image record {record}"
                                f" ({where(len(buf))})"
                            ) from None
                        raise KgtoolError(
                            f"{path}: invalid JSON in image record {record}: {exc.msg} ({where(exc.pos)})"
                        ) from None
                    if len(buf) - exc.pos > _ERROR_MARGIN:
                        raise KgtoolError(
                            f"{path}: invalid JSON in image record {record}: {exc.msg} ({where(exc.pos)})"
                        ) from None
                    if len(buf) - pos > MAX_RECORD:
                        raise KgtoolError(
                            f"{path}: image record {record} is larger than {MAX_RECORD >> 20} MiB; not Visual"
                            f" Genome ({where(pos)})"
                        ) from None
                    fill()
            if kind not in obj or not isinstance(obj[kind], list):
                keys = ", ".join(list(obj)[:6]) or "none"
                raise KgtoolError(
                    f"{path}: not Visual Genome's {kind} schema: image record {record} has no '{kind}' list"
                    f" (keys: {keys}; {where(pos)})"
                )
            pos_info.line = lines_before + 1  # cheap: exact line only computed on errors
            pos_info.byte = bytes_in
            pos = end
            expect_comma = True
            yield obj
    finally:
        src.close()


def _is_truncation(exc: json.JSONDecodeError) -> bool:
    return exc.msg.startswith("Unterminated string") or exc.pos >= len(exc.doc) - 1


def image_id(record: dict) -> object:
    """The image id of a record in any VG version (``image_id`` from v1.2, ``id`` in v1.0)."""
    return record.get("image_id", record.get("id"))


class FastPathUnavailable(Exception):
    """The file is not laid out as :func:`iter_record_texts` expects; use :func:`iter_records` instead."""


_FIRST_KEY = re.compile(r'\{\s*"[A-Za-z_][A-Za-z0-9_]*"\s*:')


def iter_record_texts(
    path: Path,
    on_progress: Callable[[int, int], None] | None = None,
) -> Iterator[str]:
    """Yield the JSON text of each top-level image record, without decoding it (the fast path).

    VG's files are written by one tool, so every image record opens the same way (``{"relationships":``
    in the real files); the first record's opening is learned and the text is split where it recurs. The
    caller decodes each piece with a strict decoder: a piece that is not exactly one JSON object means a
    split fell inside a record (or the file is malformed), and the caller starts again with the exact
    reader :func:`iter_records`, which also names any error precisely. Any irregularity here raises
    :class:`FastPathUnavailable` for the same reason. Memory stays bounded like :func:`iter_records`.
    """
    src = open_source(Path(path), member_hint="relationships.json")
    utf8 = codecs.getincrementaldecoder("utf-8")("strict")
    try:
        def read() -> str | None:
            data = src.stream.read(CHUNK)
            try:
                text = utf8.decode(data, final=not data)
            except UnicodeDecodeError:
                raise FastPathUnavailable("not UTF-8") from None
            if on_progress is not None:
                on_progress(src.position(), src.total)
            return text if data else None

        try:
            buf = read() or ""
            while len(buf.lstrip(_WS + "\ufeff")) < 2:
                more = read()
                if more is None:
                    raise FastPathUnavailable("tiny file")
                buf += more
            buf = buf.lstrip(_WS + "\ufeff")
            if not buf.startswith("["):
                raise FastPathUnavailable("not a list")
            start = len(buf) - len(buf[1:].lstrip(_WS))
            while True:
                m = _FIRST_KEY.match(buf, start)
                if m is not None:
                    break
                if len(buf) - start > 4096:
                    raise FastPathUnavailable("unusual first record")
                more = read()
                if more is None:
                    raise FastPathUnavailable("unusual first record")
                buf += more
            opening = m.group(0)
            eof = False
            while True:
                nxt = buf.find(opening, start + 1)
                if nxt >= 0:
                    piece = buf[start:nxt].rstrip(_WS)
                    if not piece.endswith(","):
                        raise FastPathUnavailable("no comma between records")
                    yield piece[:-1]
                    start = nxt
                    continue
                if eof:
                    tail = buf[start:].rstrip(_WS)
                    if not tail.endswith("]"):
                        raise FastPathUnavailable("no closing bracket")
                    yield tail[:-1].rstrip(_WS)
                    return
                if len(buf) - start > MAX_RECORD:
                    raise FastPathUnavailable("record too large")
                more = read()
                if more is None:
                    eof = True
                else:
                    buf = buf[start:] + more
                    start = 0
        except (OSError, EOFError, zlib.error, zipfile.BadZipFile):
            raise FastPathUnavailable("read error") from None
    finally:
        src.close()
