"""build-graph on the real Visual Genome records and alias files in ../shared/data/vg (skipped when absent).

The expected counts were verified by hand against the raw JSON of images 1-5 (see the comments).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from conftest import shared_path
from kgtool.artifacts import ArtifactStore
from kgtool.graph.aliases import load_aliases
from kgtool.graph.build import GraphConfig, build_graph
from kgtool.graph.compare import load_reference
from kgtool.graph.names import NameMapper
from kgtool.graph.vg_reader import iter_records
from kgtool.vocab import MJOLNIR_OBJECT_TYPES

pytestmark = pytest.mark.shared


@pytest.fixture(autouse=True)
def _quick_figures(monkeypatch):
    """The 101 x 101 heatmap takes a second or two to draw; these tests do not look at it (test_graph.py does)."""
    import kgtool.figures

    monkeypatch.setattr(kgtool.figures, "heatmap", lambda m, r, c, path, **kw: Path(path).write_bytes(b"stub"))


def _edges(artifact) -> list[tuple[str, str, str, int]]:
    with open(artifact.file("edges.csv"), newline="") as fh:
        return [(r["subject"], r["predicate"], r["object"], int(r["count"])) for r in csv.DictReader(fh)]


def _build(tmp_path, version: str, **kw):
    cfg = GraphConfig(
        relationships=shared_path("vg", "samples", version, "relationships.json"),
        object_aliases=shared_path("vg", "alias", "object_alias.txt"),
        predicate_aliases=shared_path("vg", "alias", "predicate_alias.txt"),
        threshold=1, data_dir=tmp_path, **kw,
    )
    return build_graph(cfg, ArtifactStore(tmp_path / "outputs"))


def test_real_alias_files_parse():
    obj = load_aliases(shared_path("vg", "alias", "object_alias.txt"))
    pred = load_aliases(shared_path("vg", "alias", "predicate_alias.txt"))
    assert obj.canonical["televisions"] == "television"
    assert obj.canonical["knives"] == "knife"
    assert pred.canonical["next to"] == "near" and pred.canonical["inside of"] == "in"
    # "by" is an alias of "near" (line 3), so the later group "by,by the" resolves to "near" as VG's code does
    assert pred.canonical["by the"] == "near"
    assert obj.conflicts == 4  # canvass, sunglasses, as, stripes are re-aliased by later lines
    m = NameMapper(MJOLNIR_OBJECT_TYPES, obj)
    assert MJOLNIR_OBJECT_TYPES[m.map("vas").index] == "Vase"  # VG's own group "vas,vases"
    assert MJOLNIR_OBJECT_TYPES[m.map("ottomen").index] == "Ottoman"


def test_real_samples_v12_counts(tmp_path):
    r = _build(tmp_path, "v1.2")
    s = r.stats
    assert s["images"] == 5 and s["relationships"]["read"] == 158  # 41 + 23 + 50 + 16 + 28
    assert s["relationships"]["matched"] == 16
    # image 5: books ON shelf, books ON shelves x2; image 3: filing cabinet (synset cabinet.n.01) has drawer x2,
    # filing cabinet next to desk; image 4: pillow ON couch (synset sofa.n.01) x2, chair by table top, ...
    assert _edges(r.artifact) == [
        ("Book", "on", "Shelf", 3), ("Cabinet", "has", "Drawer", 2), ("Pillow", "on", "Sofa", 2),
        ("Cabinet", "near", "Desk", 1), ("Chair", "before", "Desk", 1), ("Chair", "near", "Desk", 1),
        ("Chair", "near", "TableTop", 1), ("Lamp", "behind", "Sofa", 1), ("Pen", "on", "Desk", 1),
        ("TableTop", "near", "Window", 1), ("TeddyBear", "against", "Pillow", 1), ("TeddyBear", "on", "Sofa", 1),
    ]
    with open(r.artifact.file("mapping.csv"), newline="") as fh:
        rows = {(m["type"], m["vg_name"]): (m["rule"], int(m["occurrences"])) for m in csv.DictReader(fh)}
    assert rows[("Sofa", "couch")] == ("synset+exact", 4)
    assert rows[("Cabinet", "filing cabinet")] == ("synset+exact", 3)
    assert rows[("Shelf", "shelves")] == ("plural", 4)
    assert rows[("TableTop", "table top")] == ("camelcase-split", 3)
    a = np.load(r.artifact.file("adjacency.npy"))
    assert int(a.sum()) == 11 and a.shape == (101, 101)


def test_real_samples_v10_counts_and_objects(tmp_path):
    r = _build(tmp_path, "v1.0", objects=shared_path("vg", "samples", "v1.0", "objects.json"))
    s = r.stats
    assert s["relationships"]["read"] == 156  # 36 + 23 + 52 + 17 + 28
    assert s["relationships"]["matched"] == 10  # v1.0 has no synsets: "couch" and "filing cabinet" stay unmatched
    assert ("Book", "on", "Book", 1) in _edges(r.artifact)  # image 5: books on books, a self-loop
    assert s["self_loops"] == 2  # Book-Book and Curtains-Curtains ("curtains have curtains", image 4)
    with open(r.artifact.file("mapping.csv"), newline="") as fh:
        rows = {(m["type"], m["vg_name"]): int(m["object_occurrences"]) for m in csv.DictReader(fh)}
    assert rows[("Window", "window")] == 8 and rows[("Desk", "desk")] == 6


def test_real_objects_and_images_stream():
    recs = list(iter_records(shared_path("vg", "samples", "v1.2", "objects.json"), "objects"))
    assert [r["image_id"] for r in recs] == [1, 2, 3, 4, 5]


def test_mjolnir_reference_adjacency():
    ref = load_reference(shared_path("mjolnir", "adjmat.npy"), MJOLNIR_OBJECT_TYPES)
    assert int(ref.sum()) == 614 and int(np.trace(ref)) == 54
    types = tuple(shared_path("mjolnir", "objects.txt").read_text().split())
    assert types == MJOLNIR_OBJECT_TYPES


def test_demo_against_mjolnir_reference(tmp_path):
    cfg = GraphConfig(reference=shared_path("mjolnir", "adjmat.npy"), data_dir=tmp_path)
    r = build_graph(cfg, ArtifactStore(tmp_path / "outputs"))
    c = r.reference
    assert c["reference_edges"] == 614 and c["built_edges"] == 363
    assert 0 < c["jaccard"] < 1 and c["common_edges"] == round(c["precision"] * 363)


@pytest.mark.parametrize("version", ["v1.0", "v1.2"])
def test_real_samples_take_the_fast_path(version, monkeypatch):
    import kgtool.graph.counting as b

    path = shared_path("vg", "samples", version, "relationships.json")
    mapper = NameMapper(MJOLNIR_OBJECT_TYPES, load_aliases(shared_path("vg", "alias", "object_alias.txt")))
    canon = b.PredicateCanon(load_aliases(shared_path("vg", "alias", "predicate_alias.txt")))
    exact = b.count_relationships(path, mapper, canon, None, fast=False)
    monkeypatch.setattr(b, "iter_records", lambda *a, **k: pytest.fail("fell back to the exact reader"))
    fast = b.count_relationships(path, mapper, canon, None)
    assert fast.triples == exact.triples and fast.name_occurrences == exact.name_occurrences
    assert fast.synset_occurrences == exact.synset_occurrences and fast.skipped == exact.skipped
