"""How every Visual Genome name and alias term is normalised before it is compared (names and aliases share it)."""

from __future__ import annotations

import re

_NON_WORD = re.compile(r"[\W_]+", re.UNICODE)


def normalise(name: str) -> str:
    """Lower case, apostrophes dropped, any other punctuation/underscore to a space, whitespace collapsed."""
    text = name.lower().replace("'", "").replace("\u2019", "")
    return " ".join(_NON_WORD.sub(" ", text).split())
