"""A one-pass reader of the GloVe text format (``.txt``, ``.txt.gz``, ``.zip``; also ``.bz2``, ``.xz``).

It keeps only the lines of wanted tokens.

A line is a token and D floats separated by single ASCII spaces. The token may itself contain spaces or
non-breaking spaces (glove.840B has both), so a line is split on the ASCII space only and its *last* D fields
are the vector. A word2vec / fastText header line (``<count> <dim>``) is recognised and skipped.

Speed: the file is read in 4 MiB blocks. A block's lines are cut one at a time from a ``BytesIO`` (so that
each line object reuses memory that is still in the cache) and only their first field is kept; the block's
first fields are intersected, as bytes, with the set of wanted tokens (wanted tokens never contain an ASCII
space, so a line whose real token has spaces can only match when a wanted token is its first word; such a
line is then split properly and rejected). Nothing is decoded or converted to float unless its line is used.
Structure is checked per block with one vectorised count of spaces: a block whose lines have exactly D
spaces each is clean; otherwise its lines are counted one by one, and lines with fewer than D values are
counted as malformed and skipped (a *used* line is always checked exactly and is an error when wrong).
The file's sha256 (for the manifest) is computed on the bytes as they are read, in a helper thread
(``kgtool.embeddings.streams`` opens the file, whatever its compression).
"""

from __future__ import annotations

import io
from array import array
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from kgtool.embeddings.streams import Hasher, open_stream, without_bom
from kgtool.errors import KgtoolError

BLOCK = 1 << 22
SAMPLE_LINES = 100


@dataclass
class RawHit:
    """The first line of a wanted token: where it is and its bytes (parsed only if the token is used)."""

    lineno: int
    line: bytes


@dataclass
class ScanResult:
    """What one pass over a GloVe file found."""

    path: Path
    member: str | None          # the text member read from a .zip
    compression: str            # "none", "gzip" or "zip"
    dim: int
    header: bool                # a "<count> <dim>" first line was skipped
    lines_read: int             # every line of the file, the header and blank lines included
    vectors_read: int           # lines that are not malformed (what the file holds)
    malformed: int              # lines with fewer than D values (or none), skipped
    malformed_examples: list[int]
    duplicates: int             # lines whose token appeared on an earlier line (the first is kept)
    hits: dict[str, RawHit]
    duplicate_hits: Counter     # wanted tokens seen again after their first line
    sha256: str | None          # computed while reading (None when not asked for)

    def vector(self, token: str) -> np.ndarray:
        """The float64 vector of a wanted token; its line is checked exactly (count, numbers, finiteness)."""
        hit = self.hits[token]
        return parse_vector(self.path, hit.lineno, hit.line, self.dim, token)


def parse_vector(path: Path, lineno: int, line: bytes, dim: int, token: str) -> np.ndarray:
    parts = line.rsplit(b" ", dim)
    if len(parts) != dim + 1 or not parts[0]:
        got = max(0, len(line.split(b" ")) - 1)
        raise KgtoolError(f"{path}: wrong number of values for {token!r}: expected {dim}, got {got} "
                          f"(line {lineno})")
    fields = parts[1:]
    try:
        vec = np.array([float(f) for f in fields], dtype=np.float64)
    except ValueError:
        for k, f in enumerate(fields, 1):
            try:
                float(f)
            except ValueError:
                shown = f.decode("utf-8", "replace")[:20]
                raise KgtoolError(f"{path}: non-numeric value {shown!r} for {token!r}, value {k} "
                                  f"(line {lineno})") from None
        raise
    if not np.isfinite(vec).all():
        k = int(np.flatnonzero(~np.isfinite(vec))[0]) + 1
        raise KgtoolError(f"{path}: NaN or infinity in the vector of {token!r}, value {k} (line {lineno})")
    return vec


def _detect(path: Path, lines: list[bytes], dim: int | None) -> tuple[int, bool, int]:
    """(D, header line present, trailing spaces per line) from the first lines of the file."""
    sample = [ln.rstrip(b"\r") for ln in lines[:SAMPLE_LINES + 1]]
    header = False
    first = sample[0].rstrip(b" ").split(b" ") if sample else []
    if len(first) == 2 and first[0].isdigit() and first[1].isdigit() and len(sample) > 1:
        # a word2vec / fastText "<count> <dim>" header, when the lines after it have <dim> values
        after = [ln.rstrip(b" ").count(b" ") for ln in sample[1:] if ln.strip(b" ")]
        if after and int(first[1]) == Counter(after).most_common(1)[0][0] != 1:
            header = True
            sample = sample[1:]
    counts = [ln.rstrip(b" ").count(b" ") for ln in sample if ln.strip(b" ")]
    if not counts:
        raise KgtoolError(f"{path}: no vectors in the file (line 1)")
    detected = Counter(counts).most_common(1)[0][0]
    if detected < 1:
        raise KgtoolError(f"{path}: line {1 + header} has no values after the token (line {1 + header})")
    if dim is not None and dim != detected:
        offset = 1 + header
        for k, ln in enumerate(sample):
            if ln.strip(b" ") and ln.rstrip(b" ").count(b" ") != dim:
                got = ln.rstrip(b" ").count(b" ")
                raise KgtoolError(f"{path}: --dim {dim} does not match the file: {got} values "
                                  f"(line {k + offset})")
    trailing = 0
    data_lines = [ln for ln in sample if ln.strip(b" ")]
    if data_lines and all(ln.endswith(b" ") for ln in data_lines):
        trailing = len(data_lines[0]) - len(data_lines[0].rstrip(b" "))
    return detected, header, trailing


