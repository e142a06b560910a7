"""Database schema and validation (no model needed): the shipped databases, and every bad
input ending in one UserError line that names the file (and line/field)."""
from __future__ import annotations

import copy
import json
import math
import re

import pytest

from common.envelope import GRIPPER_CLOSED, GRIPPER_OPEN
from common.errors import UserError
from rag.schema import (
    ALIAS_STYLES,
    GRIPPER_PATH,
    IMPEDANCE_PATH,
    load_gripper,
    load_impedance,
    most_compliant,
    parse_impedance,
)

SCENE_TASKS = {
    # id: (active arm -> (K, D)): the paper's values, and our first assumptions for the rest
    "follow_surface": {"right": (3.0, 2.0)},
    "apply_pressure": {"right": (5.0, 3.0)},
    "dual_placement": {"right": (2.0, 1.0), "left": (6.0, 1.5)},
    "tool_interaction": {"right": (2.0, 1.5)},
    "grasp_lift": {"right": (4.0, 1.5)},
    "wipe_table": {"right": (3.5, 2.0)},
    "lift_paper_cup": {"left": (2.5, 1.2)},
    "pick_tomato": {"right": (2.5, 1.0)},
    "lift_plush_toy": {"left": (3.0, 1.5)},
}
PAPER_TABLE_TASKS = {"follow_surface", "apply_pressure", "dual_placement", "tool_interaction", "grasp_lift"}
SCENE_GRIPPERS = {"closed_empty", "massage_ball", "egg_and_sauce_bottle", "fork", "wooden_block",
                  "sponge", "paper_cup", "tomato", "plush_toy"}


def _raw(path):
    return json.loads(path.read_text())


def _write(tmp_path, data, name="impedance.json"):
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else json.dumps(data, indent=2))
    return p


def _one_line_error(excinfo) -> str:
    msg = str(excinfo.value)
    assert "\n" not in msg
    return msg


# ------------------------------------------------------------------ the shipped databases


def test_impedance_database_holds_the_nine_scene_tasks_with_their_sweeps_values():
    """A paper entry that kept its values holds the paper's; every other entry holds the
    winner its simulated sweep recorded (app.py calibrate --write-database)."""
    db = load_impedance()
    assert set(db.ids()) == set(SCENE_TASKS)
    for task_id, arms in SCENE_TASKS.items():
        entry = db.get(task_id)
        assert set(entry.arms) == set(arms), task_id
        if entry.provenance["source"] == "paper table":
            for arm, (k, d) in arms.items():
                assert entry.arms[arm].K == (k, k, k) and entry.arms[arm].D == (d, d, d), task_id
        else:
            winner = entry.provenance["simulated_sweep"]["scores"][0]["gains"]
            for arm in arms:
                assert list(entry.arms[arm].K) == winner[arm]["K"] and list(entry.arms[arm].D) == winner[arm]["D"]


def test_every_impedance_entry_is_from_the_paper_or_a_simulated_sweep_over_five_seeds():
    db = load_impedance()
    for entry in db.entries:
        prov = entry.provenance
        assert prov["source"] in ("paper table", "simulated sweep"), entry.id
        assert len(prov["simulated_sweep"]["seeds"]) >= 5, entry.id
        if prov["source"] == "simulated sweep" and entry.id in PAPER_TABLE_TASKS:
            assert prov["paper_values"], entry.id  # a replaced paper row keeps the paper's numbers


def test_gripper_database_covers_scene_objects_and_all_material_classes():
    db = load_gripper()
    assert SCENE_GRIPPERS <= set(db.ids())
    materials = {m for e in db.entries for m in e.material.values()}
    assert {"rigid", "soft", "deformable", "fragile"} <= materials
    for e in db.entries:
        for angle in e.angle.values():
            assert GRIPPER_OPEN <= angle <= GRIPPER_CLOSED
        assert e.provenance["source"].strip()
    both = db.get("egg_and_sauce_bottle")
    assert set(both.angle) == {"right", "left"}
    assert both.material == {"right": "fragile", "left": "rigid"}
    assert db.get("closed_empty").angle == {"right": GRIPPER_CLOSED}


