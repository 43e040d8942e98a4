import json

import pytest

from conftest import shared_path
from kgtool.errors import KgtoolError
from kgtool.vocab import (
    DEFAULT_ROOMS,
    DEFAULT_VOCABULARY,
    floorplan_id,
    floorplan_number,
    load_rooms,
    load_vocabulary,
    room_by_name,
    room_of_floorplan,
)


def test_default_vocabulary_is_mjolnir_order():
    assert len(DEFAULT_VOCABULARY) == 101
    assert DEFAULT_VOCABULARY.types[:3] == ("AlarmClock", "Apple", "ArmChair")
    assert DEFAULT_VOCABULARY.index("WineBottle") == 100
    assert DEFAULT_VOCABULARY.index("TableTop") == 84


def test_default_vocabulary_matches_mjolnir_release():
    objects = shared_path("mjolnir", "objects.txt").read_text().split()
    assert tuple(objects) == DEFAULT_VOCABULARY.types


def test_rooms_and_splits():
    kitchen = room_by_name("kitchen")
    assert kitchen.train == tuple(range(1, 21)) and kitchen.test == tuple(range(21, 31))
    assert kitchen.val == (17, 18, 19, 20)
    assert kitchen.split("rl-train") == tuple(range(1, 17))
    assert room_by_name("living-room").name == "living_room"
    assert room_of_floorplan("FloorPlan425").name == "bathroom"
    assert DEFAULT_ROOMS["bedroom"].parents == ("Shelf", "Dresser", "NightStand", "Drawer", "Desk", "Bed")
    for room in DEFAULT_ROOMS.values():
        for t in room.targets + room.parents:
            assert t in DEFAULT_VOCABULARY


def test_floorplan_id_is_thors_name_and_floorplan_numbers_inverse():
    assert floorplan_id(12) == "FloorPlan12"
    assert floorplan_id(301) == "FloorPlan301"
    assert [floorplan_number(floorplan_id(n)) for n in (1, 30, 201, 430)] == [1, 30, 201, 430]


def test_bad_room_and_floorplan():
    with pytest.raises(KgtoolError, match="unknown room type 'garage'"):
        room_by_name("garage")
    with pytest.raises(KgtoolError, match="not a floorplan id"):
        floorplan_number("Kitchen3")
    with pytest.raises(KgtoolError, match="no known room"):
        room_of_floorplan(99)


def test_user_vocabulary_files(tmp_path):
    txt = tmp_path / "v.txt"
    txt.write_text("# my types\nMug\n\nCup  # drinking\n")
    assert load_vocabulary(txt).types == ("Mug", "Cup")
    js = tmp_path / "v.json"
    js.write_text(json.dumps(["A", "B"]))
    assert load_vocabulary(js).types == ("A", "B")
    bad = tmp_path / "v.yaml"
    bad.write_text("- A")
    with pytest.raises(KgtoolError, match="unknown vocabulary format '.yaml'"):
        load_vocabulary(bad)
    dup = tmp_path / "d.txt"
    dup.write_text("A\nA\n")
    with pytest.raises(KgtoolError, match="listed twice"):
        load_vocabulary(dup)
    with pytest.raises(KgtoolError, match="not found"):
        load_vocabulary(tmp_path / "missing.txt")


def test_user_rooms_file(tmp_path):
    p = tmp_path / "rooms.json"
    p.write_text(json.dumps({"office": {"floorplans": list(range(1, 7)), "targets": ["Mug"], "parents": ["Desk"]}}))
    rooms = load_rooms(p)
    assert rooms["office"].train == (1, 2, 3, 4) and rooms["office"].test == (5, 6)
    assert rooms["office"].val == (4,)


def test_floorplan_lists_and_ranges():
    from kgtool.vocab import format_ranges, parse_floorplan_list

    assert parse_floorplan_list("3, 1-2,FloorPlan2,401") == (3, 1, 2, 401)
    assert parse_floorplan_list("900-901", known_only=False) == (900, 901)
    with pytest.raises(KgtoolError, match="--floorplans: range '5-2' runs backwards"):
        parse_floorplan_list("5-2")
    with pytest.raises(KgtoolError, match="no known room"):
        parse_floorplan_list("900")
    assert format_ranges([5, 1, 2, 3, 8, 9]) == "1-3, 5, 8-9"
    assert format_ranges([]) == "none"


def test_read_json_errors(tmp_path):
    from kgtool.jsonio import read_json

    p = tmp_path / "x.json"
    with pytest.raises(KgtoolError, match="x.json: type map not found"):
        read_json(p, "type map")
    p.write_text('{"a": 1,}')
    with pytest.raises(KgtoolError, match=r"x.json: invalid JSON: .* \(line 1\)"):
        read_json(p)
    p.write_bytes(b'{"a": "\xff"}')
    with pytest.raises(KgtoolError, match=r"not UTF-8 text \(byte 7\)"):
        read_json(p)
    p.write_text('[1, 2]')
    assert read_json(p) == [1, 2]


def test_load_json_leaves_the_error_to_its_caller(tmp_path):
    """kgtool's own files: Python's exceptions, which each caller turns into its message or its default."""
    from kgtool.jsonio import load_json

    p = tmp_path / "manifest.json"
    with pytest.raises(FileNotFoundError):
        load_json(p)
    p.write_text('{"a": 1,}', encoding="utf-8")
    with pytest.raises(json.JSONDecodeError):
        load_json(p)
    p.write_bytes(b'{"a": "\xff"}')
    with pytest.raises(UnicodeDecodeError):
        load_json(p)
    p.write_text('{"stage": "runs", "n": [1, 2.5, null]}', encoding="utf-8")
    assert load_json(p) == {"stage": "runs", "n": [1, 2.5, None]}
    assert load_json(str(p)) == load_json(p)


def test_rule_lines_trim_any_whitespace_unless_told():
    from kgtool.jsonio import rule_lines

    text = "  Mug\u00a0 # a cup\n\n# only a comment\n\tSink\r\n"
    assert list(rule_lines(text)) == [(1, "Mug"), (4, "Sink")]
    assert list(rule_lines(text, strip=" \t\r")) == [(1, "Mug\u00a0"), (4, "Sink")]


def test_vocabulary_txt_lines_are_trimmed_of_unicode_spaces(tmp_path):
    from kgtool.vocab import load_vocabulary

    path = tmp_path / "types.txt"
    path.write_text("Mug\u00a0\n\u2003Sink\n", encoding="utf-8")
    assert load_vocabulary(path).types == ("Mug", "Sink")


def test_a_comma_list_from_the_command_line():
    from kgtool.vocab import parse_name_list

    assert parse_name_list(" Mug, CD ,,Towel ") == ("Mug", "CD", "Towel")
    assert parse_name_list("") == () and parse_name_list(" , ") == ()
    assert parse_name_list(None) is None  # the option not given
