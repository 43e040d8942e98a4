"""World on hand-made scenes: states, moves, visibility, boxes, goal masks, shortest paths, features."""

from __future__ import annotations

import random

import numpy as np
import pytest

from kgtool.actions import DONE, LOOK_DOWN, LOOK_UP, MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT
from kgtool.errors import KgtoolError
from kgtool.scenes.model import Scene, SceneObject, make_object_id
from kgtool.sim.world import SimConfig, World, format_state_key, parse_state_key

CY = SimConfig().camera_height
CORRIDOR = [(0, 0), (0, 0.25), (0, 0.5)]


def obj(t, center, size=(0.2, 0.2, 0.2)):
    return SceneObject(make_object_id(t, center), t, tuple(float(c) for c in center), tuple(size))


def scene(objects, reachable=CORRIDOR, **extras):
    return Scene(1, "kitchen", np.array(reachable, dtype=float), tuple(objects), extras=dict(extras))


def test_state_keys():
    assert format_state_key(-1.25, 1.75, 225, 0) == "-1.25|1.75|225|0"
    assert format_state_key(-0.0001, 0.5, 0, 30) == "0.00|0.50|0|30"
    assert parse_state_key("-1.25|1.75|225|0") == (-1.25, 1.75, 225, 0)
    for bad in ("1|2|3", "a|b|0|0", "0|0|45.5|0", "nan|0|0|0"):
        with pytest.raises(KgtoolError, match="not a state key"):
            parse_state_key(bad)


def test_states_and_transitions():
    w = World(scene([obj("Mug", (0, CY, 1.5))]))
    assert w.n_states == 3 * 8 * 2
    assert w.states[:3] == ["0.00|0.00|0|0", "0.00|0.00|0|30", "0.00|0.00|45|0"]
    assert w.transitions.dtype == np.int32 and w.transitions.shape == (48, 6)
    i = w.state_index
    s = i["0.00|0.00|0|0"]
    assert w.states[w.step(s, MOVE_AHEAD)] == "0.00|0.25|0|0"
    assert w.states[w.step(s, ROTATE_RIGHT)] == "0.00|0.00|45|0"
    assert w.states[w.step(s, ROTATE_LEFT)] == "0.00|0.00|315|0"
    assert w.states[w.step(s, LOOK_DOWN)] == "0.00|0.00|0|30"
    assert w.step(s, LOOK_UP) == s  # already at the top horizon
    assert w.step(s, DONE) == s
    assert w.step(i["0.00|0.00|0|30"], LOOK_DOWN) == i["0.00|0.00|0|30"]
    assert w.step(i["0.00|0.00|180|0"], MOVE_AHEAD) == i["0.00|0.00|180|0"]  # unreachable cell: unchanged
    assert w.step(i["0.00|0.50|0|0"], MOVE_AHEAD) == i["0.00|0.50|0|0"]
    assert w.step(i["0.00|0.50|180|30"], MOVE_AHEAD) == i["0.00|0.25|180|30"]
    # only horizon-0 starts, uniformly over cells and rotations
    starts = {w.states[w.random_state(np.random.default_rng(k))] for k in range(200)}
    assert all(k.endswith("|0") for k in starts) and len(starts) == 24
    assert w.states[w.start_states(random.Random(3))].endswith("|0")


def test_diagonal_move():
    w = World(scene([], reachable=[(0, 0), (0.25, 0.25), (-0.25, -0.25), (0.25, 0)]))
    i = w.state_index
    assert w.states[w.step(i["0.00|0.00|45|0"], MOVE_AHEAD)] == "0.25|0.25|45|0"
    assert w.states[w.step(i["0.00|0.00|225|0"], MOVE_AHEAD)] == "-0.25|-0.25|225|0"
    assert w.states[w.step(i["0.00|0.00|90|0"], MOVE_AHEAD)] == "0.25|0.00|90|0"
    assert w.step(i["0.00|0.00|135|0"], MOVE_AHEAD) == i["0.00|0.00|135|0"]
    assert w.visible_ptr.tolist() == [0] * (w.n_states + 1)  # no objects


def test_visibility_and_exact_box():
    w = World(scene([obj("Mug", (0, CY, 1.5))]))
    vis = w.visible(w.state_index["0.00|0.00|0|0"])
    assert len(vis) == 1 and vis[0][0].type == "Mug"
    e = 150 * 0.1 / 1.4  # corners at depth 1.4, half-width 0.1, focal 150
    assert vis[0][1] == pytest.approx((150 - e, 150 - e, 150 + e, 150 + e), abs=1e-4)
    seen = {(r, h) for r in range(0, 360, 45) for h in (0, 30)
            if w.visible_types(w.state_index[f"0.00|0.00|{r}|{h}"])}
    assert seen == {(r, h) for r in (315, 0, 45) for h in (0, 30)}
    e = 150 * 0.1 / 0.9
    box = w.visible(w.state_index["0.00|0.50|0|0"])[0][1]
    assert box == pytest.approx((150 - e, 150 - e, 150 + e, 150 + e), abs=1e-4)
    # CSR layout
    assert w.visible_ptr.dtype == np.int64 and w.visible_obj.dtype == np.int32
    assert w.visible_box.dtype == np.float32 and w.visible_box.shape == (len(w.visible_obj), 4)
    assert w.visible_ptr[-1] == len(w.visible_obj) == 18  # 3 cells x 3 rotations x 2 horizons


