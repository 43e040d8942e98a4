"""--reference: comparison against c2p_prob.json-layout files, CSVs and the paper's tables."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import shared_path
from kgtool.errors import KgtoolError
from kgtool.rewards.compare import (
    PAPER_M,
    compare_matrix,
    comparison_markdown,
    load_reference,
    paper_reference,
    write_comparison,
)
from kgtool.rewards.matrix import PartialRewardMatrix, matrix_from_c2p, read_c2p_json
from kgtool.vocab import DEFAULT_ROOMS

M = PartialRewardMatrix("kitchen", ("Mug", "Apple", "Bread"), ("Sink", "CounterTop", "Fridge"),
                        np.array([[0.5, 0.5, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_c2p_reference_hand_computed(tmp_path: Path):
    ref_file = write(tmp_path, "c2p.json", json.dumps({"Kitchen": {
        "Mug": {"Sink": 0.2, "CounterTop": 0.1, "Microwave": 0.2},
        "Apple": {"Fridge": 0.25, "Sink": 0.25},
        "Egg": {"Fridge": 1},
    }}))
    c = compare_matrix(M, load_reference(ref_file, "kitchen"))
    mug, apple, bread = c.rows
    assert mug.l1 == pytest.approx(1 / 3)
    assert mug.argmax == ["Sink", "CounterTop"] and mug.argmax_reference == ["Sink"] and mug.agree is True
    assert mug.reference_sum == pytest.approx(0.5) and mug.reference_outside == pytest.approx(0.4)
    assert apple.l1 == pytest.approx(1.0) and apple.argmax_reference == ["Sink", "Fridge"] and apple.agree
    assert not bread.in_reference and bread.l1 is None
    assert c.mean_l1 == pytest.approx(2 / 3)
    assert c.agreements == (2, 2)
    assert c.missing_in_reference == ["Bread"] and c.ignored_reference_targets == ["Egg"]
    assert c.diff[0] == pytest.approx([0.5 - 2 / 3, 0.5 - 1 / 3, 0.0])
    write_comparison(c, tmp_path)
    data = json.loads((tmp_path / "reference.json").read_text())
    assert data["mean_l1"] == pytest.approx(2 / 3) and data["argmax_agree"] == 2
    md = (tmp_path / "reference.md").read_text()
    assert "| Mug | 0.333 | Sink, CounterTop | Sink | yes | 0.50 | 40% |" in md
    assert "| Bread | n/a | - | not in reference |" in md


def test_csv_reference(tmp_path: Path):
    ref_file = write(tmp_path, "ref.csv", "target,Sink,CounterTop\nMug,0.1,0.9\nApple,-,1\n")
    c = compare_matrix(M, load_reference(ref_file, "kitchen"))
    assert c.rows[0].l1 == pytest.approx(0.8) and c.rows[0].agree is True
    assert c.rows[1].l1 == pytest.approx(2.0) and c.rows[1].agree is False
    assert c.agreements == (1, 2)


def test_room_keys_match_loosely(tmp_path: Path):
    f = write(tmp_path, "c.json", json.dumps({"Living_Room": {"Laptop": {"Sofa": 1.0}}}))
    assert read_c2p_json(f, "living_room") == {"Laptop": {"Sofa": 1.0}}
    assert read_c2p_json(f, "living-room") == {"Laptop": {"Sofa": 1.0}}


@pytest.mark.parametrize("name, text, match", [
    ("bad.json", '{"Kitchen": {"Mug": {"Sink": 0.5,}}}', r"invalid JSON: .* \(line 1\)"),
    ("list.json", "[1, 2]", "expected the c2p_prob layout"),
    ("room.json", '{"Bedroom": {"Pillow": {"Bed": 1}}}', "no room 'Kitchen'"),
    ("val.json", '{"Kitchen": {"Mug": {"Sink": "high"}}}', "Kitchen/Mug/Sink = 'high' is not a probability"),
    ("neg.json", '{"Kitchen": {"Mug": {"Sink": -0.1}}}', "is not a probability"),
    ("row.json", '{"Kitchen": {"Mug": [0.5, 0.5]}}', "Kitchen/Mug is not a mapping"),
    ("none.json", '{"Kitchen": {"Egg": {"Fridge": 1}}}', "none of the kitchen targets"),
    ("num.csv", "target,Sink\nMug,0.5\nApple,lots\n", r"'lots' is not a number \(line 3, column 2\)"),
    ("ragged.csv", "target,Sink,Fridge\nMug,0.5\n", r"2 fields, expected 3 \(line 2\)"),
    ("empty.csv", "target,Sink\n", "at least one target row"),
    ("ref.txt", "Mug 0.5", "unknown reference format '.txt'"),
])
def test_malformed_reference(tmp_path: Path, name, text, match):
    f = write(tmp_path, name, text)
    with pytest.raises(KgtoolError, match=match):
        compare_matrix(M, load_reference(f, "kitchen"))


def test_missing_reference_file(tmp_path: Path):
    with pytest.raises(KgtoolError, match="reference file not found"):
        load_reference(tmp_path / "nope.json", "kitchen")


def test_paper_tables_match_the_room_definitions():
    for room, (parents, table) in PAPER_M.items():
        assert parents == DEFAULT_ROOMS[room].parents
        assert tuple(table) == DEFAULT_ROOMS[room].targets
        for target, row in table.items():
            assert len(row) == len(parents)
            assert sum(v or 0 for v in row) == pytest.approx(1.0, abs=0.021), (room, target)
    ref = paper_reference("living_room")
    assert ref.rows["Painting"] == {"Drawer": 0.86, "Shelf": 0.14}
    with pytest.raises(KgtoolError, match="no partial reward matrix for room 'garage'"):
        paper_reference("garage")


@pytest.mark.shared
def test_mjolnir_c2p_v1_against_the_paper():
    """MJOLNIR's own c2p_prob_v1.json (rows sum to ~0.5), rescaled over the paper's parents, is the paper's M."""
    path = shared_path("mjolnir", "c2p_prob_v1.json")
    raw = read_c2p_json(path, "kitchen")
    assert sum(raw["Toaster"].values()) == pytest.approx(0.49)
    for room in PAPER_M:
        m = matrix_from_c2p(path, room)
        assert np.allclose(m.values.sum(axis=1), 1.0)
        c = compare_matrix(m, paper_reference(room))
        assert c.agreements[0] == c.agreements[1] == len(m.targets), room
        assert max(r.l1 for r in c.rows) < 0.06, room
    c = compare_matrix(matrix_from_c2p(path, "living_room"), paper_reference("living_room"))
    # v1 also lists Television as a parent in living rooms, which the paper's table leaves out
    painting = next(r for r in c.rows if r.target == "Painting")
    assert painting.l1 == pytest.approx(0.0, abs=0.03)
    assert "Television" in read_c2p_json(path, "living_room")["Painting"]
    assert "Painting" in comparison_markdown(c)
