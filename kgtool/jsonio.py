"""Reading a user's JSON file with the one-line errors every stage gives."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from kgtool.errors import KgtoolError


def read_json(path: Path | str, what: str = "file") -> Any:
    """Parse a JSON file; a missing file, non-UTF-8 bytes or bad JSON become one KgtoolError line.

    ``what`` names the file in the "not found" message (``"type map"`` -> ``x.json: type map not found``).
    """
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise KgtoolError(f"{path}: {what} not found") from None
    except IsADirectoryError:
        raise KgtoolError(f"{path}: {what} is a folder, not a file") from None
    except UnicodeDecodeError as exc:
        raise KgtoolError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise KgtoolError(f"{path}: invalid JSON: {exc.msg} (line {exc.lineno})") from None
