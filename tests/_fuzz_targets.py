"""The readers of users' files as fuzz targets, shared by tests/test_fuzz_readers.py (a bounded number of cases
in CI) and benchmarks/fuzz_readers.py (>= 10,000 cases per reader).

A target is a small valid input (one file, or a folder of files: ``seed``) and the calls a user's file goes
through (``call(path)``). A fuzz case takes the seed and replaces one of its files with a perturbation:
random byte edits of the valid bytes, structural edits of its JSON (a node replaced by another JSON value,
keys and strings drawn from the seed's own), whole-line edits of a text format, or arbitrary bytes. The
property: each call returns, or raises a one-line KgtoolError; never another exception, never a hang
(:data:`CASE_TIMEOUT_S`).
"""

from __future__ import annotations

import gzip
import io
import json
import signal
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
from hypothesis import strategies as st

from kgtool.errors import KgtoolError

CASE_TIMEOUT_S = 10
MAX_BYTES = 4096
INTERESTING = [b"\xef\xbb\xbf", b"\r\n", b"\r", b"\n", b"\x00", b"\xff", b"\xc3", b"\xe2\x80\xa8", b"NaN", b"-Infinity",
               b"1e999", b"-1", b"0", b"99999999999999999999", b"-0.0", b'"', b"{", b"}", b"[", b"]", b",", b":",
               b"#", b"=", b"!=", b"->", b" ", b"\t", b"null", b"true", b"|", b"FloorPlan", b"_physics", b"\\u0000",
               "é".encode(), "\u00a0".encode(), b"PK\x03\x04", b"\x1f\x8b"]


class Hang(Exception):
    """A reader took longer than CASE_TIMEOUT_S on one case."""


@dataclass
class Target:
    """One reader: the valid seed files (relative path -> bytes) and what is called on the written input."""

    name: str
    seed: dict[str, bytes]
    call: Callable[[Path], Any]  # receives the folder (folder targets) or the file (single-file targets)
    folder: bool = False
    wrap: Callable[[bytes, bool], bytes] | None = None  # (perturbed bytes, wrap?) -> file bytes (gz / zip)


# ----------------------------------------------------------------------------------------------- perturbations
def _apply_byte_edits(data: bytes, edits) -> bytes:
    buf = bytearray(data)
    for op, at, chunk in edits:
        i = at % (len(buf) + 1)
        if op == "insert":
            buf[i:i] = chunk
        elif op == "delete":
            del buf[i:i + max(1, len(chunk))]
        elif op == "replace":
            buf[i:i + len(chunk)] = chunk
        elif op == "truncate":
            del buf[i:]
        elif op == "duplicate":
            buf[i:i] = buf[i:i + 1 + len(chunk) * 8]
    return bytes(buf[:MAX_BYTES * 4])


_chunk = st.one_of(st.sampled_from(INTERESTING), st.binary(min_size=1, max_size=6))
byte_edits = st.lists(st.tuples(st.sampled_from(["insert", "delete", "replace", "truncate", "duplicate"]),
                                st.integers(0, 1 << 20), _chunk), min_size=1, max_size=5)


def _words(obj: Any, out: set[str]) -> None:
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.add(str(k))
            _words(v, out)
    elif isinstance(obj, list):
        for v in obj:
            _words(v, out)
    elif isinstance(obj, str):
        out.add(obj)


def json_values(words: list[str]):
    text = st.one_of(st.sampled_from(words), st.text(max_size=12)) if words else st.text(max_size=12)
    leaf = st.one_of(st.none(), st.booleans(), st.integers(-(1 << 70), 1 << 70), st.sampled_from([0, 1, -1, 2]),
                     st.floats(allow_nan=True, allow_infinity=True), text)
    return st.recursive(leaf, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                      st.dictionaries(text, inner, max_size=4)), max_leaves=12)


def _nodes(obj: Any, out: list) -> None:
    if isinstance(obj, dict):
        for k in list(obj):
            out.append((obj, k))
            _nodes(obj[k], out)
    elif isinstance(obj, list):
        for i in range(len(obj)):
            out.append((obj, i))
            _nodes(obj[i], out)


_DELETE = object()


