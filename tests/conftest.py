"""Shared test fixtures: the path to the real reference data (``KGTOOL_SHARED``, by default ``../shared``),
skipping cleanly with what is missing when it is absent (docs/contributing.md); the longer timeout of slow tests;
Ctrl-C that works when the suite runs with SIGINT ignored; processes that end with their test; every test starts
from the same random state."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import warnings
from pathlib import Path

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("KGTOOL_SHARED", REPO.parent / "shared"))
SHARED_DATA = SHARED / "data"


# What each reference folder holds, in the words of a user who may want to get it (docs/data.md says where).
NEEDS = {
    "alfred": "ALFRED's iTHOR layouts and trajectories (data/alfred: layouts/, trajectories/)",
    "thor-metadata": "AI2-THOR object metadata and AI2-THOR's event.metadata JSON schema (data/thor-metadata)",
    "mjolnir": "the MJOLNIR release's small data files: objects.txt, adjmat.npy, 300-d GloVe, c2p_prob (data/mjolnir)",
    "savn": "SAVN's released evaluation episode lists and GloVe map (data/savn)",
    "vg": "Visual Genome's alias files and a few real annotation records (data/vg)",
    "glove": "a few real lines of GloVe glove.6B.50d.txt (data/glove)",
}


def shared_path(*parts: str) -> Path:
    """A path inside the reference data folder, skipping the test with a reason a user understands when absent."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        what = NEEDS.get(parts[0], "real reference data") if parts else "real reference data"
        pytest.skip(f"needs {what}: {'/'.join(parts)} is not under {SHARED_DATA}; point KGTOOL_SHARED at a "
                    f"folder holding data/{parts[0] if parts else ''} (docs/data.md says where to get it)")
    return p


#: pyproject.toml's timeout is for every test; a test marked slow gets this one (unless it names its own).
SLOW_TIMEOUT_S = 900


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("slow") is not None and item.get_closest_marker("timeout") is None:
            item.add_marker(pytest.mark.timeout(SLOW_TIMEOUT_S))


@pytest.fixture(autouse=True)
def seeded():
    """Python's, NumPy's global and torch's random generators seeded before every test: a test that draws
    without its own seed draws the same values in every run and in any order of the suite."""
    import numpy as np

    random.seed(0)
    np.random.seed(0)
    import torch  # every test session imports it anyway (kgtool's models)

    torch.manual_seed(0)
    yield


@pytest.fixture
def ctrl_c():
    """Python's own SIGINT handler for the test, put back after: a test that simulates Ctrl-C in this process
    (``_thread.interrupt_main``) needs it. Started with SIGINT ignored (``nohup python -m pytest &`` from a
    script, cron, many CI runners), Python installs no handler, and ``interrupt_main`` then does nothing: the run
    it should stop trains on to its budget."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, before)


@pytest.fixture
def processes():
    """A list for the ``subprocess.Popen`` objects a test starts: each one still running when the test ends
    (passed or failed) is killed, with its process group when it leads one (``start_new_session=True``)."""
    started: list[subprocess.Popen] = []
    yield started
    for proc in started:
        if proc.poll() is None:
            try:
                if os.getpgid(proc.pid) == proc.pid:
                    os.killpg(proc.pid, signal.SIGKILL)
                else:
                    proc.kill()
            except (ProcessLookupError, PermissionError):
                pass
        try:
            proc.communicate(timeout=60)
        except (subprocess.TimeoutExpired, ValueError, OSError):
            pass


@pytest.fixture(autouse=True)
def _sigint_handler_kept():
    """Every test leaves SIGINT's handler as it found it. A handler left changed (e.g. to SIG_DFL or SIG_IGN by
    a library) makes ``_thread.interrupt_main`` do nothing, and the kill tests stop their runs with it: they
    would train on forever. So a changed handler is put back, with a warning naming the test."""
    before = signal.getsignal(signal.SIGINT)
    yield
    after = signal.getsignal(signal.SIGINT)
    if after is not before:
        signal.signal(signal.SIGINT, before)
        warnings.warn(f"the test left SIGINT's handler changed ({after!r}, was {before!r}); put back", stacklevel=1)


@pytest.fixture
def store_root(tmp_path: Path) -> Path:
    return tmp_path / "outputs"
