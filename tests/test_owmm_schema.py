"""The OWMM action parser: valid replies parse, every kind of invalid reply becomes a
structured error (never an exception)."""
from __future__ import annotations

import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vlm.fetch.owmm_schema import (
    ACTIONS,
    BOX_MAX,
    ERROR_KINDS,
    KEYS,
    MAX_DEPTH,
    MAX_REPLY_CHARS,
    NUM_FRAMES,
    ParsedAction,
    ParseError,
    box_to_pixels,
    parse_box,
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
    (json.dumps({"reasoning": 1, "action": "pick", "action_information": [1, 2, 3, 4], "summarization": ""}),
     "wrong_type"),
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


# -- property-based tests (hypothesis): deterministic and fast ------------------------------------

# Deterministic (derandomize: the same examples every run, no example database) and fast.
PROPERTY = settings(max_examples=80, derandomize=True, database=None, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
FEW = settings(PROPERTY, max_examples=30)


def fits_a_double(n: int) -> bool:
    try:
        return math.isfinite(float(n))
    except OverflowError:
        return False


def assert_well_formed(r):
    """The parser's contract: an action that satisfies the schema, or a typed error."""
    assert isinstance(r, (ParsedAction, ParseError)), r
    if isinstance(r, ParseError):
        assert r.kind in ERROR_KINDS and r.kind != "internal_error", r.message
        assert r.message.startswith(f"invalid reply ({r.kind}): ")
        assert isinstance(r.raw, str) and len(r.raw) <= 200
        return
    assert r.action in ACTIONS
    assert isinstance(r.reasoning, str) and isinstance(r.summarization, str)
    if r.action == "search_scene_frame":
        assert r.box is None and type(r.frame) is int and 1 <= r.frame <= NUM_FRAMES
    else:
        assert r.frame is None and len(r.box) == 4
        x1, y1, x2, y2 = r.box
        assert all(type(v) is float and math.isfinite(v) for v in r.box)
        assert 0 <= x1 < x2 <= BOX_MAX and 0 <= y1 < y2 <= BOX_MAX


# Text of any characters, including lone surrogates.
any_text = st.text(st.characters(exclude_categories=()), max_size=40)
# Text biased towards JSON and box syntax, so that the parser gets past its first checks.
JSONISH = '{}[]",:0123456789.eE+-tnrufalsNIy \\<>/box\u0663\uff13\u00b3'
jsonish_text = st.text(st.sampled_from(list(JSONISH)), max_size=120)
json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | any_text,
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(any_text, inner, max_size=5),
    max_leaves=20)
coordinate = st.integers(0, BOX_MAX) | st.floats(0, BOX_MAX)
interval = st.tuples(coordinate, coordinate).map(
    lambda p: tuple(sorted(p)) if p[0] != p[1] else ((p[0], BOX_MAX) if p[0] < BOX_MAX else (0, BOX_MAX)))
boxes = st.tuples(interval, interval).map(lambda p: (p[0][0], p[1][0], p[0][1], p[1][1]))
valid_actions = st.one_of(
    st.builds(ParsedAction, action=st.just("search_scene_frame"), frame=st.integers(1, NUM_FRAMES),
              reasoning=any_text, summarization=any_text),
    st.builds(ParsedAction, action=st.sampled_from(ACTIONS[1:]), box=boxes,
              reasoning=any_text, summarization=any_text))
non_ascii_digits = (st.characters(categories=["Nd"]).filter(lambda c: not "0" <= c <= "9")
                    | st.sampled_from(["\u00b9", "\u00b2", "\u00b3", "\uff10", "\uff19", "\u0660", "\u0669"]))


def raw_reply(info_json: str, *, action="pick", reasoning="r") -> str:
    """A reply with action_information written verbatim (so it can hold non-JSON numbers)."""
    return (f'{{"reasoning": {json.dumps(reasoning)}, "action": {json.dumps(action)}, '
            f'"action_information": {info_json}, "summarization": "s"}}')


@PROPERTY
@given(st.one_of(any_text, jsonish_text, st.text(max_size=400)))
def test_random_text_never_raises_and_gives_an_action_or_a_typed_error(text):
    assert_well_formed(parse_reply(text))


@PROPERTY
@given(st.one_of(st.none(), st.binary(max_size=50), st.integers(), st.just(10**5000), st.floats(),
                 st.lists(st.integers(), max_size=5), st.dictionaries(st.text(max_size=5), st.integers(), max_size=3),
                 st.builds(bytearray, st.binary(max_size=20)), st.builds(object)))
def test_any_non_str_reply_is_a_wrong_type_error(obj):
    r = parse_reply(obj)
    assert isinstance(r, ParseError) and r.kind == "wrong_type"
    assert_well_formed(r)


def test_a_reply_object_whose_repr_or_str_raises_is_still_a_wrong_type_error():
    class Hostile:
        def __repr__(self):
            raise RuntimeError("no repr")

        __str__ = __repr__

    class HostileStr(str):
        def strip(self, *a):
            raise RuntimeError("no strip")

    assert parse_reply(Hostile()).kind == "wrong_type"
    assert parse_reply(HostileStr(reply("pick", [1, 2, 3, 4]))).box == (1, 2, 3, 4)


@FEW
@given(json_values)
def test_random_json_values_never_raise_and_non_objects_are_not_object_errors(value):
    text = json.dumps(value)  # writes NaN / Infinity for non-finite floats
    r = parse_reply(text)
    assert_well_formed(r)
    if not isinstance(value, dict) and "NaN" not in text and "Infinity" not in text:
        assert r.kind == "not_object"


@FEW
@given(st.fixed_dictionaries({"reasoning": json_values, "action": st.sampled_from(ACTIONS) | any_text,
                              "action_information": json_values, "summarization": json_values}))
def test_objects_with_the_schema_keys_and_random_values_never_raise(obj):
    assert_well_formed(parse_reply(json.dumps(obj)))


@PROPERTY
@given(valid_actions)
def test_every_valid_action_round_trips_exactly_through_to_json(a):
    back = parse_reply(a.to_json())
    assert back == a and back.key() == a.key()
    assert_well_formed(back)


def test_to_json_keeps_full_float_precision():
    a = ParsedAction(action="pick", box=(0.1, 1 / 3, 500.123456789, 999.9999999999), reasoning="\ud800 \u00e9")
    assert "<box>[[0.1, 0.3333333333333333, 500.123456789, 999.9999999999]]</box>" in a.to_json()
    assert parse_reply(a.to_json()) == a
    assert '"<box>[[1, 2, 3, 4]]</box>"' in ParsedAction(action="pick", box=(1.0, 2.0, 3.0, 4.0)).to_json()


@PROPERTY
@given(valid_actions, st.sampled_from(["", "Sure. ", "```json\n", "Here is my answer:\n"]),
       st.sampled_from(["", "\n```", " Hope this helps.", "\n"]))
def test_a_valid_reply_wrapped_in_prose_or_a_fence_parses_to_the_same_action(a, before, after):
    assert parse_reply(before + a.to_json() + after) == a


coordinate_or_not = st.one_of(st.integers(-50, BOX_MAX + 50), st.floats(-50, BOX_MAX + 50),
                              st.floats(0, 1, allow_subnormal=True), st.sampled_from([0, BOX_MAX, -0.0]))


@PROPERTY
@given(st.lists(coordinate_or_not, min_size=3, max_size=5), st.booleans())
def test_parsed_boxes_lie_in_0_1000_with_x1_below_x2_and_y1_below_y2(values, as_string):
    info = ("<box>[[" + ", ".join(repr(float(v)) for v in values) + "]]</box>") if as_string else values
    r = parse_reply(reply("place", info))
    assert_well_formed(r)
    f = [float(v) for v in values]
    if len(f) != 4:
        assert r.kind == "bad_box"
    elif any(v < 0 or v > BOX_MAX for v in f):
        assert r.kind == "out_of_range"
    elif not (f[0] < f[2] and f[1] < f[3]):
        assert r.kind == "bad_box"
    else:
        assert r.box == tuple(f)
    assert parse_box(info) == (r.box if r.ok else ParseError(kind=r.kind, message=r.message, raw=""))


@PROPERTY
@given(st.one_of(st.integers(-10, 20), st.integers(-10**30, 10**30),
                 st.integers(0, 10**400).map(lambda n: 10**308 + n)),
       st.sampled_from(["int", "float", "str"]))
def test_frame_ids_parse_only_inside_1_to_num_frames(frame, written_as):
    info = {"int": str(frame), "float": f"{frame}.0", "str": json.dumps(str(frame))}[written_as]
    r = parse_reply(raw_reply(info, action="search_scene_frame"))
    assert_well_formed(r)
    if written_as in ("int", "float") and not fits_a_double(frame):
        assert r.kind == "non_finite"
    elif written_as == "str" and frame < 0:
        assert r.kind == "wrong_type"
    elif 1 <= frame <= NUM_FRAMES:
        assert r.frame == frame
    else:
        assert r.kind == "out_of_range"


def test_booleans_are_not_numbers():
    assert parse_reply(reply("pick", [True, 2, 3, 4])).kind == "wrong_type"
    assert parse_reply(reply("pick", [0, 2, 3, False])).kind == "wrong_type"
    assert parse_reply(reply("search_scene_frame", False)).kind == "wrong_type"
    assert parse_box([True, 2, 3, 4]).kind == "wrong_type"


# -- mutations of valid replies -------------------------------------------------------------------
@st.composite
def edited_replies(draw):
    text = draw(valid_actions).to_json()
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(text)))
        op = draw(st.sampled_from(["insert", "delete", "replace"]))
        c = draw(st.sampled_from(list(JSONISH)) | st.characters(exclude_categories=()))
        if op == "insert":
            text = text[:i] + c + text[i:]
        elif op == "delete":
            text = text[:i] + text[i + 1:]
        else:
            text = text[:i] + c + text[i + 1:]
    return text


