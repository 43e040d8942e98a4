"""Reading a user's text, JSON or ``.npy`` file with the one-line errors every stage gives, and kgtool's own
JSON files."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from kgtool.errors import KgtoolError

_UTF16_BOMS = (b"\xff\xfe", b"\xfe\xff")


def decode_text(path: Path | str, data: bytes, encoding: str = "utf-8") -> str:
    """Bytes of a user's file as text: a UTF-8 byte-order mark (Windows editors write one) is dropped, a
    UTF-16 file or other non-UTF-8 bytes become one KgtoolError line naming the file and the byte."""
    if encoding.lower().replace("-", "").replace("_", "") in ("utf8", "utf8sig"):
        if data.startswith(_UTF16_BOMS):
            raise KgtoolError(f"{path}: UTF-16 text (byte-order mark {data[:2].hex()}); save it as UTF-8")
        encoding = "utf-8-sig"
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as exc:
        raise KgtoolError(f"{path}: not UTF-8 text (byte {exc.start})") from None


def read_text(path: Path | str, what: str = "file", encoding: str = "utf-8") -> str:
    """The text of a user's file; a missing file, a folder or non-UTF-8 bytes become one KgtoolError line.

    A leading UTF-8 byte-order mark is dropped; line ends may be LF or CRLF (``str.splitlines``, which
    :func:`rule_lines` uses, takes both). ``what`` names the file in the "not found" message (``"type map"``
    -> ``x.json: type map not found``).
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise KgtoolError(f"{path}: {what} not found") from None
    except IsADirectoryError:
        raise KgtoolError(f"{path}: {what} is a folder, not a file") from None
    except OSError as exc:
        raise KgtoolError(f"{path}: cannot read {what} ({exc.strerror})") from None
    return decode_text(path, data, encoding)


def rule_lines(text: str, strip: str | None = None) -> Iterator[tuple[int, str]]:
    """(line number, content) of each line that is not blank once its ``#`` comment is cut off.

    ``strip``: the characters trimmed from both ends (``None``: any whitespace, as ``str.strip``).
    """
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip(strip)
        if line:
            yield lineno, line


def read_json(path: Path | str, what: str = "file") -> Any:
    """Parse a JSON file; a missing file, non-UTF-8 bytes or bad JSON become one KgtoolError line.

    For a file the user gives (a byte-order mark is dropped); a file kgtool wrote itself is read with
    :func:`load_json`.
    """
    path = Path(path)
    try:
        return json.loads(read_text(path, what))
    except json.JSONDecodeError as exc:
        raise KgtoolError(f"{path}: invalid JSON: {exc.msg} (line {exc.lineno})") from None


def load_json(path: Path | str) -> Any:
    """Parse a JSON file kgtool wrote itself (a manifest, a run's config, a cache, a lock record): UTF-8,
    with Python's own exceptions, so that each caller words its error or falls back on its default.

    Raises ``OSError`` (``FileNotFoundError`` among them) when the file cannot be read, ``ValueError``
    (``UnicodeDecodeError``, ``json.JSONDecodeError``) when it is not UTF-8 JSON.
    """
    return json.loads(Path(path).read_text(encoding="utf-8"))


def read_npy(path: Path | str, what: str = "array"):
    """A ``.npy`` array (never a pickle); a missing, truncated or malformed file is one KgtoolError line."""
    path = Path(path)
    if not path.is_file():
        raise KgtoolError(f"{path}: {what} not found")

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numpy's "created on Python 2" notice on odd headers
            return np.load(path, allow_pickle=False)
    except MemoryError:
        raise KgtoolError(f"{path}: not a readable .npy {what} "
                          "(its header asks for more memory than there is)") from None
    except Exception as exc:  # numpy's header parser raises ValueError, EOFError, SyntaxError,
        # tokenize errors and more on a damaged file; all of them mean the same thing to the user
        first = (str(exc).splitlines() or [""])[0][:120]
        raise KgtoolError(f"{path}: not a readable .npy {what} ({type(exc).__name__}: {first})") from None


def jsonable(x: Any) -> Any:
    """``x`` as plain JSON data: NaN -> None (JSON has no NaN), tuples and arrays -> lists, NumPy scalars ->
    Python numbers, paths -> strings, mapping keys -> strings; anything else as it is."""
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.generic):
        return jsonable(x.item())
    if isinstance(x, float):
        return None if math.isnan(x) else x
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, Path):
        return str(x)
    return x
