"""Property-based fuzzing of every reader of users' files (bounded for CI; benchmarks/fuzz_readers.py runs >=
10,000 cases each), and the named regression tests of what the fuzzing found."""

from __future__ import annotations

import functools
import io
import json
import threading
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings

import _fuzz_targets as ft
from kgtool.errors import KgtoolError

TARGETS = ft.targets()
CI_CASES = 40  # per reader: about 25 s for all of them on 2 cores


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_reader_gives_a_result_or_one_line(name, tmp_path):
    target = TARGETS[name]
    first = sorted(target.seed)[0]
    assert ft.check_case(target, tmp_path / "seed", (first, target.seed[first], True)) == "ok"  # a valid seed
    counter = [0]

    @settings(max_examples=CI_CASES, deadline=None, database=None, derandomize=True,
              phases=[Phase.generate, Phase.shrink], suppress_health_check=list(HealthCheck))
    @given(ft.case_strategy(target))
    def one(case):
        counter[0] += 1
        root = tmp_path / f"c{counter[0]}"
        root.mkdir()
        ft.check_case(target, root, case)  # raises on anything but a result or a one-line KgtoolError

    one()


# ----------------------------------------------------------------------------------------------- regressions
def _one_line(call, match: str) -> str:
    with pytest.raises(KgtoolError, match=match) as exc:
        call()
    assert "\n" not in str(exc.value)
    return str(exc.value)


def test_truncated_npy_is_one_line(tmp_path):
    """Found: np.load raised EOFError / tokenize.TokenError on a cut .npy header (graph reference, ALFRED grid)."""
    from kgtool.graph.compare import load_reference

    bio = io.BytesIO()
    np.save(bio, np.eye(3))
    for cut in (8, 20, 60):
        p = tmp_path / f"ref{cut}.npy"
        p.write_bytes(bio.getvalue()[:cut])
        _one_line(functools.partial(load_reference, p, ("A", "B", "C")), f"{p}: not a readable .npy reference adjacency")


def _alfred(tmp_path: Path, edit) -> Path:
    root = tmp_path / "alfred"
    for rel, data in ft._alfred_folder().items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(data)
    traj = root / "trajectories" / "FloorPlan1-traj_data.json"
    obj = json.loads(traj.read_text())
    edit(obj["scene"])
    traj.write_text(json.dumps(obj))
    return root


@pytest.mark.parametrize("edit, message", [
    (lambda s: s["init_action"].update(y=[1]), r"scene\.init_action\.y: position is not numeric"),
    (lambda s: s.update(init_action=[0.9]), r"scene\.init_action: expected a JSON object, got list"),
    (lambda s: s.update(object_poses=[[1, 2]]), r"scene\.object_poses\[0\] is not an object"),
    (lambda s: s.update(object_poses={"a": 1}), r"scene\.object_poses is not a list"),
    (lambda s: s["object_poses"][0].update(position=[0, 1, 2]),
     r"scene\.object_poses\[0\]\.position: expected a JSON object"),
])
def test_alfred_malformed_trajectory(tmp_path, edit, message):
    """Found: float() of a list, .get of a list or None in the ALFRED importer."""
    from kgtool.scenes.import_alfred import import_alfred

    root = _alfred(tmp_path, edit)
    _one_line(lambda: import_alfred(root), message)


@pytest.mark.parametrize("obj, message", [
    ({"objectType": "Mug", "axisAlignedBoundingBox": [1, 2]}, "axisAlignedBoundingBox: expected a JSON object"),
    ({"objectType": "Mug", "position": 7}, "position: expected a JSON object, got int"),
    ({"objectType": "Mug", "axisAlignedBoundingBox": {"center": [0, 0, 0], "size": {"x": 1}}},
     "box center: expected a JSON object, got list"),
])
def test_thor_metadata_malformed_object(tmp_path, obj, message):
    """Found: .get of a list / int / bool in the AI2-THOR metadata importer."""
    from kgtool.scenes.import_thor import import_thor_metadata

    p = tmp_path / "FloorPlan1-objects.json"
    p.write_text(json.dumps([obj]))
    _one_line(lambda: import_thor_metadata(p), message)


