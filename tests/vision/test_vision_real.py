"""Vision on the real reference data in ../shared (skipped when absent)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import shared_path

pytestmark = pytest.mark.shared


def test_savn_layout_reader_on_mjolnirs_real_hdf5():
    """MJOLNIR's glove_thorv1_300.hdf5 is the same layout (one dataset per key): read it with the reader the
    features use and compare with the text release of the same vectors."""
    from kgtool.vision.savn_io import read_savn

    h5 = shared_path("mjolnir", "glove_thorv1_300.hdf5")
    txt = shared_path("mjolnir", "glove_thorv1_300.txt")
    keys, arrays = read_savn(h5, shape=(300,))
    assert len(keys) == 106 and arrays.shape == (106, 300)
    rows = {}
    for line in txt.read_text(encoding="utf-8").splitlines():
        parts = line.split()
        rows[parts[0]] = np.array(parts[1:], dtype=np.float64)
    assert set(rows) == set(keys)
    for k, a in zip(keys, arrays):
        assert np.allclose(a, rows[k], atol=1e-5)


def test_renderer_on_a_real_alfred_floorplan():
    """A real iTHOR floorplan (ALFRED's FloorPlan1 layout and object poses): objects the simulator reports
    visible are drawn inside the boxes it reports, and at least one is drawn in most frames where any is."""
    from kgtool.scenes.import_alfred import import_alfred
    from kgtool.sim.world import SimConfig, World
    from kgtool.vision.render import Renderer

    (scene,) = import_alfred(shared_path("alfred"), floorplans=(1,))
    world = World(scene, SimConfig(image_size=64))
    renderer = Renderer.for_world(world, 64)
    rng = np.random.default_rng(0)
    frames_with_visible = drawn = inside = total = 0
    for s in rng.choice(world.n_states, size=40, replace=False):
        frame, ids = renderer.render(renderer.pose_of_state(world, int(s)), return_ids=True)
        assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8
        vis = [(scene.objects.index(o), box) for o, box in world.visible(int(s))]
        if not vis:
            continue
        frames_with_visible += 1
        drawn += any((ids == k).any() for k, _ in vis)
        for k, (x1, y1, x2, y2) in vis:
            rr, cc = np.nonzero(ids == k)
            if len(rr):
                total += 1
                inside += (cc.min() >= np.floor(x1) and cc.max() <= np.ceil(x2)
                           and rr.min() >= np.floor(y1) and rr.max() <= np.ceil(y2))
    assert frames_with_visible >= 10
    assert drawn >= 0.8 * frames_with_visible
    assert total > 0 and inside == total
