"""`kgtool scenes export --format mjolnir` checked against what the released MJOLNIR's loaders index (without
its code): datasets/offline_controller_with_small_rotation.py (grid, graph, visible_object_map, the feature
file's keys, objects_bb per state), models/mjolnir_o.py (gcn/adjmat.dat, gcn/objects.txt, the GloVe table,
type keys with flat box lists), episodes/test_val_episode.py (c2p_prob.json, test_val_split/*.pkl). Then kgtool
reads the export back, and every bad input is one line."""

from __future__ import annotations

import json
import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from _train_world import TYPES, adjacency, tiny_scene, tiny_store
from kgtool.artifacts import ArtifactStore
from kgtool.cli import app
from kgtool.evaluate.release_pickle import RECORD_KEYS
from kgtool.scenes.import_savn import import_savn
from kgtool.scenes.model import SceneObject
from kgtool.scenes.store import load_scene_set, write_scene_set
from kgtool.sim.world import World

runner = CliRunner()
MUG2 = SceneObject("Mug|+1.90|+0.98|+0.90", "Mug", (1.9, 0.98, 0.9), (0.1, 0.1, 0.1))


def two_mug_scene():
    s = tiny_scene(1)
    return type(s)(s.floorplan, s.room_type, s.reachable, s.objects + (MUG2,))


def _m(store, room, targets=("Mug", "Toaster"), parents=("CounterTop", "Sink"), values=((0.6, 0.4), (1.0, 0.0))):
    with store.begin("m", room, params={"tiny": room}) as w:
        lines = ["," + ",".join(parents)] + [t + "," + ",".join(f"{v:g}" for v in row) for t,
                                             row in zip(targets, values)]
        (w / "M.csv").write_text("\n".join(lines) + "\n")
        np.save(w / "M.npy", np.array(values))


def _features(store, scene_set, name="tinyfeat"):
    import h5py

    with store.begin("features", name, params={"tiny": 1}) as w:
        (w / "encoder.json").write_text(json.dumps({"kind": "test"}))
        rng = np.random.default_rng(0)
        for fp in scene_set.floorplans():
            folder = w / f"FloorPlan{fp}"
            folder.mkdir()
            with h5py.File(folder / "resnet18_featuremap.hdf5", "w") as f:
                for key in scene_set.world(fp).states:
                    f.create_dataset(key, data=rng.random((512, 7, 7), dtype=np.float32))