@pytest.mark.parametrize("file, edit, message", [
    ("metadata.json", lambda m: m["objects"][0].pop("objectId"), r"objects\[0\] is not an object with an objectId"),
    ("metadata.json", lambda m: m["objects"][0].pop("center"), "center: position is not numeric"),
    ("metadata.json", lambda m: m["objects"][0].update(size=[1, 2]), "size: expected 3 numbers, got 2"),
    ("metadata.json", lambda m: m["objects"][0].update(objectType=["Mug"]), "objectType is not a string"),
    ("metadata.json", lambda m: m.update(floor_y={"a": 1}), "floor_y: position is not numeric"),
    ("metadata.json", lambda m: m.update(grid_size=0), "grid_size 0.0 is not a lattice step"),
    ("grid.json", lambda g: g[0].update(y=[0.9]), r"grid\.json: position 0: position is not numeric"),
    ("objects_bb.json", lambda b: b["0.00|0.00|0|0"].update({"Mug|+00.50|+00.90|+00.00": [1, 2, 3]}),
     "3 numbers; expected 4 numbers per instance"),
    ("graph.json", lambda g: g.update(nodes=None), r'no list of "nodes"'),  # found: iterating None
    ("graph.json", lambda g: g.update(links=True), r'"links" is not a list'),  # found: iterating a bool
])
def test_savn_malformed_files(tmp_path, file, edit, message):
    """Found: KeyError, unhashable list / dict, float() of a list, a zero grid step in the SAVN importer."""
    from kgtool.scenes.import_savn import import_savn

    root = tmp_path / "savn"
    for rel, data in ft._savn_folder().items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(data)
    p = root / "FloorPlan1" / file
    obj = json.loads(p.read_text())
    edit(obj)
    p.write_text(json.dumps(obj))
    assert _one_line(lambda: import_savn(root), message).startswith(str(root / "FloorPlan1"))
    meta = root / "FloorPlan1" / "metadata.json"
    m = json.loads(ft._savn_folder()["FloorPlan1/metadata.json"])
    m["room_type"] = ["kitchen"]  # an unusable room type falls back to the floorplan's room
    meta.write_text(json.dumps(m))
    p.write_bytes(ft._savn_folder()[f"FloorPlan1/{file}"])
    [scene] = import_savn(root)
    assert scene.room_type == "kitchen"


def test_savn_boxes_of_a_state_not_an_object(tmp_path):
    """Found (10,000-case run): a number in place of a state's boxes raised TypeError ("argument of type 'float'
    is not iterable") while looking up an object that only metadata.json lists."""
    from kgtool.scenes.import_savn import import_savn

    root = tmp_path / "savn"
    for rel, data in ft._savn_folder().items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(data)
    meta = json.loads((root / "FloorPlan1/metadata.json").read_text())
    meta["objects"].append({"objectId": "Apple|+01.00|+00.90|+00.00", "objectType": "Apple",
                            "center": [1.0, 0.9, 0.0], "size": [0.1, 0.1, 0.1]})
    (root / "FloorPlan1/metadata.json").write_text(json.dumps(meta))
    boxes = json.loads((root / "FloorPlan1/objects_bb.json").read_text())
    boxes["0.25|0.00|0|0"] = 1.5
    (root / "FloorPlan1/objects_bb.json").write_text(json.dumps(boxes))
    _one_line(lambda: import_savn(root), r"state '0\.25\|0\.00\|0\|0': expected \{object type or objectId")