@PROPERTY
@given(edited_replies())
def test_random_character_edits_of_a_valid_reply_never_raise_and_never_hit_the_catch_all(text):
    assert_well_formed(parse_reply(text))


@FEW
@given(valid_actions)
def test_every_prefix_of_a_valid_reply_is_a_truncated_error(a):
    text = a.to_json()
    for k in range(1, len(text)):
        r = parse_reply(text[:k])
        assert r.kind == "truncated", (text[:k], r.message)


@PROPERTY
@given(valid_actions, st.sampled_from(KEYS), st.data())
def test_a_repeated_key_is_a_duplicate_key_error_wherever_it_is(a, key, data):
    pairs = list(json.loads(a.to_json()).items())
    value = data.draw(st.sampled_from([dict(pairs)[key], "other", 1, [1, 2, 3, 4]]))
    pairs.insert(data.draw(st.integers(0, len(pairs))), (key, value))
    text = "{" + ", ".join(f"{json.dumps(k)}: {json.dumps(v)}" for k, v in pairs) + "}"
    assert parse_reply(text).kind == "duplicate_key"


def test_a_repeated_key_in_a_nested_object_is_a_duplicate_key_error():
    assert parse_reply(raw_reply('{"x": 1, "x": 1}')).kind == "duplicate_key"
    assert parse_reply(raw_reply('[1, 2, 3, {"a": {"b": 1, "b": 2}}]')).kind == "duplicate_key"
    assert parse_reply(raw_reply('[1, 2, 3, 4]')[:-1] + ', "extra": {"k": 0, "k": 0}}').kind == "duplicate_key"


