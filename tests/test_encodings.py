"""Every reader of a user's text file gives the same result with a UTF-8 byte-order mark and CRLF line ends,
and a UTF-16 file is one error line that says so."""

from __future__ import annotations

import functools
import gzip
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from kgtool.errors import KgtoolError

BOM = b"\xef\xbb\xbf"


def _variants(tmp_path: Path, name: str, text: str) -> list[Path]:
    """The file as written by a Unix editor, with a BOM, with CRLF, and with both (same folder layout)."""
    out = []
    for tag, prefix, eol in (("plain", b"", "\n"), ("bom", BOM, "\n"), ("crlf", b"", "\r\n"), ("both", BOM, "\r\n")):
        folder = tmp_path / tag
        folder.mkdir(parents=True, exist_ok=True)
        p = folder / name
        p.write_bytes(prefix + text.replace("\n", eol).encode("utf-8"))
        out.append(p)
    return out


def _same(tmp_path, name, text, read):
    results = [read(p) for p in _variants(tmp_path, name, text)]
    for r in results[1:]:
        assert r == results[0]
    return results[0]


def test_vocabulary_rooms_and_maps(tmp_path):
    from kgtool.scenes.sizes import load_size_table
    from kgtool.scenes.typemap import load_type_map
    from kgtool.vocab import load_rooms, load_vocabulary

    assert _same(tmp_path, "v.txt", "Mug  # a comment\n\nToaster\n", lambda p: load_vocabulary(p).types) == (
        "Mug", "Toaster")
    assert _same(tmp_path, "v.json", '["Mug",\n "Sink"]\n', lambda p: load_vocabulary(p).types) == ("Mug", "Sink")
    rooms = _same(tmp_path, "r.json", '{"kitchen": {"floorplans": [1, 2, 3],\n "targets": ["Mug"]}}\n', load_rooms)
    assert rooms["kitchen"].floorplans == (1, 2, 3) and rooms["kitchen"].targets == ("Mug",)
    rooms = _same(tmp_path, "r.toml", '[kitchen]\nfloorplans = [1, 2, 3]\nparents = ["Sink"]\n', load_rooms)
    assert rooms["kitchen"].parents == ("Sink",)
    assert _same(tmp_path, "t.json", '{"SideTable": "Desk",\n "Mug": null}\n', load_type_map)["SideTable"] == "Desk"
    assert _same(tmp_path, "s.json", '{"Mug": [0.1, 0.2, 0.3]}\n', load_size_table)["Mug"] == (0.1, 0.2, 0.3)


def test_graph_text_inputs(tmp_path):
    from kgtool.graph.aliases import load_aliases
    from kgtool.graph.compare import load_reference
    from kgtool.graph.names import load_overrides
    from kgtool.vocab import DEFAULT_VOCABULARY

    table = _same(tmp_path, "a.txt", "near,next to,by\nON,On top of\n", lambda p: load_aliases(p).canonical)
    assert table["near"] == "near" and table["next to"] == "near" and table["on top of"] == "on"
    types = DEFAULT_VOCABULARY.types
    ov = _same(tmp_path, "o.txt", "# c\nTableTop = table, coffee table\nPot != pots\n",
               lambda p: (load_overrides(p, types).force, load_overrides(p, types).forbid))
    assert ov[0]["table"] == "TableTop" and ov[0]["coffee table"] == "TableTop"
    ref = _same(tmp_path, "ref.csv", ",A,B\nA,0,1\nB,1,0\n", lambda p: load_reference(p, ("A", "B")).tolist())
    assert ref == [[0, 1], [1, 0]]


def test_embedding_and_reward_inputs(tmp_path):
    from kgtool.embeddings.lookup import load_aliases
    from kgtool.rewards.matrix import read_c2p_json, read_matrix_csv

    assert _same(tmp_path, "al.txt", "# c\nTableTop -> table top\n", load_aliases) == {"TableTop": ("table", "top")}
    c2p = _same(tmp_path, "c2p.json", '{"Kitchen": {"Mug": {"Sink": 0.5}}}\n', lambda p: read_c2p_json(p, "kitchen"))
    assert c2p == {"Mug": {"Sink": 0.5}}
    t, parents, values = _same(tmp_path, "m.csv", ",Sink,Stove\nMug,0.25,0.75\n",
                               lambda p: (lambda r: (r[0], r[1], r[2].tolist()))(read_matrix_csv(p)))
    assert (t, parents, values) == (["Mug"], ["Sink", "Stove"], [[0.25, 0.75]])


def test_episode_lists_and_results(tmp_path):
    from kgtool.evaluate.episodes import read_episodes_file
    from kgtool.evaluate.savn_episodes import read_savn_episodes
    from kgtool.evaluate.savn_format import read_savn_results

    savn = json.dumps([{"scene": "FloorPlan22_physics", "goal_object_type": "Box", "task_data": ["Box|1|2|3"],
                        "state": {"x": 0.25, "y": 0.9, "z": -1.5, "rotation": 90, "horizon": 0}}], indent=1)
    recs = _same(tmp_path, "kitchen_test.json", savn, read_savn_episodes)
    assert recs[0]["floorplan"] == 22 and recs[0]["start"] == "0.25|-1.50|90|0"
    eps = json.dumps([{"id": "e1", "room": "kitchen", "floorplan": 1, "target": "Mug", "start": "0.00|0.00|0|0",
                       "optimal_length": 3}], indent=1)
    assert _same(tmp_path, "episodes.json", eps, read_episodes_file)[0].optimal_length == 3
    res = _same(tmp_path, "r.txt", '"a.dat"\n"test"\n{"success": 1}\n', read_savn_results)
    assert res == [("a.dat", "test", {"success": 1})]