@pytest.mark.parametrize("suffix, text", [
    (".json", '{"kitchen": {"floorplans": [1, 1e400]}}'),  # json reads 1e400 as inf
    (".toml", 'kitchen = {floorplans = [1, inf]}'),
    (".json", '{"kitchen": {"floorplans": [1, 2], "train": [-1e400]}}'),
])
def test_rooms_file_with_an_infinite_floorplan(tmp_path, suffix, text):
    """Found (10,000-case run): int(inf) raised OverflowError in the rooms reader."""
    from kgtool.vocab import load_rooms

    p = tmp_path / f"rooms{suffix}"
    p.write_text(text)
    _one_line(lambda: load_rooms(p), r"room 'kitchen' is malformed \(cannot convert float infinity")


def test_damaged_hdf5_feature_files(tmp_path):
    """Found: h5py's RuntimeError / KeyError on a damaged file; a group or strings where a dataset should be."""
    import h5py

    from kgtool.vision.savn_io import read_savn

    good = ft._hdf5_bytes()
    failures = 0
    for at in range(0, len(good), 97):  # every 97th byte flipped: a result or one line, never anything else
        p = tmp_path / f"f{at}.hdf5"
        p.write_bytes(good[:at] + bytes([good[at] ^ 0xFF]) + good[at + 1:])
        try:
            read_savn(p)
        except KgtoolError as exc:
            failures += 1
            assert "\n" not in str(exc) and str(exc).startswith(str(p))
    assert failures > 0
    p = tmp_path / "odd.hdf5"
    with h5py.File(p, "w") as h5:
        h5.create_group("0.00|0.00|0|0")
    _one_line(lambda: read_savn(p), r"'0\.00\|0\.00\|0\|0' is not a dataset")
    with h5py.File(p, "w") as h5:
        h5["0.00|0.00|0|0"] = np.array([b"ab", b"cd"])
    _one_line(lambda: read_savn(p), "is not numeric")


def test_damaged_checkpoints_are_one_line(tmp_path):
    """Found: struct.error from torch's zip reader on a damaged checkpoint."""
    from kgtool.train.checkpoints import load_checkpoint

    good = ft._checkpoint_bytes()
    kinds = set()
    for at in list(range(0, len(good), max(1, len(good) // 60))) + [len(good) - 30, len(good) - 10]:
        p = tmp_path / f"c{at}.pt"
        p.write_bytes(good[:at] + bytes([good[at] ^ 0x5A]) + good[at + 1:])
        try:
            load_checkpoint(p)
            kinds.add("loaded")
        except KgtoolError as exc:
            assert "\n" not in str(exc)
            kinds.add(str(exc).split(": ", 1)[1].split(" (")[0])
    assert "corrupt checkpoint" in kinds


def test_glove_zip_hash_thread_never_prints_a_traceback(tmp_path):
    """Found: the sha256 thread of a .zip GloVe file died with a traceback on stderr when the file went away."""
    from kgtool.embeddings.streams import Hasher as _Hasher

    seen = []
    old = threading.excepthook
    threading.excepthook = lambda args: seen.append(args)
    try:
        h = _Hasher()
        h.hash_file(tmp_path / "gone.zip")
        _one_line(h.close, "gone.zip: cannot read")
    finally:
        threading.excepthook = old
    assert seen == []
    p = tmp_path / "g.zip"
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("g.txt", ft.GLOVE)
    h = _Hasher()
    h.hash_file(p)
    import hashlib

    assert h.close() == hashlib.sha256(p.read_bytes()).hexdigest()


def test_messages_quoting_a_file_stay_one_line(tmp_path):
    """Found: a VG record key holding a newline made a two-line error; control characters reached the terminal."""
    from typer.testing import CliRunner

    from kgtool.cli import app
    from kgtool.graph.build import count_objects

    p = tmp_path / "objects.json"
    p.write_text(json.dumps([{"image_id": 1, "obj\nects\u001b[2J": []}]))
    msg = _one_line(lambda: count_objects(p), "has no 'objects' list")
    assert "obj\\nects\\x1b[2J" in msg and len(msg.splitlines()) == 1
    res = CliRunner().invoke(app, ["build-graph", "--relationships", str(p), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1 and "\x1b" not in res.output