def test_visibility_distance_and_shortest_paths():
    w = World(scene([obj("Mug", (0, CY, 1.75))]))
    i = w.state_index
    goal = w.goal_mask("Mug")
    assert not goal[i["0.00|0.00|0|0"]]  # footprint 1.65 m away > 1.5 m
    assert goal[i["0.00|0.25|0|0"]]  # 1.40 m
    d = w.distance_to("Mug")
    assert d.dtype == np.int32
    assert d[i["0.00|0.25|0|0"]] == 1
    assert d[i["0.00|0.00|0|0"]] == 2  # MoveAhead
    assert d[i["0.00|0.00|180|0"]] == 6  # four rotations and a move
    assert d[i["0.00|0.50|180|0"]] == 4  # three rotations to 315
    assert (d >= 1).all()
    assert w.distance_to("Apple").tolist() == [-1] * w.n_states
    assert not w.goal_mask("Apple").any()
    # a shorter range (1.2 m): only the nearest cell (1.15 m) sees it
    w1 = World(w.scene, SimConfig(visibility_distance=1.2))
    assert w1.goal_mask("Mug")[i["0.00|0.50|0|0"]] and not w1.goal_mask("Mug")[i["0.00|0.25|0|0"]]


def test_occlusion_and_containers():
    target = obj("Mug", (0, CY, 1.5))
    wall = obj("Painting", (0, CY, 1.0), (0.6, 0.6, 0.1))
    w = World(scene([target, wall]))
    assert not w.goal_mask("Mug").any()  # fully hidden behind the painting from every cell
    assert w.goal_mask("Painting").any()
    assert World(w.scene, SimConfig(occlusion=False)).goal_mask("Mug").any()
    # see-through types do not block
    assert World(scene([target, obj("ShowerGlass", (0, CY, 1.0), (0.6, 0.6, 0.1))])).goal_mask("Mug").any()
    # wall boxes of the room shell block too
    walled = scene([target], occluders=[{"center": [0, CY, 1.0], "size": [0.6, 0.6, 0.1]}])
    assert not World(walled).goal_mask("Mug").any()
    # an apple inside a closed fridge is hidden; the fridge is seen
    fridge = obj("Fridge", (0, 1.0, 1.5), (0.8, 2.0, 0.6))
    apple = obj("Apple", (0, 1.0, 1.5), (0.1, 0.1, 0.1))
    wf = World(scene([fridge, apple]))
    assert wf.goal_mask("Fridge").any() and not wf.goal_mask("Apple").any()
    # partly hidden: half of the mug behind a narrow box stays visible
    half = obj("Box", (-0.08, CY, 1.0), (0.1, 0.6, 0.1))
    assert World(scene([target, half])).goal_mask("Mug")[w.state_index["0.00|0.00|0|0"]]


def test_type_features_largest_instance():
    near = obj("Mug", (0, CY, 1.0))
    far = obj("Mug", (0.3, CY, 1.5), (0.1, 0.1, 0.1))
    w = World(scene([near, far, obj("Apple", (0, CY - 0.3, 1.2), (0.1, 0.1, 0.1))]))
    s = w.state_index["0.00|0.00|0|0"]
    types = ["Apple", "Mug", "Bread"]
    f = w.type_features(types)
    assert f.shape == (w.n_states, 3, 4) and f.dtype == np.float32
    e = 150 * 0.1 / 0.9
    assert f[s, 1].tolist() == pytest.approx([1.0, 0.5, 0.5, (2 * e) ** 2 / 300 ** 2], abs=1e-6)
    assert f[s, 0, 0] == 1.0 and f[s, 0, 2] > 0.5  # the apple is below the centre
    assert f[s, 2].tolist() == [0, 0, 0, 0]
    assert w.type_features(types) is f  # cached
    # features agree with the CSR arrays everywhere
    for st in range(w.n_states):
        assert bool(f[st, 1, 0]) == ("Mug" in w.visible_types(st))


def test_arrays_round_trip_and_config_change():
    sc = scene([obj("Mug", (0, CY, 1.5))])
    w = World(sc)
    again = World.from_arrays(sc, SimConfig(), w.arrays())
    for name in ("transitions", "visible_ptr", "visible_obj", "visible_box"):
        np.testing.assert_array_equal(getattr(again, name), getattr(w, name))
    other = World.from_arrays(sc, SimConfig(visibility_distance=0.5), w.arrays())
    assert len(other.visible_obj) < len(w.visible_obj)  # recomputed for the other configuration


def test_sim_config_validation():
    for kwargs in ({"horizons": (30, 0)}, {"horizons": ()}, {"rotation_step": 30}, {"fov": 0},
                   {"visibility_distance": -1}):
        with pytest.raises(KgtoolError):
            SimConfig(**kwargs)
    w = World(scene([], reachable=[(0, 0)]), SimConfig(horizons=(-30, 0, 30, 60), rotation_step=90))
    assert w.n_states == 16
    s = w.state_index["0.00|0.00|90|0"]
    assert w.states[w.step(s, LOOK_UP)] == "0.00|0.00|90|-30"
    assert w.states[w.step(s, ROTATE_RIGHT)] == "0.00|0.00|180|0"
    assert all(w.states[k].endswith("|0") for k in w.start_candidates)
