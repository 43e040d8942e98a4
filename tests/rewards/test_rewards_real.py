"""build-m on real data: ALFRED's kitchens (via the scenes stage's importer) against MJOLNIR's c2p_prob_v1."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import shared_path
from kgtool.artifacts import ArtifactStore
from kgtool.rewards.config import MConfig
from kgtool.rewards.stage import build_partial_reward_matrix
from kgtool.scenes.sources import load_scene_source

pytestmark = pytest.mark.shared


def _importer():
    try:
        from kgtool.scenes.import_alfred import import_alfred  # noqa: F401
    except ImportError as exc:
        pytest.skip(f"the ALFRED importer (kgtool.scenes.import_alfred.import_alfred) is not available: {exc}")


def test_alfred_kitchens_against_mjolnir_v1(store_root: Path):
    alfred = shared_path("alfred")
    ref = shared_path("mjolnir", "c2p_prob_v1.json")
    _importer()
    store = ArtifactStore(store_root)
    source = load_scene_source(store, str(alfred))
    assert sorted(f for f in source.scenes if f <= 30) == list(range(1, 31))
    res = build_partial_reward_matrix(store, MConfig("kitchen"), source, reference=ref)
    m = res.matrix
    assert res.artifact.manifest["params"]["floorplans"] == list(range(1, 21))
    assert res.artifact.manifest["inputs"]["scenes"]["kind"] == "folder"
    sums = m.values.sum(axis=1)
    assert np.all((np.abs(sums - 1) < 1e-9) | (sums == 0))
    # ALFRED positions pickupables and receptacles only: the Toaster and the CoffeeMachine, and the
    # StoveBurner column, are empty there
    stats = res.artifact.manifest["stats"]
    for t in ("Bread", "Mug", "Apple", "Spatula"):
        assert stats["target_instances"][t] > 0, t
        assert t not in res.zero_rows, t
    assert {"Toaster", "CoffeeMachine"} <= set(res.zero_rows)
    assert "target Toaster has no positioned instance in these floorplans: its row is all zero" in res.warnings
    assert "parent StoveBurner has no positioned instance in these floorplans: its column is empty" in res.warnings
    assert not m.values[:, m.parents.index("StoveBurner")].any()
    c = res.comparison
    assert c is not None and len(c.rows) == 6
    assert all(r.l1 is None or 0 <= r.l1 <= 2 for r in c.rows)
    bread = next(r for r in c.rows if r.target == "Bread")
    assert bread.argmax == ["CounterTop"] and bread.agree  # bread lies on counters in both
    assert (res.artifact.path / "reference.md").is_file()