def test_every_task_arm_has_a_gripper_angle_in_its_scene_gripper_entry():
    pairs = {"follow_surface": "closed_empty", "apply_pressure": "massage_ball",
             "dual_placement": "egg_and_sauce_bottle", "tool_interaction": "fork", "grasp_lift": "wooden_block",
             "wipe_table": "sponge", "lift_paper_cup": "paper_cup", "pick_tomato": "tomato",
             "lift_plush_toy": "plush_toy"}
    imp, grip = load_impedance(), load_gripper()
    for task_id, gripper_id in pairs.items():
        assert set(imp.get(task_id).arms) == set(grip.get(gripper_id).angle), task_id


def test_fallback_is_the_lowest_stiffness_validated_pair_with_the_better_damping():
    # On the shipped entries with the gains of SCENE_TASKS (the sweeps change the numbers).
    data = json.loads(IMPEDANCE_PATH.read_text())
    for entry in data["entries"]:
        entry["arms"] = {arm: {"K": [k] * 3, "D": [d] * 3} for arm, (k, d) in SCENE_TASKS[entry["id"]].items()}
    fb = most_compliant(parse_impedance(data, path=IMPEDANCE_PATH, sha256=""))
    # K=2 occurs twice (dual_placement/right D=1.0, tool_interaction/right D=1.5): better damped wins.
    assert fb.gains.K == (2.0, 2.0, 2.0)
    assert fb.gains.D == (1.5, 1.5, 1.5)
    assert fb.origin == "tool_interaction/right"


def test_text_fingerprint_ignores_numbers_but_not_descriptions(tmp_path):
    data = _raw(GRIPPER_PATH)
    base = load_gripper().text_fingerprint()
    data["entries"][0]["angle"]["right"] = 0.40
    assert load_gripper(_write(tmp_path, data, "g.json")).text_fingerprint() == base
    data["entries"][0]["description"] += " More words."
    assert load_gripper(_write(tmp_path, data, "g.json")).text_fingerprint() != base


# ------------------------------------------------------------------ bad input


def test_malformed_json_error_names_the_file_and_line(tmp_path):
    text = IMPEDANCE_PATH.read_text()
    lines = text.splitlines()
    # Drop the comma after the first entry's id: line numbers are 1-based.
    n = next(i for i, line in enumerate(lines) if '"id": "follow_surface",' in line)
    lines[n] = lines[n].replace('"follow_surface",', '"follow_surface"')
    path = _write(tmp_path, "\n".join(lines))
    with pytest.raises(UserError) as e:
        load_impedance(path)
    msg = _one_line_error(e)
    assert msg.startswith(f"{path}:{n + 2}:")  # the parser notices at the next line
    assert "malformed JSON" in msg


def test_missing_field_is_named_with_the_entry(tmp_path):
    data = _raw(IMPEDANCE_PATH)
    del data["entries"][2]["description"]
    with pytest.raises(UserError) as e:
        load_impedance(_write(tmp_path, data))
    msg = _one_line_error(e)
    assert "entries[2] (dual_placement)" in msg and "'description'" in msg


def test_missing_gain_vector_is_named(tmp_path):
    data = _raw(IMPEDANCE_PATH)
    del data["entries"][0]["arms"]["right"]["D"]
    with pytest.raises(UserError, match=r"arms\.right: missing field 'D'"):
        load_impedance(_write(tmp_path, data))


def test_duplicate_id_is_refused(tmp_path):
    data = _raw(IMPEDANCE_PATH)
    data["entries"].append(copy.deepcopy(data["entries"][0]))
    with pytest.raises(UserError) as e:
        load_impedance(_write(tmp_path, data))
    assert "duplicate id 'follow_surface'" in _one_line_error(e)


@pytest.mark.parametrize("bad", [float("nan"), -1.0, 0.0, 1e6, float("inf")])
def test_non_finite_negative_zero_or_huge_gain_is_refused(tmp_path, bad):
    data = _raw(IMPEDANCE_PATH)
    data["entries"][1]["arms"]["right"]["K"][2] = bad
    path = _write(tmp_path, json.dumps(data))  # json.dumps writes NaN/Infinity, which json.loads reads
    with pytest.raises(UserError) as e:
        load_impedance(path)
    msg = _one_line_error(e)
    assert str(path) in msg and "apply_pressure" in msg and "Kz=" in msg


