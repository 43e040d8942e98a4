"""build-graph core: normalisation, name mapping, alias files, the streaming reader, counting and outputs.

Every expected value below is worked out by hand from the tiny inputs written in the test.
"""

from __future__ import annotations

import csv
import gzip
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from kgtool.artifacts import ArtifactStore
from kgtool.errors import KgtoolError
from kgtool.graph import vg_reader
from kgtool.graph.aliases import load_aliases
from kgtool.graph.build import GraphConfig, build_graph
from kgtool.graph.compare import compare_adjacency, load_reference
from kgtool.graph.names import NameMapper, camel_split, load_overrides, normalise, singular_candidates
from kgtool.vocab import MJOLNIR_OBJECT_TYPES

TYPES = MJOLNIR_OBJECT_TYPES


def end(name=None, names=None, synsets=None, oid=1, v="v1.2"):
    e = {"h": 10, "w": 10, "x": 0, "y": 0}
    if name is not None:
        e["name"] = name
    if names is not None:
        e["names"] = names
    if v == "v1.0":
        e["id"] = oid
    else:
        e["object_id"] = oid
        if synsets is not None:
            e["synsets"] = synsets
    return e


def rel(s, p, o, v="v1.2", **kw):
    r = {"predicate": p, "subject": s, "object": o}
    r["id" if v == "v1.0" else "relationship_id"] = kw.get("rid", 1)
    return r


def write_json(path: Path, data, compress: str = "none") -> Path:
    raw = json.dumps(data).encode()
    if compress == "gzip":
        path.write_bytes(gzip.compress(raw))
    elif compress == "zip":
        with zipfile.ZipFile(path, "w") as zf:
            zf.writestr("relationships.json", raw)
    else:
        path.write_bytes(raw)
    return path


# ------------------------------------------------------------------ normalisation

def test_normalise_and_camel_split():
    assert normalise("  Arm   Chairs ") == "arm chairs"
    assert normalise("Night-Stand") == "night stand"
    assert normalise("men's_shirt") == "mens shirt"
    assert normalise('"walk"') == "walk"
    assert camel_split("CoffeeMachine") == "coffee machine"
    assert camel_split("CD") == "cd"
    assert camel_split("TVStand") == "tv stand"
    assert camel_split("ToiletPaperRoll") == "toilet paper roll"


def test_singular_candidates():
    assert singular_candidates("knives") == ["knif", "knife", "knive"]
    assert singular_candidates("shelves")[0] == "shelf"
    assert singular_candidates("boxes") == ["box", "boxe"]
    assert singular_candidates("tomatoes") == ["tomato", "tomatoe"]
    assert singular_candidates("arm chairs") == ["arm chair"]
    assert singular_candidates("cherries") == ["cherry"]
    assert singular_candidates("glass") == []  # -ss is not a plural
    assert singular_candidates("ottomen") == ["ottoman"]


# ------------------------------------------------------------------ the mapping rules

@pytest.fixture
def mapper():
    return NameMapper(TYPES)


@pytest.mark.parametrize("name, expected, rule", [
    ("armchair", "ArmChair", "exact"),
    ("cd", "CD", "exact"),
    ("coffee machine", "CoffeeMachine", "camelcase-split"),
    ("arm chair", "ArmChair", "camelcase-split"),
    ("glass bottle", "Glassbottle", "compound"),
    ("bath tub", "Bathtub", "compound"),
    ("knives", "Knife", "plural"),
    ("shelves", "Shelf", "plural"),
    ("tomatoes", "Tomato", "plural"),
    ("arm chairs", "ArmChair", "plural+camelcase-split"),
    ("curtain", "Curtains", "plural"),
    ("blind", "Blinds", "plural"),
    ("pot", "Pot", "exact"),
    ("potato", "Potato", "exact"),
    ("potatoes", "Potato", "plural"),
    ("pots", "Pot", "plural"),
    ("pen", "Pen", "exact"),
    ("pencils", "Pencil", "plural"),
    ("cup", "Cup", "exact"),
])
def test_direct_rules(mapper, name, expected, rule):
    m = mapper.map(name)
    assert (TYPES[m.index], m.rule) == (expected, rule)