def _json_edit(seed_obj: Any, edits) -> bytes:
    obj = json.loads(json.dumps(seed_obj))
    for at, value in edits:
        nodes: list = []
        _nodes(obj, nodes)
        if not nodes:
            obj = value if value is not _DELETE else None
            continue
        container, key = nodes[at % len(nodes)]
        if value is _DELETE:
            del container[key]
        else:
            container[key] = value
    return json.dumps(obj, allow_nan=True).encode("utf-8")


def _line_edit(seed: bytes, edits) -> bytes:
    lines = seed.split(b"\n")
    for at, op, chunk in edits:
        i = at % (len(lines) + 1)
        if op == "drop" and lines:
            del lines[min(i, len(lines) - 1)]
        elif op == "dup" and lines:
            lines.insert(i, lines[min(i, len(lines) - 1)])
        elif op == "insert":
            lines.insert(i, chunk)
        elif op == "split" and lines:
            j = min(i, len(lines) - 1)
            words = lines[j].split(b" ")
            lines[j] = b" ".join(words[: max(1, len(words) // 2)])
    return b"\n".join(lines)


def perturbation(seed: bytes, is_json: bool):
    """Bytes near a valid file (most cases) or anything at all."""
    options = [byte_edits.map(lambda e: _apply_byte_edits(seed, e)), st.binary(max_size=256)]
    if is_json:
        seed_obj = json.loads(seed.decode("utf-8"))
        words: set[str] = set()
        _words(seed_obj, words)
        value = st.one_of(st.just(_DELETE), json_values(sorted(words)))
        options.append(st.lists(st.tuples(st.integers(0, 1 << 20), value), min_size=1, max_size=3).map(
            lambda e: _json_edit(seed_obj, e)))
        options.append(options[-1])  # structural edits reach the readers' validation: weigh them twice
    else:
        lines = [ln for ln in seed.split(b"\n") if ln] or [b""]
        line = st.one_of(st.sampled_from(lines), st.binary(max_size=40),
                         st.lists(_chunk, max_size=6).map(b"".join))
        options.append(st.lists(st.tuples(st.integers(0, 1 << 20), st.sampled_from(["drop", "dup", "insert", "split"]),
                                          line), min_size=1, max_size=4).map(lambda e: _line_edit(seed, e)))
    return st.one_of(*options)


def case_strategy(target: Target):
    """(relative path, bytes, wrap?) of one fuzz case: which seed file is replaced, and by what."""
    files = sorted(target.seed)

    def for_file(rel: str):
        data = target.seed[rel]
        is_json = rel.endswith(".json") and not target.wrap
        return st.tuples(st.just(rel), perturbation(data, is_json), st.booleans())

    return st.one_of(*[for_file(rel) for rel in files])


def write_case(target: Target, root: Path, case) -> Path:
    """Write the seed with one file replaced; returns what ``target.call`` takes."""
    rel, data, wrap = case
    for name, content in target.seed.items():
        p = root / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(content if name != rel else (target.wrap(data, wrap) if target.wrap else data))
    return root if target.folder else root / next(iter(target.seed))


def _alarm(signum, frame):
    raise Hang(f"no answer within {CASE_TIMEOUT_S} s")


def check_case(target: Target, root: Path, case) -> str:
    """Run one case: 'ok' or 'error' (a one-line KgtoolError); anything else propagates (a finding)."""
    path = write_case(target, root, case)
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(CASE_TIMEOUT_S)
    try:
        target.call(path)
        return "ok"
    except KgtoolError as exc:
        msg = str(exc)
        if not msg or len(msg.splitlines()) != 1 or "\x1b" in msg:
            raise AssertionError(f"{target.name}: a KgtoolError that is not one line: {msg!r}") from None
        return "error"
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


# ----------------------------------------------------------------------------------------------- the seeds
def _j(obj: Any) -> bytes:
    return json.dumps(obj, indent=1).encode("utf-8")


def _rel(subject: str, predicate: str, obj: str, synset: str | None = None) -> dict:
    s = {"name": subject, "object_id": 1}
    if synset:
        s["synsets"] = [synset]
    return {"predicate": predicate, "subject": s, "object": {"names": [obj], "object_id": 2}, "relationship_id": 3}


VG_RELATIONSHIPS = [{"image_id": 1, "relationships": [_rel("mug", "on", "table", "mug.n.04"),
                                                       _rel("toaster", "ON TOP OF", "counter")]},
                    {"image_id": 2, "relationships": [_rel("cups", "next to", "sink")]}]
VG_OBJECTS = [{"image_id": 1, "objects": [{"names": ["mug"], "object_id": 1}, {"name": "table"}]}]
TYPES = ("Mug", "TableTop", "Toaster", "CounterTop", "Sink", "Cup")
GLOVE = b"toaster 0.5 -1.0 2.0\nmug 1.0 2.0 3.0\nsink -0.5 0.25 1.5\ncounter 1 1 1\n"


def _gz(data: bytes, wrap: bool) -> bytes:
    return gzip.compress(data) if wrap else data


def _zip(data: bytes, wrap: bool) -> bytes:
    if not wrap:
        return data
    bio = io.BytesIO()
    with zipfile.ZipFile(bio, "w") as z:
        z.writestr("glove.txt", data)
    return bio.getvalue()


def _npy(arr: np.ndarray) -> bytes:
    bio = io.BytesIO()
    np.save(bio, arr)
    return bio.getvalue()


def _checkpoint_bytes() -> bytes:
    import torch

    from kgtool.agents.registry import make_model
    from kgtool.train.checkpoints import FORMAT

    adj = np.eye(3, dtype=np.int64)
    inputs = {"types": ("Mug", "Sink", "Toaster"), "adjacency": adj, "adjacency_weighted": adj,
              "word_vectors": np.ones((3, 4), np.float32), "train_adjacency": False, "hidden_size": 8, "dropout": 0.0}
    torch.manual_seed(0)
    model = make_model("mjolnir-o", **inputs)
    bio = io.BytesIO()
    torch.save({"format": FORMAT, "model_name": "mjolnir-o", "model_state": model.state_dict(), "episodes": 5,
                "frames": 9, "config": {"model": "mjolnir-o"}, "model_inputs": inputs,
                "observation": {"types": list(inputs["types"]), "word_vectors": inputs["word_vectors"]},
                "validation": None, "optimizer_state": None}, bio)
    return bio.getvalue()


def _hdf5_bytes() -> bytes:
    import tempfile

    import h5py

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "f.hdf5"
        with h5py.File(p, "w") as h5:
            h5["0.00|0.00|0|0"] = np.arange(6, dtype=np.float32).reshape(2, 3)
            h5["0.25|0.00|90|0"] = np.ones((1, 2, 3), np.float32)
        return p.read_bytes()


def _savn_folder() -> dict[str, bytes]:
    keys = ["0.00|0.00|0|0", "0.00|0.00|90|0", "0.25|0.00|0|0"]
    graph = {"directed": True, "multigraph": False, "graph": {}, "nodes": [{"id": k} for k in keys],
             "links": [{"source": keys[0], "target": keys[1], "action": "RotateRight"},
                       {"source": keys[0], "target": keys[2], "action": "MoveAhead"}]}
    grid = [{"x": 0.0, "y": 0.9, "z": 0.0}, {"x": 0.25, "y": 0.9, "z": 0.0}]
    vis = {"Mug|+00.50|+00.90|+00.00": [keys[0], keys[2]]}
    boxes = {keys[0]: {"Mug|+00.50|+00.90|+00.00": [10, 20, 30, 40]}}
    meta = {"floorplan": 1, "room_type": "kitchen", "grid_size": 0.25, "floor_y": 0.0,
            "objects": [{"objectId": "Mug|+00.50|+00.90|+00.00", "objectType": "Mug", "center": [0.5, 0.9, 0.0],
                         "size": [0.1, 0.1, 0.1]}]}
    f = "FloorPlan1/"
    return {f + "graph.json": _j(graph), f + "grid.json": _j(grid), f + "visible_object_map.json": _j(vis),
            f + "objects_bb.json": _j(boxes), f + "metadata.json": _j(meta)}


def _alfred_folder() -> dict[str, bytes]:
    grid = np.array([[x * 0.25, z * 0.25] for x in range(-2, 3) for z in range(-2, 3)])
    op = {"Cabinet|+01.00|+00.50|+00.00": [0.5, 0.0, 90, 30], "Sink|+00.00|+00.90|+01.00|SinkBasin": [0, 0.5, 0, 30]}
    traj = {"scene": {"floor_plan": "FloorPlan1", "scene_num": 1, "init_action": {"x": 0, "y": 0.9, "z": 0},
                      "object_poses": [{"objectName": "Mug_1a2b", "position": {"x": 0.0, "y": 0.9, "z": 0.9},
                                        "rotation": {"x": 0, "y": 0, "z": 0}}]}}
    return {"layouts/FloorPlan1-layout.npy": _npy(grid),
            "layouts/FloorPlan1-objects.json": _j(["Cabinet", "Mug", "Sink"]),
            "layouts/FloorPlan1-openable.json": _j(op), "trajectories/FloorPlan1-traj_data.json": _j(traj)}


# ----------------------------------------------------------------------------------------------- the calls
def _vg_relationships(p: Path) -> None:
    from kgtool.graph import build as b
    from kgtool.graph.aliases import load_aliases
    from kgtool.graph.names import NameMapper
    from kgtool.graph.vg_reader import iter_records

    list(iter_records(p, "relationships"))
    for fast in (True, False):
        b.count_relationships(p, NameMapper(TYPES), b.PredicateCanon(load_aliases(None)), None, fast=fast)


def _vg_objects(p: Path) -> None:
    from kgtool.graph.counting import count_objects

    count_objects(p)


def _vg_alias(p: Path) -> None:
    from kgtool.graph import build as b
    from kgtool.graph.aliases import load_aliases
    from kgtool.graph.names import NameMapper

    table = load_aliases(p)
    m = NameMapper(TYPES, table)
    for name in ("mug", "cups", "tv", "on top of"):
        m.map(name)
        b.PredicateCanon(table)(name)


def _glove(p: Path) -> None:
    from kgtool.embeddings.reader import scan_glove

    r = scan_glove(p, {"toaster", "mug", "sink", "counter"})
    for t in r.hits:
        r.vector(t)


def _overrides(p: Path) -> None:
    from kgtool.graph.names import NameMapper, load_overrides

    m = NameMapper(TYPES, overrides=load_overrides(p, TYPES))
    for name in ("table", "mugs", "cup"):
        m.map(name)


def _c2p(p: Path) -> None:
    from kgtool.rewards.matrix import matrix_from_c2p, read_c2p_json
    from kgtool.vocab import MJOLNIR_OBJECT_TYPES

    read_c2p_json(p, "kitchen")
    matrix_from_c2p(p, "kitchen").prob_table(MJOLNIR_OBJECT_TYPES)


def _m_csv(p: Path) -> None:
    from kgtool.rewards.compare import load_reference

    load_reference(p, "kitchen")


def _graph_ref(p: Path) -> None:
    from kgtool.graph.compare import load_reference

    load_reference(p, ("A", "B", "C"))


def _checkpoint(p: Path) -> None:
    from kgtool.train.checkpoints import build_model_from_checkpoint, load_checkpoint

    build_model_from_checkpoint(load_checkpoint(p))


def _features(p: Path) -> None:
    from kgtool.vision.savn_io import read_savn

    read_savn(p)
    read_savn(p, ["0.00|0.00|0|0", "0.25|0.00|90|0"], (2, 3))


def _call(module: str, name: str, *args) -> Callable[[Path], Any]:
    def run(p: Path):
        import importlib

        return getattr(importlib.import_module(module), name)(p, *args)

    return run


def targets() -> dict[str, Target]:
    """Every reader of a user's file, by name."""
    rooms_toml = b'[kitchen]\nfloorplans = [1, 2, 3, 4, 5]\ntargets = ["Mug"]\nparents = ["Sink"]\nval = [3]\n'
    ts = [
        Target("vg-relationships", {"relationships.json": _j(VG_RELATIONSHIPS)}, _vg_relationships),
        Target("vg-objects", {"objects.json": _j(VG_OBJECTS)}, _vg_objects),
        Target("vg-alias", {"object_alias.txt": b"mug,mugs\ncup,cups,teacup\non,on top of,ON\n"}, _vg_alias),
        Target("glove-txt", {"glove.txt": GLOVE}, _glove),
        Target("glove-gz", {"glove.txt.gz": GLOVE}, _glove, wrap=_gz),
        Target("glove-zip", {"glove.zip": GLOVE}, _glove, wrap=_zip),
        Target("vocabulary-txt", {"vocab.txt": b"# types\nMug\nSink  # trailing\n\nToaster\n"},
               _call("kgtool.vocab", "load_vocabulary")),
        Target("vocabulary-json", {"vocab.json": _j(["Mug", "Sink", "Toaster"])},
               _call("kgtool.vocab", "load_vocabulary")),
        Target("rooms-json", {"rooms.json": _j({"kitchen": {"floorplans": [1, 2, 3, 4, 5], "train": [1, 2, 3],
                                                            "val": [3], "test": [4, 5], "targets": ["Mug"],
                                                            "parents": ["Sink"]}})},
               _call("kgtool.vocab", "load_rooms")),
        Target("rooms-toml", {"rooms.toml": rooms_toml}, _call("kgtool.vocab", "load_rooms")),
        Target("type-map", {"typemap.json": _j({"SideTable": "Desk", "Mug": None, "bedroom:SideTable": "NightStand"})},
               _call("kgtool.scenes.typemap", "load_type_map")),
        Target("size-table", {"sizes.json": _j({"Mug": [0.1, 0.12, 0.1], "Sink": [0.5, 0.3, 0.4]})},
               _call("kgtool.scenes.sizes", "load_size_table")),
        Target("mapping-overrides", {"overrides.txt": b"# c\nTableTop = table, coffee table  # force\nMug != mugs\n"
                                                      b"* != cup\n"}, _overrides),
        Target("embedding-aliases", {"aliases.txt": b"# c\nTableTop -> table top\nCounterTop -> counter\n"},
               _call("kgtool.embeddings.lookup", "load_aliases")),
        Target("c2p-json", {"c2p_prob.json": _j({"Kitchen": {"Mug": {"Sink": 0.5, "CounterTop": 0.5},
                                                             "Toaster": {"CounterTop": 1.0}}})}, _c2p),
        Target("m-reference-csv", {"ref.csv": b",Sink,CounterTop\nMug,0.5,0.5\nToaster,-,1\n"}, _m_csv),
        Target("graph-reference-csv", {"ref.csv": b",A,B,C\nA,0,1,0\nB,1,0,0\nC,0,0,1\n"}, _graph_ref),
        Target("graph-reference-npy", {"ref.npy": _npy(np.eye(3, dtype=np.int64))}, _graph_ref),
        Target("alfred", _alfred_folder(), _call("kgtool.scenes.import_alfred", "import_alfred"), folder=True),
        Target("thor-metadata", {"FloorPlan402-objects.json": _j([
            {"objectType": "Toilet", "objectId": "Toilet|+00.50|+00.00|+00.50",
             "position": {"x": 0.5, "y": 0.0, "z": 0.5}},
            {"objectType": "Floor", "objectId": "Floor|+00.00|+00.00|+00.00", "position": {"x": 0, "y": 0, "z": 0},
             "axisAlignedBoundingBox": {"center": {"x": 0, "y": -0.05, "z": 0}, "size": {"x": 3, "y": 0.1, "z": 3}}}])},
               _call("kgtool.scenes.import_thor", "import_thor_metadata")),
        Target("savn-scenes", _savn_folder(), _call("kgtool.scenes.import_savn", "import_savn"), folder=True),
        Target("savn-episodes", {"kitchen_test.json": _j([
            {"scene": "FloorPlan22_physics", "goal_object_type": "Box", "task_data": ["Box|-02.27|+00.00|-03.55"],
             "state": {"x": -2.25, "y": 0.9, "z": -0.75, "rotation": 225, "horizon": 0}}])},
               _call("kgtool.evaluate.savn_episodes", "read_savn_episodes")),
        Target("episodes-json", {"episodes.json": _j([{"id": "e1", "room": "kitchen", "floorplan": 1, "target": "Mug",
                                                       "start": "0.00|0.00|0|0", "optimal_length": 3,
                                                       "target_ids": ["Mug|1|2|3"]}])},
               _call("kgtool.evaluate.episodes", "read_episodes_file")),
        Target("savn-results",
               {"final_result.txt": b'"model_5000000_.dat"\n"test_val"\n{"success": 0.5, "spl": 0.25}\n'},
               _call("kgtool.evaluate.savn_format", "read_savn_results")),
        Target("checkpoint", {"checkpoint-ep000000005.pt": _checkpoint_bytes()}, _checkpoint),
        Target("features-hdf5", {"resnet18_featuremap.hdf5": _hdf5_bytes()}, _features),
    ]
    return {t.name: t for t in ts}