@FEW
@given(st.integers(0, 3000), st.sampled_from(["list", "object"]), st.sampled_from(["reasoning", "action_information"]))
def test_nesting_deeper_than_max_depth_is_a_too_deep_error(n, container, where):
    value = '"r"' if where == "reasoning" else "[1, 2, 3, 4]"
    for _ in range(n):
        value = f"[{value}]" if container == "list" else f'{{"k": {value}}}'
    text = (raw_reply("[1, 2, 3, 4]").replace('"r"', value, 1) if where == "reasoning"
            else raw_reply(value))
    depth = 1 + n + (where == "action_information")
    r = parse_reply(text)
    assert_well_formed(r)
    if depth > MAX_DEPTH:
        assert r.kind == "too_deep"
    elif n == 0:
        assert r.ok
    else:
        assert r.kind == "wrong_type"


def test_unbalanced_deep_nesting_is_a_too_deep_error_not_a_recursion_error():
    assert parse_reply("{" + '"a": [' * 15000).kind == "too_deep"
    assert parse_reply("[" * 90000).kind == "too_deep"
    assert parse_reply('{"a": "' + "[" * 1000 + '"').kind == "truncated"  # brackets in a string do not count


@PROPERTY
@given(st.integers(309, 5000), st.integers(0, 3), st.sampled_from(["list", "string", "frame", "frame_float"]),
       st.booleans())