@pytest.mark.parametrize("name", ["cupboard", "cupboards", "potted plant", "pen holder", "pot holder", "teapot",
                                  "pencil case", "table", "wall", "man", "lamp post", "cups holder"])
def test_substring_traps_do_not_match(mapper, name):
    assert mapper.map(name).index == -1


def test_alias_rule_uses_every_term_of_the_group(tmp_path):
    p = tmp_path / "object_alias.txt"
    p.write_text("vas,vases\ncouch,couches,sofa\n", encoding="utf-8")
    m = NameMapper(TYPES, load_aliases(p))
    hit = m.map("vas")  # the canonical term matches nothing; its group member "vases" is a plural of Vase
    assert (TYPES[hit.index], hit.rule, hit.detail) == ("Vase", "alias+plural", "via alias 'vases'")
    hit = m.map("couches")
    assert (TYPES[hit.index], hit.rule) == ("Sofa", "alias+exact")
    assert m.map("sofa").rule == "exact"  # a direct match wins over the alias


def test_synset_rule_only_when_the_name_fails(mapper):
    hit = mapper.map("couch", "sofa.n.01")
    assert (TYPES[hit.index], hit.rule, hit.detail) == ("Sofa", "synset+exact", "synset sofa.n.01")
    hit = mapper.map("bedside table", "night_stand.n.01")
    assert (TYPES[hit.index], hit.rule) == ("NightStand", "synset+camelcase-split")
    assert mapper.map("chair", "sofa.n.01").rule == "exact"
    assert mapper.map("table", "table.n.02").index == -1


def test_overrides_force_and_forbid(tmp_path):
    p = tmp_path / "ov.txt"
    p.write_text("# comment\nTableTop = table, coffee table  # force\nPot != pots\n* != cup\n", encoding="utf-8")
    ov = load_overrides(p, TYPES)
    m = NameMapper(TYPES, overrides=ov)
    assert (TYPES[m.map("table").index], m.map("table").rule) == ("TableTop", "override")
    assert (TYPES[m.map("tables").index], m.map("tables").rule) == ("TableTop", "plural+override")
    assert m.map("pots").index == -1 and m.map("pots").rule == "forbidden"
    assert TYPES[m.map("pot").index] == "Pot"  # only "pots" was forbidden
    assert m.map("cup").index == -1
    assert TYPES[m.map("cups").index] == "Cup"


@pytest.mark.parametrize("text, message", [
    ("Tabletop = table\n", "line 1: 'Tabletop' is not a vocabulary type"),
    ("\n\nTableTop table\n", "line 3: expected 'Type = name, ...'"),
    ("TableTop = \n", "line 1: no VG names"),
    ("* = table\n", "'*' is only allowed in a forbid rule"),
    ("TableTop = table\nDesk = table\n", "line 2: 'table' is forced onto both TableTop and Desk"),
])
def test_bad_overrides(tmp_path, text, message):
    p = tmp_path / "ov.txt"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(KgtoolError, match=message.replace("(", r"\(").replace(")", r"\)").replace("*", r"\*")):
        load_overrides(p, TYPES)


def test_head_nouns_and_fuzzy_are_opt_in():
    plain = NameMapper(TYPES)
    assert plain.map("coffee mug").index == -1 and plain.map("toastr").index == -1
    heads = NameMapper(TYPES, head_nouns=True)
    hit = heads.map("white coffee mug")
    assert (TYPES[hit.index], hit.rule, hit.detail) == ("Mug", "head-noun+exact", "trailing words 'mug'")
    assert TYPES[heads.map("hand towels").index] == "HandTowel"  # the whole name wins over the head "towels"
    fuzzy = NameMapper(TYPES, fuzzy=True)
    hit = fuzzy.map("toastr")
    assert (TYPES[hit.index], hit.rule) == ("Toaster", "fuzzy")
    assert TYPES[fuzzy.map("potatoe").index] == "Potato"
    assert fuzzy.map("pottery").index == -1  # not close enough to "pot" or "potato"
    assert fuzzy.map("pott").index == -1  # shorter than 5 letters: never fuzzy


# ------------------------------------------------------------------ alias files