def test_negative_damping_is_refused(tmp_path):
    data = _raw(IMPEDANCE_PATH)
    data["entries"][0]["arms"]["right"]["D"] = [-2.0, 2.0, 2.0]
    with pytest.raises(UserError, match=r"Dx=-2\.0 outside"):
        load_impedance(_write(tmp_path, data))


def test_empty_database_is_refused(tmp_path):
    data = _raw(IMPEDANCE_PATH)
    data["entries"] = []
    with pytest.raises(UserError, match="empty database"):
        load_impedance(_write(tmp_path, data))
    with pytest.raises(UserError, match="empty database"):
        load_gripper(_write(tmp_path, {"schema": "gripper/1", "entries": []}, "g.json"))


def test_empty_file_is_malformed_json_at_line_1(tmp_path):
    path = _write(tmp_path, "")
    with pytest.raises(UserError, match=rf"^{path}:1:1: malformed JSON"):
        load_impedance(path)


def test_gripper_angle_outside_the_finger_limits_is_refused(tmp_path):
    data = _raw(GRIPPER_PATH)
    data["entries"][3]["angle"]["right"] = GRIPPER_CLOSED + 0.1
    with pytest.raises(UserError) as e:
        load_gripper(_write(tmp_path, data, "g.json"))
    assert "entries[3] (fork): angle.right" in _one_line_error(e)


def test_unknown_field_arm_or_material_is_refused(tmp_path):
    data = _raw(GRIPPER_PATH)
    data["entries"][0]["colour"] = "red"
    with pytest.raises(UserError, match="unknown field 'colour'"):
        load_gripper(_write(tmp_path, data, "g.json"))
    data = _raw(GRIPPER_PATH)
    data["entries"][0]["material"]["right"] = "jelly"
    with pytest.raises(UserError, match="'jelly' not one of"):
        load_gripper(_write(tmp_path, data, "g.json"))
    data = _raw(IMPEDANCE_PATH)
    data["entries"][0]["arms"]["middle"] = data["entries"][0]["arms"]["right"]
    with pytest.raises(UserError, match="unknown arm 'middle'"):
        load_impedance(_write(tmp_path, data))


def test_missing_file_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match="file not found"):
        load_impedance(tmp_path / "nope.json")


def test_wrong_schema_tag_is_refused(tmp_path):
    data = _raw(IMPEDANCE_PATH)
    with pytest.raises(UserError, match="schema must be 'gripper/1'"):
        load_gripper(_write(tmp_path, data, "g.json"))


def test_parse_keeps_entries_immutable():
    db = parse_impedance(_raw(IMPEDANCE_PATH), path=IMPEDANCE_PATH)
    with pytest.raises(TypeError):
        db.entries[0].arms["left"] = None  # MappingProxyType
    assert math.isclose(db.get("wipe_table").arms["right"].K[0], 3.5)


# ------------------------------------------------------------------ phrasings


def test_shipped_entries_carry_aliases_in_the_declared_styles_and_near_misses():
    imp, grip = load_impedance(), load_gripper()
    for e in imp.entries:
        assert set(e.aliases) == set(ALIAS_STYLES), e.id
        assert e.label in e.aliases["paper"]  # the label as the VLM emits it
        assert len(e.near_misses) >= 3, e.id
        assert e.index_texts[0] == e.index_text and len(e.index_texts) == 1 + sum(map(len, e.aliases.values()))
    for e in grip.entries:
        assert set(e.aliases) <= set(ALIAS_STYLES) and e.aliases, e.id
        assert e.near_misses == ()


def test_a_database_without_aliases_still_loads_with_one_text_per_entry(tmp_path):
    data = _raw(IMPEDANCE_PATH)
    for e in data["entries"]:
        del e["aliases"], e["near_misses"]
    db = load_impedance(_write(tmp_path, data))
    assert all(e.aliases == {} and e.near_misses == () and e.index_texts == (e.index_text,) for e in db.entries)


