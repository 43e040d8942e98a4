"""export-glove on the real reference files in ../shared/data (skipped when absent)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import shared_path
from kgtool.artifacts import ArtifactStore
from kgtool.embeddings.config import ExportConfig
from kgtool.embeddings.export import export_embeddings, load_embeddings
from kgtool.vocab import DEFAULT_VOCABULARY

pytestmark = pytest.mark.shared


def parse_text_file(path: Path) -> dict[str, list[float]]:
    """An independent parse of a GloVe text file (its tokens have no ASCII spaces)."""
    out: dict[str, list[float]] = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        token, *values = line.split(" ")
        out.setdefault(token, [float(v) for v in values])
    return out


def test_mjolnir_vectors_reproduced_exactly(tmp_path: Path):
    txt = shared_path("mjolnir", "glove_thorv1_300.txt")
    h5 = shared_path("mjolnir", "glove_thorv1_300.hdf5")
    store = ArtifactStore(tmp_path / "outputs")
    r = export_embeddings(ExportConfig(glove=txt), store)
    assert r.artifact.ref == "embeddings/glove/v1" and r.dim == 300
    assert r.rule_counts == {"exact": 101}
    types, table = load_embeddings(r.artifact)
    assert types == list(DEFAULT_VOCABULARY.types) and table.shape == (101, 300) and table.dtype == np.float32
    ref = parse_text_file(txt)
    assert len(ref) == 106
    expected = np.array([ref[t] for t in types])
    np.testing.assert_array_equal(table, expected.astype(np.float32))
    m = r.artifact.manifest
    assert m["stats"]["lines_read"] == 106 and m["stats"]["malformed_lines"] == 0 and m["stats"]["duplicates"] == 0
    assert m["source"]["size"] == txt.stat().st_size
    import h5py

    with h5py.File(h5, "r") as theirs, h5py.File(r.artifact.path / "embeddings.hdf5", "r") as ours:
        assert sorted(ours.keys()) == sorted(types)
        for t in types:
            assert ours[t].shape == theirs[t].shape == (300,)
            assert ours[t].dtype == theirs[t].dtype == np.float64
            np.testing.assert_array_equal(ours[t][()], theirs[t][()])
            np.testing.assert_array_equal(ours[t][()], expected[types.index(t)])


def test_mjolnir_file_as_gz_and_zip(tmp_path: Path):
    import gzip
    import zipfile

    txt = shared_path("mjolnir", "glove_thorv1_300.txt")
    data = txt.read_bytes()
    gz = tmp_path / "v.txt.gz"
    gz.write_bytes(gzip.compress(data))
    zp = tmp_path / "v.zip"
    with zipfile.ZipFile(zp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("glove_thorv1_300.txt", data)
    store = ArtifactStore(tmp_path / "outputs")
    vocab = tmp_path / "vocab.txt"
    vocab.write_text("CoffeeMachine\nBathtubBasin\nWineBottle\n")  # the first, a middle and the last line
    ref = parse_text_file(txt)
    for p in (txt, gz, zp):
        r = export_embeddings(ExportConfig(glove=p, vocab=vocab, name=p.suffix[1:]), store)
        got = load_embeddings(r.artifact)[1]
        np.testing.assert_array_equal(got, np.float32([ref["CoffeeMachine"], ref["BathtubBasin"], ref["WineBottle"]]))
        assert r.stats["lines_read"] == 106


def test_real_glove_6b_lines(tmp_path: Path):
    head = shared_path("glove", "test_glove_6B_50d_head.txt")
    ref = parse_text_file(head)
    vocab = tmp_path / "vocab.txt"
    vocab.write_text("The\nSaid\nPeopleFirst\nö\nहु\n", encoding="utf-8")
    r = export_embeddings(ExportConfig(glove=head, vocab=vocab), ArtifactStore(tmp_path / "outputs"))
    assert r.dim == 50
    types, table = load_embeddings(r.artifact)
    m = r.artifact.manifest
    assert [m["rules"][t]["rule"] for t in types] == ["lower", "lower", "compound", "exact", "exact"]
    np.testing.assert_array_equal(table[0], np.float32(ref["the"]))
    np.testing.assert_array_equal(table[1], np.float32(ref["said"]))
    np.testing.assert_array_equal(table[2], ((np.array(ref["people"]) + np.array(ref["first"])) / 2).astype(np.float32))
    np.testing.assert_array_equal(table[3], np.float32(ref["ö"]))   # non-ASCII tokens compared as UTF-8 bytes
    np.testing.assert_array_equal(table[4], np.float32(ref["हु"]))
    assert m["stats"]["lines_read"] == 76


def test_offline_source_is_real_glove_6b(tmp_path: Path):
    """The packaged vectors equal the real glove.6B.50d lines for words the head file has unchanged."""
    head = shared_path("glove", "test_glove_6B_50d_head.txt")
    ref = parse_text_file(head)
    vocab = tmp_path / "vocab.txt"
    vocab.write_text("the\nand\nsaid\npercent\n", encoding="utf-8")
    r = export_embeddings(ExportConfig(vocab=vocab), ArtifactStore(tmp_path / "outputs"))
    types, table = load_embeddings(r.artifact)
    for i, t in enumerate(types):
        np.testing.assert_array_equal(table[i], np.float32(ref[t]))