def test_alias_file_vg_semantics(tmp_path):
    p = tmp_path / "relationship_alias.txt"
    p.write_text("near,next to,by\nby,by the\nON,On top of\n", encoding="utf-8")
    a = load_aliases(p)
    assert a.canonical["by the"] == "near"  # "by" was already aliased to "near": its target is inherited
    assert a.canonical["on top of"] == "on"
    assert a.canonical["next to"] == "near"
    assert set(a.members("by")) == {"near", "next to", "by", "by the"}


@pytest.mark.parametrize("content, message", [
    (b"television\n", "line 1 is not a comma-separated alias group"),
    (b"a,b\n\nc,,d\n", "line 3 is not a comma-separated alias group"),
    (b"a\tb\n", "line 1 is not a comma-separated alias group (found a tab)"),
    (b'{"a": ["b"]}\n', "line 1 is not a comma-separated alias group (found JSON)"),
    (b"caf\xe9,cafe\n", "not UTF-8 text"),
    (b"", "no alias groups"),
])
def test_bad_alias_files(tmp_path, content, message):
    p = tmp_path / "object_alias.txt"
    p.write_bytes(content)
    with pytest.raises(KgtoolError, match=message.replace("(", r"\(").replace(")", r"\)")) as exc:
        load_aliases(p)
    assert str(p) in str(exc.value)


# ------------------------------------------------------------------ the streaming reader

def _records(n=30):
    return [{"image_id": i, "relationships": [rel(end(f"cup{i}"), "on", end("plate"))] * (i % 4)} for i in range(1, n)]


@pytest.mark.parametrize("compress", ["none", "gzip", "zip"])
def test_reader_all_containers_and_tiny_chunks(tmp_path, monkeypatch, compress):
    data = _records()
    p = write_json(tmp_path / "relationships.json", data, compress)
    assert list(vg_reader.iter_records(p)) == data
    monkeypatch.setattr(vg_reader, "CHUNK", 7)  # record boundaries fall anywhere inside chunks
    assert list(vg_reader.iter_records(p)) == data


def test_reader_multibyte_utf8_split_across_chunks(tmp_path, monkeypatch):
    data = [{"image_id": 1, "relationships": [rel(end("caf\u00e9 \u6905\u5b50"), "\u00fcber", end("plate"))]}]
    p = tmp_path / "r.json"
    p.write_text(json.dumps(data, ensure_ascii=False, indent=1), encoding="utf-8")
    monkeypatch.setattr(vg_reader, "CHUNK", 3)
    assert list(vg_reader.iter_records(p)) == data


def test_reader_v10_objects_file(tmp_path):
    data = [{"id": 1, "objects": [{"names": ["clock"], "id": 3}]}]
    p = write_json(tmp_path / "objects.json", data)
    assert list(vg_reader.iter_records(p, "objects")) == data


@pytest.mark.parametrize("text, message", [
    ('[{"image_id": 1, "relationships": []}, {"image_id": 2, "relat',
     "truncated JSON: the file ends inside image record 2"),
    ('[{"image_id": 1, "relationships": []}', "truncated JSON: the file ends inside the top-level list after 1"),
    ('{"image_id": 1, "relationships": []}', "not Visual Genome's schema: the file is a JSON object"),
    ('[1, 2]', "not Visual Genome's schema: image record 1 is not a JSON object"),
    ('[{"image_id": 1, "objects": []}]', "image record 1 has no 'relationships' list"),
    ('[{"image_id": 1, "relationships": []},\n{"image_id": 2,\n "relationships": [}]',
     "invalid JSON in image record 2: Expecting value (line 3)"),
    ('[{"image_id": 1, "relationships": []}] x', "extra data after the top-level list"),
    ('', "empty file"),
    ('hello', "the file is not JSON"),
])
def test_reader_bad_files(tmp_path, text, message):
    p = tmp_path / "relationships.json"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(KgtoolError, match=message.replace("(", r"\(").replace(")", r"\)")) as exc:
        list(vg_reader.iter_records(p))
    assert str(exc.value).startswith(str(p))


def test_reader_non_utf8_byte_offset(tmp_path):
    p = tmp_path / "relationships.json"
    good = b'[{"image_id": 1, "relationships": [{"predicate": "on", "subject": {"name": "caf'
    p.write_bytes(good + b'\xe9"}, "object": {"name": "x"}}]}]')
    with pytest.raises(KgtoolError, match=f"invalid byte 0xe9 at byte offset {len(good)}"):
        list(vg_reader.iter_records(p))