def test_numbers_too_large_for_a_double_are_non_finite_errors(zeros, i, form, negative):
    big = ("-" if negative else "") + "1" + "0" * zeros
    coords = ["1", "2", "3", "4"]
    coords[i] = big
    info = {"list": "[" + ", ".join(coords) + "]",
            "string": json.dumps("<box>[[" + ", ".join(coords) + "]]</box>"),
            "frame": big, "frame_float": big + ".5"}[form]
    r = parse_reply(raw_reply(info, action="search_scene_frame" if form.startswith("frame") else "pick"))
    assert r.kind == "non_finite", r.message


@PROPERTY
@given(st.integers(4, 308), st.sampled_from(["list", "string", "frame"]))
def test_huge_but_finite_numbers_are_out_of_range_errors(zeros, form):
    big = "1" + "0" * zeros
    info = {"list": f"[1, 2, 3, {big}]", "string": json.dumps(f"<box>[[1, 2, 3, {big}]]</box>"), "frame": big}[form]
    r = parse_reply(raw_reply(info, action="search_scene_frame" if form == "frame" else "pick"))
    assert r.kind == "out_of_range", r.message


@PROPERTY
@given(st.sampled_from(["NaN", "Infinity", "-Infinity", "1e400", "-1e999", "1.5e309"]),
       st.sampled_from(["list", "frame", "reasoning"]))
def test_nan_infinity_and_overflowing_floats_are_non_finite_errors(literal, where):
    info = {"list": f"[1, 2, {literal}, 4]", "frame": literal, "reasoning": "[1, 2, 3, 4]"}[where]
    text = raw_reply(info, action="search_scene_frame" if where == "frame" else "pick")
    if where == "reasoning":
        text = text.replace('"r"', literal, 1)
    assert parse_reply(text).kind == "non_finite"


@pytest.mark.parametrize("coord", ["nan", "inf", "-inf", "Infinity", "1e400"])
def test_non_finite_coordinates_in_a_box_string_are_non_finite_errors(coord):
    assert parse_reply(reply("pick", f"<box>[[1, 2, {coord}, 4]]</box>")).kind == "non_finite"


@PROPERTY
@given(valid_actions, non_ascii_digits, st.sampled_from(["bare", "string"]), st.data())
def test_a_non_ascii_digit_in_a_number_is_a_non_ascii_digit_error(a, digit, form, data):
    if a.action == "search_scene_frame":
        number = str(a.frame)
        info = number if form == "bare" else json.dumps(number)
    else:
        coords = [str(int(v)) for v in a.box]
        number = ", ".join(coords)
        info = f"[{number}]" if form == "bare" else json.dumps(f"<box>[[{number}]]</box>")
    positions = [k for k, c in enumerate(info) if "0" <= c <= "9"]
    k = data.draw(st.sampled_from(positions))
    info = info[:k] + digit + info[k + 1:]
    r = parse_reply(raw_reply(info, action=a.action))
    assert r.kind == "non_ascii_digit", (info, r.message)


@pytest.mark.parametrize("info", ["\u0663", "\uff13", "\u00b3", "\u0661\u0662"])
def test_a_frame_id_string_in_non_ascii_digits_is_a_non_ascii_digit_error(info):
    assert parse_reply(reply("search_scene_frame", info)).kind == "non_ascii_digit"


def test_a_reply_longer_than_max_reply_chars_is_a_too_large_error():
    assert parse_reply(reply("pick", [1, 2, 3, 4]) + " " * MAX_REPLY_CHARS).kind == "too_large"
    assert parse_reply("{" * (10 * MAX_REPLY_CHARS)).kind == "too_large"