def test_text_fingerprint_covers_aliases_and_near_misses(tmp_path):
    base = load_impedance().text_fingerprint()
    for key in ("aliases", "near_misses"):
        data = _raw(IMPEDANCE_PATH)
        target = data["entries"][0][key]
        (target["terse"] if key == "aliases" else target).append("brand new phrasing")
        assert load_impedance(_write(tmp_path, data)).text_fingerprint() != base, key


def _set(data, i, key, value):
    data["entries"][i][key] = value


@pytest.mark.parametrize("mutate, field, what", [
    (lambda d: _set(d, 5, "aliases", ["wipe spill"]), "aliases", "must be a non-empty object keyed by style"),
    (lambda d: _set(d, 5, "aliases", {}), "aliases", "must be a non-empty object keyed by style"),
    (lambda d: d["entries"][5]["aliases"].update(slang=["wipe it"]), "aliases.slang", "unknown style"),
    (lambda d: d["entries"][5]["aliases"].update(terse="wipe spill"), "aliases.terse",
     "must be a non-empty list of strings, got str"),
    (lambda d: d["entries"][5]["aliases"].update(terse=[]), "aliases.terse",
     r"must be a non-empty list of strings, got \[\]"),
    (lambda d: d["entries"][5]["aliases"]["terse"].insert(1, "   "), r"aliases.terse\[1\]",
     "must be a non-empty string"),
    (lambda d: d["entries"][5]["aliases"]["terse"].insert(0, 3), r"aliases.terse\[0\]", "must be a string, got int"),
    (lambda d: d["entries"][5]["aliases"]["synonym"].append("wipe\nthe table"), r"aliases.synonym\[7\]", "one line"),
    (lambda d: d["entries"][5]["aliases"]["synonym"].append("x" * 201), r"aliases.synonym\[7\]", "at most 200"),
    (lambda d: d["entries"][5]["aliases"]["synonym"].append("sponge \ud800"), r"aliases.synonym\[7\]",
     "not valid UTF-8"),
    (lambda d: d["entries"][5]["aliases"]["terse"].append("Grasp the wooden block from the  TABLE and lift it"),
     r"aliases.terse\[7\]", r"also entries\[4\] \(grasp_lift\) label"),
    (lambda d: d["entries"][5]["aliases"]["terse"].append("wash the car"), r"near_misses\[5\]",
     r"also this entry's aliases.terse\[7\]"),
    (lambda d: d["entries"][5]["aliases"]["terse"].append("wipe spill"), r"aliases.terse\[7\]",
     r"repeats aliases.terse\[2\]"),
    (lambda d: _set(d, 5, "near_misses", "wash the car"), "near_misses", "must be a non-empty list of strings"),
    (lambda d: _set(d, 5, "near_misses", ["wash the car"] * 65), "near_misses", "at most 64"),
])
def test_bad_aliases_are_one_line_naming_file_entry_and_field(tmp_path, mutate, field, what):
    data = _raw(IMPEDANCE_PATH)
    mutate(data)
    path = _write(tmp_path, json.dumps(data, ensure_ascii=True))
    with pytest.raises(UserError) as e:
        load_impedance(path)
    msg = _one_line_error(e)
    assert msg.startswith(f"{path}: entries[5] (wipe_table): ")
    assert re.search(f": {field}: .*{what}", msg), msg


def test_gripper_entries_take_aliases_but_no_near_misses(tmp_path):
    data = _raw(GRIPPER_PATH)
    data["entries"][5]["aliases"]["terse"].append("the tomato")  # the tomato entry's alias
    with pytest.raises(UserError, match=r"entries\[7\] \(tomato\): aliases.terse\[0\]: 'the tomato' is also "
                                         r"entries\[5\] \(sponge\) aliases.terse\[2\]"):
        load_gripper(_write(tmp_path, data, "g.json"))
    data = _raw(GRIPPER_PATH)
    data["entries"][0]["near_misses"] = ["open the hand"]
    with pytest.raises(UserError, match="unknown field 'near_misses'"):
        load_gripper(_write(tmp_path, data, "g.json"))