def test_reader_missing_and_bad_containers(tmp_path):
    with pytest.raises(KgtoolError, match="file not found"):
        list(vg_reader.iter_records(tmp_path / "nope.json"))
    bad_gz = tmp_path / "r.json.gz"
    bad_gz.write_bytes(gzip.compress(b'[{"image_id": 1, "relationships": []}]')[:-12])
    with pytest.raises(KgtoolError, match="cannot decompress|truncated"):
        list(vg_reader.iter_records(bad_gz))
    zp = tmp_path / "two.zip"
    with zipfile.ZipFile(zp, "w") as zf:
        zf.writestr("a.json", "[]")
        zf.writestr("b.json", "[]")
    with pytest.raises(KgtoolError, match="several .json files"):
        list(vg_reader.iter_records(zp))


# ------------------------------------------------------------------ counting and outputs

VOCAB = ["Cup", "Plate", "TableTop", "ArmChair", "Sofa", "Pillow"]


@pytest.fixture
def corpus(tmp_path) -> dict:
    """Three images in three schema variants. Hand count (subject, canonical predicate, object):

    image 1 (v1.0: id, name): cup on plate, Cups ON plates, cup "on top of" plate  -> Cup-on-Plate 3
                              plate on table (table unmatched: object_unmatched 1)
    image 2 (v1.2: image_id, synsets): couch(sofa.n.01) near arm chair -> Sofa-near-ArmChair 1
                              pillow on couch(sofa.n.01) x2 -> Pillow-on-Sofa 2;
                              pillow "next to" pillow -> Pillow-near-Pillow 1
    image 3 (v1.4: names list): cup on plate -> Cup-on-Plate 4 in all; arm chairs "next to" sofa -> ArmChair-near-Sofa 1
                              man on sofa (subject unmatched), man holding umbrella (both unmatched)
    """
    v0 = [rel(end("cup", v="v1.0"), "on", end("plate", v="v1.0"), v="v1.0"),
          rel(end("Cups", v="v1.0"), "ON", end("plates", v="v1.0"), v="v1.0"),
          rel(end("cup", v="v1.0"), "on top of", end(" plate ", v="v1.0"), v="v1.0"),
          rel(end("plate", v="v1.0"), "on", end("table", v="v1.0"), v="v1.0")]
    v2 = [rel(end("couch", synsets=["sofa.n.01"]), "near", end("arm chair", synsets=["armchair.n.01"])),
          rel(end("pillow", synsets=["pillow.n.01"]), "on", end("couch", synsets=["sofa.n.01"])),
          rel(end("pillow", synsets=["pillow.n.01"]), "ON", end("couch", synsets=["sofa.n.01"])),
          rel(end("pillow"), "next to", end("pillow"))]
    v4 = [rel(end(names=["cup"]), "on", end(names=["plate", "dish"])),
          rel(end(names=["arm chairs"]), "next to", end("sofa")),
          rel(end(names=["man"]), "on", end("sofa")),
          rel(end("man"), "holding", end("umbrella"))]
    data = [{"id": 1, "relationships": v0}, {"image_id": 2, "relationships": v2}, {"image_id": 3, "relationships": v4}]
    rels = write_json(tmp_path / "relationships.json", data)
    pa = tmp_path / "relationship_alias.txt"
    pa.write_text("on,on top of\nnear,next to\n", encoding="utf-8")
    vocab = tmp_path / "vocab.txt"
    vocab.write_text("\n".join(VOCAB) + "\n", encoding="utf-8")
    empty = tmp_path / "empty_data_dir"
    empty.mkdir()
    return {"relationships": rels, "predicate_aliases": pa, "vocab": vocab, "data_dir": empty,
            "store": ArtifactStore(tmp_path / "outputs"), "tmp": tmp_path}


def cfg_for(corpus, **kw) -> GraphConfig:
    base = dict(relationships=corpus["relationships"], predicate_aliases=corpus["predicate_aliases"],
                vocab=corpus["vocab"], data_dir=corpus["data_dir"], threshold=1)
    base.update(kw)
    return GraphConfig(**base)