def _block_lines(first: bytes, chunk: bytes, first_end: int, n: int):
    """The block's ``n`` complete lines again, one at a time (the first completed by the previous block)."""
    yield first
    bio = io.BytesIO(chunk)
    bio.seek(first_end)
    for k, ln in enumerate(bio, 2):
        if k > n:
            return
        yield ln


def scan_glove(
    path: Path | str,
    wanted: set[str],
    dim: int | None = None,
    member: str | None = None,
    compute_sha256: bool = True,
    progress: Callable[[int, int], None] | None = None,
) -> ScanResult:
    """Read a GloVe file once; keep the first line of every token in ``wanted`` (tokens without spaces).

    ``progress(done_bytes, total_bytes)`` is called once per block. Errors are :class:`KgtoolError` naming
    the file and the line.
    """
    path = Path(path)
    if not path.exists():
        raise KgtoolError(f"{path}: GloVe file not found")
    if not path.is_file():
        raise KgtoolError(f"{path}: not a file")
    if path.stat().st_size == 0:
        raise KgtoolError(f"{path}: empty file (no vectors)")
    for t in wanted:
        if " " in t:
            raise KgtoolError(f"internal: wanted token {t!r} contains a space")
    hasher = Hasher() if compute_sha256 else None
    try:
        read, close, compression, member_name, total, position = open_stream(path, member, hasher)
        read = without_bom(path, read)
    except BaseException:
        if hasher is not None:
            hasher.abandon()
        raise
    scan = _Scan(path, dim, {t.encode("utf-8"): t for t in wanted})
    try:
        while True:
            chunk = read(BLOCK)
            # a block without a line end (a line longer than a block) is kept for the next: no progress yet
            if (scan.block(chunk) if chunk else scan.last_line()) and progress is not None:
                progress(position(), total)
            if not chunk:
                break
    except BaseException:
        if hasher is not None:
            hasher.abandon()
        raise
    finally:
        close()
    if scan.lines_read == 0 or scan.d < 0:
        raise KgtoolError(f"{path}: empty file (no vectors)")
    digest = hasher.close() if hasher is not None else None
    return scan.result(member_name, compression, digest)


