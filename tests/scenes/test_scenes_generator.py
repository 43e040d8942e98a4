"""The built-in generator: determinism, vocabulary, layout sanity, visibility of targets."""

from __future__ import annotations

import numpy as np
import pytest

from kgtool.errors import KgtoolError
from kgtool.scenes.generator import generate_scene
from kgtool.scenes.model import parse_object_id
from kgtool.sim.world import World
from kgtool.vocab import DEFAULT_ROOMS, DEFAULT_VOCABULARY, room_of_floorplan

SAMPLE = (1, 7, 205, 212, 303, 318, 402, 427)


@pytest.fixture(scope="module")
def scenes():
    return {fp: generate_scene(fp, seed=0) for fp in SAMPLE}


def test_deterministic_from_seed(scenes):
    again = generate_scene(7, seed=0)
    assert again.to_dict() == scenes[7].to_dict()
    other = generate_scene(7, seed=1)
    assert other.to_dict() != scenes[7].to_dict()


def test_room_types_vocabulary_and_ids(scenes):
    for fp, s in scenes.items():
        room = room_of_floorplan(fp).name
        assert s.room_type == room and s.source == "builtin" and s.scene_id == f"FloorPlan{fp}"
        assert set(s.types) <= set(DEFAULT_VOCABULARY.types)
        ids = [o.object_id for o in s.objects]
        assert len(ids) == len(set(ids))
        for o in s.objects:
            t, c = parse_object_id(o.object_id)
            assert t == o.type and np.allclose(c, o.center, atol=0.0151)
        # reachable cells on the lattice, inside the room, away from every floor-standing box
        x0, x1, z0, z1 = s.extras["room_bounds"]
        r = s.reachable
        assert len(r) >= 18
        assert (r[:, 0] > x0).all() and (r[:, 0] < x1).all() and (r[:, 1] > z0).all() and (r[:, 1] < z1).all()
        for o in s.objects:
            if o.center[1] - o.size[1] / 2 < 0.05 and o.size[1] > 0.3:  # standing on the floor
                inside = ((np.abs(r[:, 0] - o.center[0]) < o.size[0] / 2)
                          & (np.abs(r[:, 1] - o.center[2]) < o.size[2] / 2))
                assert not inside.any(), (fp, o.object_id)


def test_targets_visible_and_present(scenes):
    targets = {t for r in DEFAULT_ROOMS.values() for t in r.targets}
    for fp, s in scenes.items():
        w = World(s)
        for t in set(s.types) & targets:
            assert w.goal_mask(t).any(), (fp, t)
        room = DEFAULT_ROOMS[s.room_type]
        targets_present = [t for t in room.targets if s.objects_of_type(t)]
        parents_present = [t for t in room.parents if s.objects_of_type(t)]
        assert len(targets_present) >= len(room.targets) - 2, (fp, targets_present)
        # 2: small bathrooms sized like iTHOR's may have no vanity (5 of ALFRED's 30 real bathrooms list 1-2)
        assert len(parents_present) >= 2, (fp, parents_present)


def test_kitchen_rules(scenes):
    s = scenes[1]
    by_id = {o.object_id: o for o in s.objects}
    assert s.objects_of_type("StoveBurner") and s.objects_of_type("CounterTop") and s.objects_of_type("Fridge")
    for o in s.objects_of_type("Toaster") + s.objects_of_type("CoffeeMachine"):
        assert by_id[o.receptacle].type == "CounterTop"
        # standing on the counter top
        top = by_id[o.receptacle]
        assert o.center[1] - o.size[1] / 2 == pytest.approx(top.center[1] + top.size[1] / 2, abs=0.01)


def test_unknown_floorplan():
    with pytest.raises(KgtoolError, match="no known room type"):
        generate_scene(99)