def idx(t):
    return VOCAB.index(t)


def test_exact_counts_and_files(corpus):
    r = build_graph(cfg_for(corpus, threshold=2), corpus["store"])
    w = np.load(r.artifact.file("adjacency_weighted.npy"))
    a = np.load(r.artifact.file("adjacency.npy"))
    expected = np.zeros((6, 6), dtype=np.int64)
    expected[idx("Cup"), idx("Plate")] = 4
    expected[idx("Sofa"), idx("ArmChair")] = 1
    expected[idx("Pillow"), idx("Sofa")] = 2
    expected[idx("Pillow"), idx("Pillow")] = 1
    expected[idx("ArmChair"), idx("Sofa")] = 1
    assert a.dtype == np.int64 and w.dtype == np.int64
    np.testing.assert_array_equal(w, expected)
    np.testing.assert_array_equal(a, (expected >= 2).astype(np.int64))
    assert int(a.sum()) == 2
    s = r.stats
    assert s["relationships"] == {"read": 12, "matched": 9, "skipped": {
        "subject_unmatched": 1, "object_unmatched": 1, "both_unmatched": 1, "predicate_filtered": 0}}
    assert s["images"] == 3 and s["edges"] == 2 and s["self_loops"] == 0
    assert s["unmatched_types"] == ["TableTop"]
    assert (r.artifact.path / "objects.txt").read_text().split() == VOCAB
    with open(r.artifact.file("edges.csv"), newline="") as fh:
        edges = list(csv.reader(fh))
    assert edges[0] == ["subject", "predicate", "object", "count"]
    assert edges[1:] == [["Cup", "on", "Plate", "4"], ["Pillow", "on", "Sofa", "2"], ["ArmChair", "near", "Sofa", "1"],
                         ["Sofa", "near", "ArmChair", "1"], ["Pillow", "near", "Pillow", "1"]]  # count, then node order
    with open(r.artifact.file("mapping.csv"), newline="") as fh:
        rows = {(row["type"], row["vg_name"], row["rule"]): int(row["occurrences"]) for row in csv.DictReader(fh)}
    assert rows == {("Cup", "cup", "exact"): 3, ("Cup", "cups", "plural"): 1, ("Plate", "plate", "exact"): 4,
                    ("Plate", "plates", "plural"): 1, ("ArmChair", "arm chair", "camelcase-split"): 1,
                    ("ArmChair", "arm chairs", "plural+camelcase-split"): 1, ("Sofa", "sofa", "exact"): 2,
                    ("Sofa", "couch", "synset+exact"): 3, ("Pillow", "pillow", "exact"): 4}
    with open(r.artifact.file("adjacency.csv"), newline="") as fh:
        table = list(csv.reader(fh))
    assert table[0][1:] == VOCAB and table[1][0] == "Cup" and table[1][1 + idx("Plate")] == "1"
    import networkx as nx

    g = nx.read_graphml(r.artifact.file("graph.graphml"))
    assert g.is_directed() and set(g.nodes) == set(VOCAB)
    assert sorted((u, v, d["weight"]) for u, v, d in g.edges(data=True)) == [("Cup", "Plate", 4), ("Pillow", "Sofa", 2)]
    assert r.artifact.file("adjacency.png").stat().st_size > 1000
    assert (r.artifact.path / "unmatched_types.txt").read_text().splitlines()[1:] == ["TableTop"]
    with open(r.artifact.file("unmatched_names.csv"), newline="") as fh:
        assert list(csv.reader(fh))[1:] == [["man", "2"], ["table", "1"], ["umbrella", "1"]]
    man = r.artifact.manifest
    assert man["params"]["threshold"] == 2 and "relationships" in man["inputs"]


