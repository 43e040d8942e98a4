"""Shared test fixtures: the path to the real reference data, skipping cleanly when it is absent."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("KGTOOL_SHARED", REPO.parent / "shared"))
SHARED_DATA = SHARED / "data"


def shared_path(*parts: str) -> Path:
    """A path inside ../shared/data, skipping the test with a clear reason when it is not there."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"real reference data not available: {p} (set KGTOOL_SHARED to the shared/ folder)")
    return p


@pytest.fixture
def store_root(tmp_path: Path) -> Path:
    return tmp_path / "outputs"
