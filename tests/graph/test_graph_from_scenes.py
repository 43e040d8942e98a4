"""build-graph --from-scenes: a graph from a scene set's layouts, counted by hand on three tiny kitchens."""

from __future__ import annotations

import json

import networkx as nx
import numpy as np
import pytest
from typer.testing import CliRunner

from kgtool.artifacts import ArtifactStore
from kgtool.cli import app
from kgtool.errors import KgtoolError
from kgtool.graph.config import GraphConfig
from kgtool.graph.from_scenes import count_related, related_types
from kgtool.scenes.store import write_scene_set
from kgtool.sim.scene import Scene, SceneObject

runner = CliRunner()
TYPES = ("Mug", "CounterTop", "Toaster", "Apple", "Fridge")
IDX = {t: i for i, t in enumerate(TYPES)}


def obj(kind: str, x: float, z: float, receptacle: str | None = None, y: float = 0.9) -> SceneObject:
    return SceneObject(f"{kind}|{x:+.2f}|{y:+.2f}|{z:+.2f}", kind, (x, y, z), (0.2, 0.2, 0.2), receptacle)


def kitchen(fp: int, objects) -> Scene:
    return Scene(fp, "kitchen", np.array([[0.0, 0.0], [0.25, 0.0]]), tuple(objects))


TOP = "CounterTop|+0.00|+0.90|+3.00"
SCENES = [
    # 1: Mug 0.5 m from the Toaster; Apple on the counter top 3 m away; a second Mug 0.8 m from the first
    kitchen(1, [obj("Mug", 0, 0), obj("Toaster", 0.5, 0), obj("CounterTop", 0, 3), obj("Apple", 2.0, 3, TOP),
                obj("Mug", 0, 0.8), obj("Fridge", 5, 5)]),
    # 2: Mug and Apple on one counter top 2 m apart (the top itself elsewhere); Toaster 1.2 m from the Mug
    kitchen(2, [obj("Mug", 0, 0, TOP), obj("Apple", 2, 0, TOP), obj("Toaster", -1.2, 0), obj("CounterTop", 0, 3)]),
    # 17 (a validation floorplan, still one of the 20 of the "train" split): Mug next to the Fridge
    kitchen(17, [obj("Mug", 0, 0), obj("Fridge", 0.3, 0)]),
]


def pairs(m: np.ndarray) -> set[tuple[str, str]]:
    return {(TYPES[i], TYPES[j]) for i, j in zip(*np.nonzero(m)) if i <= j}


def test_related_types_by_hand():
    assert pairs(related_types(SCENES[0], IDX, 1.0)) == {("Mug", "Toaster"), ("Mug", "Mug"), ("CounterTop", "Apple")}
    # on one receptacle (Mug, Apple); each on the counter top; the Toaster 1.2 m away is not near at 1 m
    assert pairs(related_types(SCENES[1], IDX, 1.0)) == {("Mug", "Apple"), ("Mug", "CounterTop"),
                                                         ("CounterTop", "Apple")}
    assert ("Mug", "Toaster") in pairs(related_types(SCENES[1], IDX, 1.25))
    m = related_types(SCENES[0], IDX, 1.0)
    assert np.array_equal(m, m.T)
    assert not related_types(kitchen(3, [obj("Mug", 0, 0)]), IDX, 1.0).any()  # one object: nothing


def test_counts_over_floorplans():
    counts = count_related(SCENES, TYPES, 1.0)
    assert counts[IDX["Mug"], IDX["Toaster"]] == 1 and counts[IDX["Toaster"], IDX["Mug"]] == 1
    assert counts[IDX["CounterTop"], IDX["Apple"]] == 2  # floorplans 1 and 2
    assert counts[IDX["Mug"], IDX["Fridge"]] == 1 and counts[IDX["Mug"], IDX["Mug"]] == 1
    assert counts.sum() == 2 * (1 + 2 + 1 + 1 + 1) + 1  # symmetric pairs twice, the self-loop once


@pytest.fixture
def store(tmp_path):
    st = ArtifactStore(tmp_path / "out")
    with st.begin("scenes", "tiny", params={"tiny": 1}) as w:
        write_scene_set(w, SCENES, precompute=False)
    vocab = tmp_path / "vocab.txt"
    vocab.write_text("\n".join(TYPES) + "\n")
    return st, vocab


def test_build_graph_from_scenes_through_the_cli(store):
    st, vocab = store
    res = runner.invoke(app, ["build-graph", "--out", str(st.root), "--from-scenes", "tiny", "--vocab", str(vocab),
                              "--threshold", "2", "--name", "fromscenes"])
    assert res.exit_code == 0, res.output
    assert "scenes scenes/tiny/v1: 3 floorplans (train), related within 1 m or on one receptacle" in res.output
    art = st.resolve("fromscenes", "graph")
    adj = np.load(art.path / "adjacency.npy")
    assert pairs(adj) == {("CounterTop", "Apple")} and adj.sum() == 2  # only this pair in 2 floorplans
    weighted = np.load(art.path / "adjacency_weighted.npy")
    assert np.array_equal(weighted, count_related(SCENES, TYPES, 1.0))
    assert (art.path / "objects.txt").read_text().split() == list(TYPES)
    g = nx.read_graphml(art.path / "graph.graphml")
    assert set(g.edges) == {("CounterTop", "Apple"), ("Apple", "CounterTop")}
    for f in ("adjacency.csv", "edges.csv", "stats.json", "adjacency.png"):
        assert (art.path / f).is_file(), f
    stats = json.loads((art.path / "stats.json").read_text())
    assert stats["edges"] == 2 and stats["source"] == "scenes" and stats["inputs"]["floorplans"] == 3
    assert [u["stage"] for u in art.manifest["upstream"]] == ["scenes"]
    again = runner.invoke(app, ["build-graph", "--out", str(st.root), "--from-scenes", "tiny", "--vocab", str(vocab),
                                "--threshold", "2", "--name", "fromscenes"])
    assert again.output.startswith("reusing graph/fromscenes/v1")
    # only the test split: no floorplan of it in this set
    bad = runner.invoke(app, ["build-graph", "--out", str(st.root), "--from-scenes", "tiny", "--vocab", str(vocab),
                              "--split", "test", "--name", "t"])
    assert bad.exit_code == 2
    assert bad.output.strip() == ("error: --from-scenes tiny: no floorplan of the 'test' split in scenes "
                                  "scenes/tiny/v1")
    assert not (st.root / "graph" / "t").exists() or not list((st.root / "graph" / "t").glob("v*"))


@pytest.mark.parametrize("kw, message", [
    (dict(from_scenes="x", radius=0.0), "--radius must be a positive number of metres (got 0.0)"),
    (dict(from_scenes="x", scene_split="dev"), "--split must be one of train, rl-train, val, test, all (got 'dev')"),
    (dict(from_scenes="x", symmetric=True), "--from-scenes counts a scene set's layouts; --symmetric (options of "
                                            "another graph source) cannot be given with it"),
    (dict(radius=2.0), "--split and --radius need --from-scenes (the scene set whose layouts are counted)"),
])
def test_bad_options_are_one_line(kw, message):
    with pytest.raises(KgtoolError) as exc:
        GraphConfig(**kw)
    assert str(exc.value) == message


def test_an_unknown_scene_set_is_one_line(store):
    st, vocab = store
    res = runner.invoke(app, ["build-graph", "--out", str(st.root), "--from-scenes", "nosuch", "--name", "n"])
    assert res.exit_code == 2 and res.output.startswith("error: ") and len(res.output.strip().splitlines()) == 1