@pytest.fixture(scope="module")
def store_dir(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("mjolnir") / "o"
    store = tiny_store(root)
    with store.begin("scenes", "two", params={"two": 1}) as w:
        write_scene_set(w, [two_mug_scene(), tiny_scene(2, 0.25)])
    for room in ("living_room", "bedroom", "bathroom"):
        _m(store, room)
    ss = load_scene_set(store, "two")
    _features(store, ss)
    r = runner.invoke(app,
                      ["episodes", "--scenes", "two", "--rooms", "kitchen", "--floorplans", "1,2", "--per-room", "6",
                            "--name", "e", "--out", str(root)])
    assert r.exit_code == 0, r.output
    return root


@pytest.fixture(scope="module")
def export(store_dir) -> Path:
    r = runner.invoke(app, ["scenes", "export", "--format", "mjolnir", "--scenes", "two", "--features", "tinyfeat",
                            "--episodes", "e", "--val-episodes", "e", "--out", str(store_dir)])
    assert r.exit_code == 0, r.output
    assert "note: embeddings/offline/v1 has 8-d word vectors; the release's network is built for 300-d" in r.output
    assert "ln -s" in r.output and "/data data" in r.output
    return ArtifactStore(store_dir).resolve("two", "mjolnir").path


def release_key(x: float, z: float, rotation: float, horizon: float) -> str:
    """ThorAgentState.__init__ + __str__: round(x, 2), round(z, 2), round(rotation), round(horizon)."""
    return "{:0.2f}|{:0.2f}|{:d}|{:d}".format(round(x, 2), round(z, 2), round(rotation), round(horizon))


def test_offline_folders_have_what_the_controller_indexes(export, store_dir):
    import h5py

    ss = load_scene_set(ArtifactStore(store_dir), "two")
    types = (export / "data/gcn/objects.txt").read_text().splitlines()
    for fp in (1, 2):
        folder = export / f"data/thor_v1_offline_data/FloorPlan{fp}"
        world = ss.world(fp)
        graph = json.loads((folder / "graph.json").read_text())
        nodes = [n["id"] for n in graph["nodes"]]
        assert graph["directed"] is True and "links" in graph and nodes == world.states
        assert all(release_key(*(float(v) for v in k.split("|"))) == k for k in nodes)  # its own str() of each key
        grid = json.loads((folder / "grid.json").read_text())
        assert all(set(p) == {"x", "y", "z"} for p in grid)
        # reset(): the state grid[0] at each of its rotations, horizon 0, must be a frame and a box entry
        resets = {release_key(grid[0]["x"], grid[0]["z"], r, 0) for r in range(0, 360, 45)}
        bb = json.loads((folder / "objects_bb.json").read_text())
        assert set(bb) == set(nodes) and resets <= set(bb)  # every state, also those that see nothing
        assert sum(1 for v in bb.values() if not v) > 0
        for per in bb.values():
            for key, boxes in per.items():
                assert "|" not in key and key in types and len(boxes) % 4 == 0 and boxes
        vis = json.loads((folder / "visible_object_map.json").read_text())
        assert all("|" in k and set(v) <= set(nodes) for k, v in vis.items())
        with h5py.File(folder / "resnet18_featuremap.hdf5", "r") as f:
            assert set(f.keys()) == set(nodes) and f[nodes[0]].shape == (512, 7, 7)
    # the two mugs of FloorPlan1, one flat list in object order where both are seen
    w1 = ss.world(1)
    bb = json.loads((export / "data/thor_v1_offline_data/FloorPlan1/objects_bb.json").read_text())
    both = [s for s in range(w1.n_states)
            if {w1.objects[int(o)].object_id for o in w1.visible_obj[w1.visible_ptr[s]:w1.visible_ptr[s + 1]]}
            >= {"Mug|+1.90|+0.98|+0.40", MUG2.object_id}]
    assert both
    s = both[0]
    rows = {w1.objects[int(o)].object_id: w1.visible_box[j] for j, o in
            enumerate(w1.visible_obj[w1.visible_ptr[s]:w1.visible_ptr[s + 1]], w1.visible_ptr[s])}
    expect = [round(float(v), 3) for oid in ("Mug|+1.90|+0.98|+0.40", MUG2.object_id) for v in rows[oid]]
    assert bb[w1.states[s]]["Mug"] == expect


def test_graph_glove_and_rewards_as_the_model_loads_them(export):
    import h5py
    import scipy.sparse as sp

    types = (export / "data/gcn/objects.txt").read_text().splitlines()
    assert tuple(types) == TYPES
    a = torch.load(export / "data/gcn/adjmat.dat", weights_only=True)  # the release: torch.load(...)
    assert a.dtype == torch.int64 and torch.equal(a, torch.from_numpy(adjacency()))
    assert sp.coo_matrix(a).shape == (len(TYPES), len(TYPES))  # its normalize_adj starts with sp.coo_matrix(A_raw)
    with h5py.File(export / "data/thor_glove/glove_thorv1_300.hdf5", "r") as f:
        assert all(f[t][:].shape == (8,) for t in types)  # glove.glove_embeddings[self.objects[i]][:]
    c2p = json.loads((export / "data/c2p_prob.json").read_text())
    assert set(c2p) == {"Kitchen", "Living_Room", "Bedroom", "Bathroom"}
    assert c2p["Kitchen"]["Mug"] == {"CounterTop": 0.6, "Sink": 0.4}


RELEASE_STUB = textwrap.dedent('''
    import os, pickle, sys, json
    os.makedirs("datasets", exist_ok=True)
    open("datasets/__init__.py", "w").close()
    open("datasets/offline_controller_with_small_rotation.py", "w").write(
        "class ThorAgentState:\\n"
        "    def __init__(self, x, y, z, rotation, horizon):\\n"
        "        self.x, self.y, self.z = round(x, 2), y, round(z, 2)\\n"
        "        self.rotation, self.horizon = round(rotation), round(horizon)\\n"
        "    def __str__(self):\\n"
        "        return '{:0.2f}|{:0.2f}|{:d}|{:d}'.format(self.x, self.z, round(self.rotation), "
        "round(self.horizon))\\n")
    sys.path.insert(0, os.getcwd())
    data = pickle.load(open(sys.argv[1], "rb"))  # episodes/test_val_episode.py: pickle.load(self.file)
    print(json.dumps([{**{k: v for k, v in r.items() if k != "state"}, "state": str(r["state"]),
                       "cls": type(r["state"]).__module__ + "." + type(r["state"]).__name__, "y": r["state"].y}
                      for r in data]))
''')


def test_episode_pickles_load_in_the_release_and_back_in_kgtool(export, store_dir, tmp_path):
    from kgtool.evaluate.episodes import load_episodes

    pkl = export / "test_val_split/kitchen_test.pkl"
    assert (export / "test_val_split/kitchen_val.pkl").read_bytes() == pkl.read_bytes()
    script = tmp_path / "stub.py"
    script.write_text(RELEASE_STUB)
    p = subprocess.run([sys.executable, str(script), str(pkl)], capture_output=True, text=True, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    recs = json.loads(p.stdout)
    _, eps = load_episodes(ArtifactStore(store_dir), "e")
    eps = [e for e in eps if e.optimal_length >= 1]
    assert len(recs) == len(eps) == 6
    ss = load_scene_set(ArtifactStore(store_dir), "two")
    for r, e in zip(recs, eps):
        assert set(r) - {"cls", "y"} == set(RECORD_KEYS)
        assert r["cls"] == "datasets.offline_controller_with_small_rotation.ThorAgentState"
        assert r["scene"] == f"FloorPlan{e.floorplan}" and r["state"] == e.start and r["room"] == "Kitchen"
        assert r["goal_object_type"] == e.target and r["y"] == pytest.approx(0.9009992, abs=1e-4)
        world = ss.world(e.floorplan)
        assert r["task_data"] == sorted(o.object_id for o in world.objects if o.type == e.target)
        assert len(r["glove_embedding"]) == 8
    out = store_dir
    res = runner.invoke(app, ["episodes", "--savn", str(pkl), "--scenes", "two", "--name", "back", "--out", str(out)])
    assert res.exit_code == 0, res.output
    _, back = load_episodes(ArtifactStore(out), "back")
    assert [(b.floorplan, b.target, b.start, b.optimal_length) for b in back] == \
        [(e.floorplan, e.target, e.start, e.optimal_length) for e in eps]


def test_scenes_import_reads_the_export_back(export, store_dir):
    ss = load_scene_set(ArtifactStore(store_dir), "two")
    for scene in import_savn(export / "data"):
        w0, w1 = ss.world(scene.floorplan), World(scene)
        assert w1.states == w0.states
        np.testing.assert_array_equal(w1.transitions, w0.transitions)
        np.testing.assert_array_equal(w1.visible_ptr, w0.visible_ptr)
        np.testing.assert_array_equal(w1.visible_obj, w0.visible_obj)
        np.testing.assert_allclose(w1.visible_box, w0.visible_box, atol=1e-3)


def test_without_features_it_says_what_to_run(store_dir, tmp_path):
    r = runner.invoke(app, ["scenes", "export", "--format", "mjolnir", "--scenes", "tiny", "--floorplans", "1",
                            "--episodes", "e", "--out", str(store_dir), "--name", "nofeat"])
    assert r.exit_code == 2 and "FloorPlan2 is not among the exported floorplans" in r.output, r.output
    assert not (ArtifactStore(store_dir).root / "mjolnir" / "nofeat").exists()
    r = runner.invoke(app, ["scenes", "export", "--format", "mjolnir", "--scenes", "tiny", "--floorplans", "1,2",
                            "--episodes", "e", "--out", str(store_dir), "--name", "nofeat"])
    assert r.exit_code == 0, r.output
    assert "no resnet18_featuremap.hdf5: the release's offline controller opens it for every floorplan; run " \
           "`kgtool features build --scenes tiny`" in r.output
    art = ArtifactStore(store_dir).resolve("nofeat", "mjolnir").path
    assert [p.name for p in art.rglob("*.hdf5")] == ["glove_thorv1_300.hdf5"]  # no stand-in feature file


def _bad(args, out: Path) -> str:
    r = runner.invoke(app, [*args, "--out", str(out)])
    assert r.exit_code == 2, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.output
    assert not list(out.rglob(".building-*"))
    return lines[0]


def test_missing_room_matrix_and_bad_lists(tmp_path):
    out = tmp_path / "o"
    store = tiny_store(out)
    r = runner.invoke(app, ["episodes", "--scenes", "tiny", "--rooms", "kitchen", "--floorplans", "1,2",
                            "--per-room", "2", "--out", str(out)])
    assert r.exit_code == 0, r.output
    line = _bad(["scenes", "export", "--format", "mjolnir", "--scenes", "tiny"], out)
    assert "no m/living_room artifact" in line and "kgtool build-m --room living_room" in line
    assert not (out / "mjolnir").exists()
    for room in ("living_room", "bedroom", "bathroom"):
        _m(store, room)
    line = _bad(["scenes", "export", "--format", "mjolnir", "--scenes", "tiny", "--episodes", "nosuch"], out)
    assert "kgtool episodes" in line
    line = _bad(["scenes", "export", "--format", "savn", "--episodes", "e"], out)
    assert "belong to --format mjolnir" in line


class _Evil:
    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        import os

        return (os.mkdir, (self.path,))


@pytest.mark.parametrize("case", ["code", "not-a-list", "record-not-dict", "corrupt"])
def test_bad_pickles(tmp_path, case):
    out = tmp_path / "o"
    tiny_store(out)
    marker = tmp_path / "ran"
    f = tmp_path / "kitchen_test.pkl"
    good = {"scene": "FloorPlan1", "state": {"x": 0.0, "y": 0.9, "z": 0.0, "rotation": 0, "horizon": 0},
            "task_data": ["Mug|+1.90|+0.98|+0.40"], "goal_object_type": "Mug"}
    data = {"code": pickle.dumps([good, {"scene": _Evil(str(marker))}]), "not-a-list": pickle.dumps({"a": 1}),
            "record-not-dict": pickle.dumps([good, 7]), "corrupt": b"\x80\x04garbage"}[case]
    f.write_bytes(data)
    line = _bad(["episodes", "--savn", str(f), "--scenes", "tiny"], out)
    assert str(f) in line
    expect = {"code": "record 2 holds posix.mkdir, which is not data; refused, nothing of it was run",
              "not-a-list": "expected a list of episode records, found a dict",
              "record-not-dict": "record 2 is malformed", "corrupt": "not a pickled episode list"}[case]
    assert expect in line, line
    assert not marker.exists()
    assert not (out / "episodes").exists()


MAKE_RELEASE_PICKLE = textwrap.dedent('''
    import os, pickle, sys, types
    import numpy as np
    mod = types.ModuleType("datasets.offline_controller_with_small_rotation")
    class ThorAgentState:
        def __init__(self, x, y, z, rotation, horizon):
            self.x, self.y, self.z, self.rotation, self.horizon = x, y, z, rotation, horizon
    ThorAgentState.__module__ = mod.__name__
    mod.ThorAgentState = ThorAgentState
    sys.modules["datasets"] = types.ModuleType("datasets")
    sys.modules[mod.__name__] = mod
    rec = {"scene": "FloorPlan1", "state": ThorAgentState(0.25, 0.9009992, 0.5, 90, 0),
           "task_data": ["Mug|+1.90|+0.98|+0.40"], "goal_object_type": "Mug", "room": "Kitchen",
           "glove_embedding": np.arange(8, dtype=np.float32)}
    pickle.dump([rec], open(sys.argv[1], "wb"), protocol=int(sys.argv[2]))
''')


@pytest.mark.parametrize("protocol", [0, 2, 3, 4])
def test_a_release_pickled_list_with_its_classes_reads_as_data(tmp_path, protocol):
    """As the release's authors would have pickled it: ThorAgentState instances and numpy vectors."""
    from kgtool.evaluate.release_pickle import StateRecord, read_release_pickle

    script, f = tmp_path / "make.py", tmp_path / "kitchen_test.pkl"
    script.write_text(MAKE_RELEASE_PICKLE)
    subprocess.run([sys.executable, str(script), str(f), str(protocol)], check=True)
    [rec] = read_release_pickle(f)
    assert isinstance(rec["state"], StateRecord) and vars(rec["state"]) == {
        "x": 0.25, "y": 0.9009992, "z": 0.5, "rotation": 90, "horizon": 0}
    assert rec["glove_embedding"].dtype == np.float32 and rec["glove_embedding"].tolist() == list(range(8))
    out = tmp_path / "o"
    tiny_store(out)
    r = runner.invoke(app, ["episodes", "--savn", str(f), "--scenes", "tiny", "--out", str(out)])
    assert r.exit_code == 0, r.output
    from kgtool.evaluate.episodes import load_episodes

    [e] = load_episodes(ArtifactStore(out), "savn")[1]
    assert (e.floorplan, e.target, e.start, e.target_ids) == (1, "Mug", "0.25|0.50|90|0", ("Mug|+1.90|+0.98|+0.40",))