def test_importers(tmp_path):
    from _scene_fakes import make_alfred
    from kgtool.scenes.import_alfred import import_alfred
    from kgtool.scenes.import_thor import import_thor_metadata

    meta = json.dumps([{"objectType": "Toilet", "objectId": "Toilet|+00.50|+00.00|+00.50",
                        "position": {"x": 0.5, "y": 0.0, "z": 0.5}}], indent=1)
    scenes = _same(tmp_path, "FloorPlan402-objects.json", meta,
                   lambda p: [(s.floorplan, s.types, s.objects[0].center) for s in import_thor_metadata(p)])
    assert scenes == [(402, ["Toilet"], scenes[0][2])] and scenes[0][2][0] == 0.5
    root = make_alfred(tmp_path / "alfred")
    plain = [(s.floorplan, s.types) for s in import_alfred(root)]
    for f in sorted(root.rglob("*.json")):  # every JSON file of the import with a BOM and CRLF
        f.write_bytes(BOM + f.read_bytes().replace(b"\n", b"\r\n"))
    assert [(s.floorplan, s.types) for s in import_alfred(root)] == plain and plain


def _glove_text() -> str:
    return "toaster 0.5 -1.0 2.0\nmug 1.0 2.0 3.0\nsink -0.5 0.25 1.5\n"


@pytest.mark.parametrize("kind", ["txt", "gz", "zip"])
def test_glove_first_word_is_found_with_a_bom(tmp_path, kind):
    from kgtool.embeddings.reader import scan_glove

    got = []
    for prefix, eol in ((b"", "\n"), (BOM, "\n"), (BOM, "\r\n")):
        data = prefix + _glove_text().replace("\n", eol).encode()
        p = tmp_path / f"g{len(got)}.{kind}"
        if kind == "txt":
            p.write_bytes(data)
        elif kind == "gz":
            p.write_bytes(gzip.compress(data))
        else:
            with zipfile.ZipFile(p, "w") as z:
                z.writestr("glove.6B.3d.txt", data)
        r = scan_glove(p, {"toaster", "sink"})
        got.append((r.dim, r.malformed, r.vectors_read, r.vector("toaster").tolist(), r.vector("sink").tolist()))
    assert got[0] == (3, 0, 3, [0.5, -1.0, 2.0], [-0.5, 0.25, 1.5])
    assert got[1] == got[0] and got[2] == got[0]


def test_vg_reader_exact_and_fast_path(tmp_path):
    from kgtool.graph import build as b
    from kgtool.graph.aliases import load_aliases
    from kgtool.graph.names import NameMapper
    from kgtool.graph.vg_reader import iter_records

    rel = [{"image_id": 1, "relationships": [{"predicate": "on", "subject": {"name": "mug"},
                                              "object": {"name": "table"}}]},
           {"image_id": 2, "relationships": []}]
    text = json.dumps(rel, indent=1)
    ids = _same(tmp_path, "relationships.json", text, lambda p: [r["image_id"] for r in iter_records(p)])
    assert ids == [1, 2]
    types = ("Mug", "TableTop", "Sink")

    def images(p, fast):
        return b.count_relationships(p, NameMapper(types), b.PredicateCanon(load_aliases(None)), None,
                                     fast=fast).images

    for fast in (False, True):
        counts = _same(tmp_path / f"f{fast}", "relationships.json", text, functools.partial(images, fast=fast))
        assert counts == 2


@pytest.mark.parametrize("reader", ["vocab", "aliases", "c2p", "glove", "vg"])
def test_utf16_is_named(tmp_path, reader):
    from kgtool.embeddings.reader import scan_glove
    from kgtool.graph.aliases import load_aliases
    from kgtool.graph.vg_reader import iter_records
    from kgtool.rewards.matrix import read_c2p_json
    from kgtool.vocab import load_vocabulary

    p = tmp_path / {"vocab": "v.txt", "aliases": "a.txt", "c2p": "c.json", "glove": "g.txt", "vg": "r.json"}[reader]
    p.write_bytes("Mug 1.0 2.0\nSink 3.0 4.0\n".encode("utf-16"))
    call = {"vocab": load_vocabulary, "aliases": load_aliases, "c2p": lambda q: read_c2p_json(q, "kitchen"),
            "glove": lambda q: scan_glove(q, {"Mug"}), "vg": lambda q: list(iter_records(q))}[reader]
    with pytest.raises(KgtoolError) as exc:
        call(p)
    assert str(exc.value).startswith(f"{p}: ") and ("UTF-16" in str(exc.value) or "not UTF-8" in str(exc.value))
    assert "\n" not in str(exc.value)
    np.testing.assert_equal(p.read_bytes()[:2], b"\xff\xfe")


def test_cli_export_glove_with_a_bom_finds_the_first_word(tmp_path):
    """The reported case: a GloVe file saved with a BOM whose first word is a type's ("no vector for Toaster")."""
    from typer.testing import CliRunner

    from kgtool.cli import app

    glove = tmp_path / "g.txt"
    glove.write_bytes(BOM + b"toaster 1 2 3\r\napple 0.5 0.25 -1\r\n")
    vocab = tmp_path / "vocab.txt"
    vocab.write_bytes(BOM + b"Toaster\r\nApple\r\n")
    out = tmp_path / "o"
    r = CliRunner().invoke(app, ["export-glove", "--glove", str(glove), "--vocab", str(vocab), "--out", str(out)])
    assert r.exit_code == 0, r.output
    table = np.load(out / "embeddings" / "glove" / "v1" / "embeddings.npy")
    np.testing.assert_array_equal(table, np.float32([[1, 2, 3], [0.5, 0.25, -1]]))
    assert (out / "embeddings" / "glove" / "v1" / "vocab.txt").read_text() == "Toaster\nApple\n"