class _Scan:
    """One pass over a GloVe file, block by block: the wanted tokens' first lines, the malformed lines and a
    hash of every well-formed line's token (for the duplicate count).

    The per-line work stays in list comprehensions and local variables inside :meth:`block` (a call per 4 MiB
    block, not per line); benchmarks/glove_export.py times the whole reader against a bare line loop."""

    def __init__(self, path: Path, dim: int | None, wanted_b: dict[bytes, str]):
        self.path, self.dim = path, dim
        self.wanted_b = wanted_b
        self.wanted_set = frozenset(wanted_b)
        self.hits: dict[str, RawHit] = {}
        self.dup_hits: Counter = Counter()
        self.token_hashes = array("q")
        self.malformed = 0
        self.malformed_examples: list[int] = []
        self.lines_read = 0
        self.d = -1
        self.header = False
        self.spaces_per_line = 0
        self.rest = b""  # the partial last line of the previous block
        self.first_block = True
        self.eq = np.empty(BLOCK, dtype=bool)  # reused: no fresh 4 MiB array per block

    def block(self, chunk: bytes) -> bool:
        """Take in one block; False when it holds no line end (the line goes on in the next block)."""
        tail_start = chunk.rfind(b"\n") + 1
        if tail_start == 0:
            self.rest += chunk  # a line longer than a block: keep reading
            return False
        rest = self.rest
        skip_first = False
        if self.first_block:
            self.first_block = False
            sample = (rest + chunk[: 1 << 20]).split(b"\n", SAMPLE_LINES + 1)[: SAMPLE_LINES + 1]
            self.d, self.header, trailing = _detect(self.path, sample, self.dim)
            self.spaces_per_line = self.d + trailing
            skip_first = self.header
        # the cheap pass: each line's first field; lines are made one at a time (cache-friendly)
        bio = io.BytesIO(chunk)
        first = bio.readline()
        first_end = len(first)
        if rest:
            first = rest + first
        heads = [first[: first.find(b" ")]]
        heads += [ln[: ln.find(b" ")] for ln in bio]
        new_rest = chunk[tail_start:]
        if new_rest:
            heads.pop()  # the partial last line, completed by the next block
        n = len(heads)
        base = self.lines_read  # the line number of the block's first line is base + 1
        self.lines_read += n
        view = np.frombuffer(chunk, np.uint8)
        eq = self.eq
        np.equal(view, 32, out=eq[: view.size])
        nspaces = int(np.count_nonzero(eq[: view.size])) + rest.count(b" ") - new_rest.count(b" ")
        if skip_first or nspaces != self.spaces_per_line * n:
            # not every line has exactly D values: look at each line
            heads, good_heads = self._look_at_each_line(_block_lines(first, chunk, first_end, n), base, skip_first)
        else:
            good_heads = heads
        self.rest = new_rest
        self._keep_hits(heads, lambda k: _block_lines(first, chunk, first_end, k), base)
        self.token_hashes.extend(map(hash, good_heads))
        return True

    def last_line(self) -> bool:
        """Take in the file's last line when it has no newline; False when there is none."""
        if not self.rest:
            return False
        lines = [self.rest]
        skip_first = False
        if self.first_block:
            self.first_block = False
            self.d, self.header, _trailing = _detect(self.path, lines, self.dim)
            skip_first = self.header
        base = self.lines_read
        self.lines_read += 1
        heads, good_heads = self._look_at_each_line(lines, base, skip_first)
        self.rest = b""
        self._keep_hits(heads, lambda _k: lines, base)
        self.token_hashes.extend(map(hash, good_heads))
        return True

    def _look_at_each_line(self, lines, base: int, skip_first: bool) -> tuple[list[bytes], list[bytes]]:
        """Heads (first fields, or whole tokens with spaces) of every line, and those of well-formed lines."""
        d = self.d
        malformed_examples = self.malformed_examples
        malformed = 0
        heads, good = [], []
        for j, ln in enumerate(lines):
            stripped = ln.rstrip(b"\r\n").rstrip(b" ")
            if j == 0 and skip_first:
                heads.append(b"")
                continue
            c = stripped.count(b" ")
            if c < d or not stripped:
                malformed += 1
                if len(malformed_examples) < 10:
                    malformed_examples.append(base + j + 1)
                p = stripped.find(b" ")
                heads.append(stripped[:p] if p >= 0 else stripped)  # an error if this token is used
                continue
            h = stripped.rsplit(b" ", d)[0] if c > d else stripped[: stripped.find(b" ")]
            heads.append(h)
            good.append(h)
        self.malformed += malformed
        return heads, good

    def _keep_hits(self, heads: list[bytes], lines_upto: Callable[[int], Any], base: int) -> None:
        """Keep the first line of every wanted token among ``heads`` (``lines_upto(k)``: the block's first
        ``k`` lines); later ones are counted as duplicates."""
        found = self.wanted_set.intersection(heads)
        if not found:
            return
        last = max(j for j, h in enumerate(heads) if h in found)
        d = self.d
        for j, (h, ln) in enumerate(zip(heads[: last + 1], lines_upto(last + 1))):
            if h not in found:
                continue
            stripped = ln.rstrip(b"\r\n").rstrip(b" ")
            parts = stripped.rsplit(b" ", d)
            if len(parts) == d + 1 and parts[0] != h:
                continue  # a longer token with spaces that starts with a wanted word
            token = self.wanted_b[h]
            if token in self.hits:
                self.dup_hits[token] += 1
            else:
                self.hits[token] = RawHit(base + j + 1, stripped)

    def result(self, member_name: str | None, compression: str, digest: str | None) -> ScanResult:
        """The scan's result; an error when no line was well-formed."""
        valid = len(self.token_hashes)
        if valid == 0:
            first_bad = self.malformed_examples[0] if self.malformed_examples else 1
            raise KgtoolError(f"{self.path}: no well-formed vector lines (line {first_bad})")
        ordered = np.sort(np.frombuffer(self.token_hashes, dtype=np.int64))
        duplicates = int(np.count_nonzero(ordered[1:] == ordered[:-1]))
        return ScanResult(
            path=self.path, member=member_name, compression=compression, dim=self.d, header=self.header,
            lines_read=self.lines_read, vectors_read=valid, malformed=self.malformed,
            malformed_examples=self.malformed_examples, duplicates=duplicates, hits=self.hits,
            duplicate_hits=self.dup_hits, sha256=digest,
        )


__all__ = ["scan_glove", "ScanResult", "RawHit", "parse_vector"]