def test_symmetric_and_no_self_loops(corpus):
    r = build_graph(cfg_for(corpus, symmetric=True, threshold=2), corpus["store"])
    w = np.load(r.artifact.file("adjacency_weighted.npy"))
    assert w[idx("Sofa"), idx("ArmChair")] == 2 == w[idx("ArmChair"), idx("Sofa")]  # 1 + 1
    assert w[idx("Cup"), idx("Plate")] == 4 == w[idx("Plate"), idx("Cup")]
    assert w[idx("Pillow"), idx("Pillow")] == 1  # the diagonal is not doubled
    a = np.load(r.artifact.file("adjacency.npy"))
    assert (a == a.T).all() and int(a.sum()) == 6  # Cup-Plate, Pillow-Sofa, Sofa-ArmChair, both directions
    import networkx as nx

    assert not nx.read_graphml(r.artifact.file("graph.graphml")).is_directed()
    r = build_graph(cfg_for(corpus, self_loops=False), corpus["store"])
    w = np.load(r.artifact.file("adjacency_weighted.npy"))
    assert np.trace(w) == 0 and r.stats["self_loops"] == 0 and r.stats["edges"] == 4
    r = build_graph(cfg_for(corpus), corpus["store"])
    assert r.stats["self_loops"] == 1 and r.stats["edges"] == 5


def test_predicate_filter_and_overrides(corpus):
    r = build_graph(cfg_for(corpus, predicates=("On top of",)), corpus["store"])  # canonicalised to "on"
    w = np.load(r.artifact.file("adjacency_weighted.npy"))
    assert int(w.sum()) == 6 and w[idx("Cup"), idx("Plate")] == 4 and w[idx("Pillow"), idx("Sofa")] == 2
    assert r.stats["relationships"]["skipped"]["predicate_filtered"] == 3
    assert r.artifact.manifest["params"]["predicates"] == ["on"]
    ov = corpus["tmp"] / "overrides.txt"
    ov.write_text("TableTop = table\nSofa != couch\n", encoding="utf-8")
    r = build_graph(cfg_for(corpus, mapping_overrides=ov), corpus["store"])
    w = np.load(r.artifact.file("adjacency_weighted.npy"))
    assert w[idx("Plate"), idx("TableTop")] == 1
    assert w[idx("Pillow"), idx("Sofa")] == 0 and w[idx("Sofa"), idx("ArmChair")] == 0
    assert r.stats["unmatched_types"] == []


def test_reuse_force_and_parameter_change(corpus):
    store = corpus["store"]
    first = build_graph(cfg_for(corpus), store)
    again = build_graph(cfg_for(corpus), store)
    assert not first.reused and again.reused and again.artifact.ref == first.artifact.ref == "graph/default/v1"
    assert again.stats["edges"] == first.stats["edges"]
    assert build_graph(cfg_for(corpus), store, force=True).artifact.version == 2
    assert build_graph(cfg_for(corpus, threshold=2), store).artifact.version == 3
    assert build_graph(cfg_for(corpus, name="other"), store).artifact.ref == "graph/other/v1"