def test_two_json_objects_in_one_reply_are_not_json():
    assert parse_reply(reply("pick", [1, 2, 3, 4]) + "\n" + reply("place", [1, 2, 3, 4])).kind == "not_json"


def test_parse_box_raises_nothing_on_python_objects():
    for info in ([10**400, 2, 3, 4], [1e308 * 10, 2, 3, 4], (1, 2, 3, 4), [None] * 4, {"a": 1}, object(), None,
                 "<box>[[" + "9" * 5000 + ", 2, 3, 4]]</box>", [1, 2, 3, 4] * 1000):
        r = parse_box(info)
        assert isinstance(r, tuple) or (isinstance(r, ParseError) and r.kind != "internal_error"), r
    assert parse_box([10**400, 2, 3, 4]).kind == "non_finite"
    assert parse_box((1, 2, 3, 4)) == (1.0, 2.0, 3.0, 4.0)


# -- pixels ---------------------------------------------------------------------------------------
@PROPERTY
@given(st.integers(1, 4000), st.integers(1, 4000), st.data())
def test_pixels_to_box_always_gives_a_box_the_parser_accepts_and_box_to_pixels_a_non_empty_pixel_box(w, h, data):
    u1, u2 = data.draw(st.integers(-100, w + 100)), data.draw(st.integers(-100, w + 100))
    v1, v2 = data.draw(st.integers(-100, h + 100)), data.draw(st.integers(-100, h + 100))
    box = pixels_to_box(u1, v1, u2, v2, w, h)
    assert all(type(v) is int for v in box)
    assert parse_box(list(box)) == tuple(float(v) for v in box)
    p1, q1, p2, q2 = box_to_pixels(box, w, h)
    assert 0 <= p1 < p2 <= w and 0 <= q1 < q2 <= h


@PROPERTY
@given(st.integers(1, BOX_MAX), st.integers(1, BOX_MAX), st.data())
def test_a_pixel_box_survives_the_round_trip_through_a_box_grown_by_at_most_one_pixel(w, h, data):
    u1 = data.draw(st.integers(0, w - 1))
    u2 = data.draw(st.integers(u1 + 1, w))
    v1 = data.draw(st.integers(0, h - 1))
    v2 = data.draw(st.integers(v1 + 1, h))
    p1, q1, p2, q2 = box_to_pixels(pixels_to_box(u1, v1, u2, v2, w, h), w, h)
    assert u1 - 1 <= p1 <= u1 and v1 - 1 <= q1 <= v1
    assert u2 <= p2 <= u2 + 1 and v2 <= q2 <= v2 + 1


@PROPERTY
@given(boxes, st.integers(1, 4000), st.integers(1, 4000))
def test_box_to_pixels_of_any_valid_box_is_a_non_empty_pixel_box_inside_the_image(box, w, h):
    u1, v1, u2, v2 = box_to_pixels(box, w, h)
    assert 0 <= u1 < u2 <= w and 0 <= v1 < v2 <= h


@pytest.mark.parametrize("kind,text", [
    ("wrong_type", b'{"action": "pick"}'),
    ("too_large", " " * (MAX_REPLY_CHARS + 1)),
    ("not_json", "pick the mug"),
    ("too_deep", raw_reply("[" * 40 + "]" * 40)),
    ("duplicate_key", raw_reply('[1, 2, 3, 4], "action": "pick"')),
    ("non_finite", raw_reply("[1, 2, 3, Infinity]")),
    ("non_ascii_digit", raw_reply("[1, 2, 3, \uff14]")),
    ("truncated", raw_reply("[1, 2, 3, 4]")[:40]),
    ("not_object", "[1, 2, 3, 4]"),
    ("missing_key", '{"action": "pick"}'),
    ("extra_key", reply("pick", [1, 2, 3, 4], box=[1, 2, 3, 4])),
    ("unknown_action", reply("grab", [1, 2, 3, 4])),
    ("out_of_range", reply("pick", [1, 2, 3, 4000])),
    ("bad_box", reply("pick", [3, 2, 1, 4])),
])
def test_every_error_kind_is_reported_for_its_input_class(kind, text):
    assert kind in ERROR_KINDS
    r = parse_reply(text)
    assert isinstance(r, ParseError) and r.kind == kind, r
