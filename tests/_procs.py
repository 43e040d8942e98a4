"""Helpers for tests that start processes (the ``processes`` fixture of conftest.py ends them)."""

from __future__ import annotations

import signal


def sigint_default() -> None:
    """``preexec_fn`` of a child that the test stops with SIGINT: the default action again, so the child's
    Python installs its handler even when the suite runs with SIGINT ignored (the child would inherit that)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