def test_interrupt_leaves_no_version(corpus, monkeypatch):
    import kgtool.graph.build as b

    def half_written(workdir, *args, **kwargs):
        np.save(workdir / "adjacency.npy", np.zeros((2, 2)))
        raise KeyboardInterrupt

    monkeypatch.setattr(b, "write_outputs", half_written)
    with pytest.raises(KeyboardInterrupt):
        build_graph(cfg_for(corpus), corpus["store"])
    folder = corpus["store"].root / "graph" / "default"
    assert list(folder.iterdir()) == []

    def interrupted_read(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(b, "count_relationships", interrupted_read)
    with pytest.raises(KeyboardInterrupt):
        build_graph(cfg_for(corpus), corpus["store"])
    assert not any(p.name.startswith("v") for p in folder.iterdir())


def test_record_errors_name_the_record(tmp_path):
    def run(records):
        p = write_json(tmp_path / "relationships.json", records)
        with pytest.raises(KgtoolError) as exc:
            build_graph(GraphConfig(relationships=p, data_dir=tmp_path, threshold=1), ArtifactStore(tmp_path / "o"))
        return str(exc.value)

    ok = rel(end("cup"), "on", end("plate"))
    msg = run([{"image_id": 7, "relationships": [ok]},
               {"image_id": 9, "relationships": [ok, {"subject": end("cup"), "object": end("plate")}]}])
    assert msg.endswith("image record 2 (image id 9), relationship 2 is missing the required key 'predicate'")
    assert "relationships.json" in msg
    msg = run([{"image_id": 1, "relationships": [rel({"object_id": 3}, "on", end("plate"))]}])
    assert "'subject' has neither a 'name' nor a non-empty 'names' list" in msg
    msg = run([{"image_id": 1, "relationships": ["cup on plate"]}])
    assert "relationship 1 is not a JSON object" in msg
    msg = run([{"image_id": 1, "relationships": []}, {"image_id": 2, "relationships": []}])
    assert "empty corpus: 2 image records and no relationships" in msg
    msg = run([])
    assert "empty corpus: 0 image records" in msg
    assert not (tmp_path / "o" / "graph" / "default").exists() or not any(
        p.name.startswith("v") for p in (tmp_path / "o" / "graph" / "default").iterdir())


def test_threshold_and_vocab_errors(corpus, tmp_path):
    with pytest.raises(KgtoolError, match="--threshold must be an integer >= 1"):
        build_graph(cfg_for(corpus, threshold=0), corpus["store"])
    bad = tmp_path / "vocab.yaml"
    bad.write_text("- Cup\n", encoding="utf-8")
    with pytest.raises(KgtoolError, match="unknown vocabulary format '.yaml'"):
        build_graph(cfg_for(corpus, vocab=bad), corpus["store"])
    assert not (corpus["store"].root / "graph").exists()


def test_reference_comparison(corpus, tmp_path):
    ref = np.zeros((6, 6), dtype=np.int64)
    ref[idx("Cup"), idx("Plate")] = 1  # common
    ref[idx("Plate"), idx("Cup")] = 1  # only in the reference
    ref[idx("Sofa"), idx("Pillow")] = 1  # only in the reference
    path = tmp_path / "ref.npy"
    np.save(path, ref)
    r = build_graph(cfg_for(corpus, threshold=2, reference=path), corpus["store"])
    # built edges: Cup->Plate, Pillow->Sofa; reference: Cup->Plate, Plate->Cup, Sofa->Pillow
    c = r.reference
    assert (c["built_edges"], c["reference_edges"], c["common_edges"]) == (2, 3, 1)
    assert c["precision"] == 0.5 and c["recall"] == pytest.approx(1 / 3) and c["jaccard"] == 0.25
    assert [row["type"] for row in c["rows_differing_most"]] == ["Plate", "Sofa", "Pillow"]
    assert json.loads(r.artifact.file("reference.json").read_text())["common_edges"] == 1
    # the same reference as a labelled CSV, and as an unlabelled one
    lab = tmp_path / "ref.csv"
    with open(lab, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["", *VOCAB])
        for t, row in zip(VOCAB, ref):
            w.writerow([t, *row])
    np.testing.assert_array_equal(load_reference(lab, tuple(VOCAB)), ref)
    plain = tmp_path / "plain.csv"
    np.savetxt(plain, ref, fmt="%d", delimiter=",")
    np.testing.assert_array_equal(load_reference(plain, tuple(VOCAB)), ref)
    with pytest.raises(KgtoolError, match=r"reference adjacency is \(6, 6\), expected 5 x 5"):
        load_reference(path, tuple(VOCAB[:5]))
    with pytest.raises(KgtoolError, match="not the vocabulary's node order"):
        load_reference(lab, tuple(reversed(VOCAB)))
    assert compare_adjacency(ref, ref, tuple(VOCAB))["jaccard"] == 1.0


def test_zip_and_gzip_inputs_give_the_same_graph(corpus):
    data = json.loads(corpus["relationships"].read_text())
    store = corpus["store"]
    plain = build_graph(cfg_for(corpus), store)
    for compress, suffix in (("gzip", ".json.gz"), ("zip", ".json.zip")):
        p = write_json(corpus["tmp"] / f"relationships{suffix}", data, compress)
        r = build_graph(cfg_for(corpus, relationships=p), store)
        np.testing.assert_array_equal(np.load(r.artifact.file("adjacency_weighted.npy")),
                                      np.load(plain.artifact.file("adjacency_weighted.npy")))


def test_example_overrides_file_loads():
    from kgtool.graph.inputs import BUNDLED_DIR

    ov = load_overrides(BUNDLED_DIR / "ithor_overrides.txt", TYPES)
    m = NameMapper(TYPES, overrides=ov)
    assert TYPES[m.map("table").index] == "TableTop" and TYPES[m.map("refrigerators").index] == "Fridge"
    assert NameMapper(TYPES, overrides=ov, head_nouns=True).map("flower pot").index == -1


# ------------------------------------------------------------------ fast path == exact path

def _counts(path, fast, monkeypatch=None, forbid_exact=False):
    import kgtool.graph.counting as b

    if forbid_exact:
        def no_exact(*a, **k):
            raise AssertionError("the fast path fell back to the exact reader")

        monkeypatch.setattr(b, "iter_records", no_exact)
    c = b.count_relationships(Path(path), NameMapper(TYPES), b.PredicateCanon(load_aliases(None)), None, fast=fast)
    monkeypatch.undo() if forbid_exact else None
    return (c.triples, c.name_occurrences, c.synset_occurrences, c.skipped, c.images, c.relationships,
            {k: (m.index, m.rule) for k, m in c.synset_matches.items()})


def test_fast_path_equals_exact_path(corpus, monkeypatch):
    from kgtool.graph.inputs import DEMO_RELATIONSHIPS

    assert _counts(DEMO_RELATIONSHIPS, True, monkeypatch, forbid_exact=True) == _counts(DEMO_RELATIONSHIPS, False)
    # the corpus mixes "id" and "image_id" first keys: the fast path gives up and the result is the same
    assert _counts(corpus["relationships"], True) == _counts(corpus["relationships"], False)
    data = json.loads(corpus["relationships"].read_text())
    for r in data:
        r["image_id"] = r.pop("id", r.get("image_id"))
    same = corpus["tmp"] / "same.json"
    same.write_text(json.dumps([{"relationships": r["relationships"], "image_id": r["image_id"]} for r in data]))
    pretty = corpus["tmp"] / "pretty.json"
    pretty.write_text(json.dumps(json.loads(same.read_text()), indent=2))
    assert _counts(same, True, monkeypatch, forbid_exact=True) == _counts(corpus["relationships"], False)
    assert _counts(pretty, True, monkeypatch, forbid_exact=True) == _counts(corpus["relationships"], False)


@pytest.mark.parametrize("layout", ["other first key", "nested opening", "trailing comma", "int name"])
def test_fast_path_falls_back_to_the_exact_reader(tmp_path, layout):
    import kgtool.graph.counting as b

    r = rel(end("cup"), "on", end("plate"))
    if layout == "other first key":  # record 2 opens differently: the split merges 1 and 2, decoding fails
        text = json.dumps([{"relationships": [r]}, {"image_id": 2, "relationships": [r, r]}])
    elif layout == "nested opening":  # an inner object opening like an image record: a false split
        odd = rel({"relationships": 0, "name": "cup"}, "on", end("plate"))
        text = json.dumps([{"relationships": [odd]}, {"relationships": [r]}])
    elif layout == "trailing comma":
        text = json.dumps([{"relationships": [r]}])[:-1] + ",]"
    else:
        text = json.dumps([{"relationships": [r]}, {"relationships": [rel(end("cup"), "on", end(7))]}])
    p = tmp_path / "relationships.json"
    p.write_text(text)
    calls = []
    real = b.iter_records
    b_iter = lambda *a, **k: (calls.append(1), real(*a, **k))[1]  # noqa: E731
    mp = pytest.MonkeyPatch()
    mp.setattr(b, "iter_records", b_iter)
    try:
        if layout in ("trailing comma", "int name"):
            with pytest.raises(KgtoolError) as exc:
                b.count_relationships(p, NameMapper(TYPES), b.PredicateCanon(load_aliases(None)), None)
            assert calls and str(p) in str(exc.value)
            assert ("invalid JSON" in str(exc.value)) if layout == "trailing comma" else \
                ("'object.name' is not a string" in str(exc.value))
        else:
            c = b.count_relationships(p, NameMapper(TYPES), b.PredicateCanon(load_aliases(None)), None)
            assert calls, "expected the exact reader to take over"
            cup, plate = TYPES.index("Cup"), TYPES.index("Plate")
            assert c.triples == {(cup, 0, plate): 3 if layout == "other first key" else 2}
    finally:
        mp.undo()
