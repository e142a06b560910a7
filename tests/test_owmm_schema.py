"""The OWMM action parser: valid replies parse, every kind of invalid reply becomes a
structured error (never an exception)."""
from __future__ import annotations

import json

import pytest

from vlm.fetch.owmm_schema import (
    ParsedAction,
    ParseError,
    box_to_pixels,
    parse_reply,
    pixels_to_box,
)


def reply(action, info, **extra):
    return json.dumps({"reasoning": "r", "action": action, "action_information": info,
                       "summarization": "s", **extra})


def test_search_scene_frame_with_an_integer_id_parses():
    a = parse_reply(reply("search_scene_frame", 3))
    assert isinstance(a, ParsedAction) and a.frame == 3 and a.box is None


def test_owmm_box_string_and_plain_list_parse_to_the_same_box():
    a = parse_reply(reply("pick", "<box>[[100, 200, 300, 400]]</box>"))
    b = parse_reply(reply("pick", [100, 200, 300, 400]))
    assert a.ok and b.ok and a.box == b.box == (100, 200, 300, 400)


def test_canonical_json_round_trips():
    a = parse_reply(reply("place", "<box>[[1, 2, 3, 4]]</box>"))
    assert parse_reply(a.to_json()) == a


def test_reply_wrapped_in_a_json_fence_is_accepted():
    a = parse_reply("```json\n" + reply("nav_to_point", [0, 0, 10, 10]) + "\n```")
    assert a.ok and a.action == "nav_to_point"


@pytest.mark.parametrize("text,kind", [
    ("", "not_json"),
    ("I will pick the mug.", "not_json"),
    (reply("pick", [1, 2, 3, 4])[:-15], "truncated"),
    ("[1, 2]", "not_object"),
    (json.dumps({"action": "pick", "action_information": [1, 2, 3, 4]}), "missing_key"),
    (reply("pick", [1, 2, 3, 4], extra=1), "extra_key"),
    (reply("fly", 1), "unknown_action"),
    (reply("search_scene_frame", 9), "out_of_range"),
    (reply("search_scene_frame", 0), "out_of_range"),
    (reply("search_scene_frame", "two"), "wrong_type"),
    (reply("search_scene_frame", True), "wrong_type"),
    (reply("pick", [1, 2, 3]), "bad_box"),
    (reply("pick", [1, 2, 3, 1001]), "out_of_range"),
    (reply("pick", [-1, 2, 3, 4]), "out_of_range"),
    (reply("pick", [30, 2, 3, 4]), "bad_box"),
    (reply("pick", ["a", 2, 3, 4]), "wrong_type"),
    (reply("pick", "<box>[[1, 2, 3]]</box>"), "bad_box"),
    (reply("pick", "[[1, 2, 3, 4]]"), "bad_box"),
    (reply("pick", 5), "wrong_type"),
    (json.dumps({"reasoning": 1, "action": "pick", "action_information": [1, 2, 3, 4], "summarization": ""}), "wrong_type"),
    (None, "wrong_type"),
])
def test_invalid_replies_become_structured_errors(text, kind):
    r = parse_reply(text)
    assert isinstance(r, ParseError), r
    assert r.kind == kind, r.message
    assert r.message.startswith(f"invalid reply ({kind})")


def test_box_pixel_conversion_round_trips_within_one_pixel():
    px = (64, 48, 128, 96)
    box = pixels_to_box(*px, 640, 480)
    back = box_to_pixels(box, 640, 480)
    assert all(abs(a - b) <= 1 for a, b in zip(px, back))
