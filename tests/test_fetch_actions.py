"""The Fetch action module (vlm/fetch/actions.py): preconditions, what each outcome means, and
the history text each outcome renders (the exact words the shipped embedded agent was
trained on)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from common.angles import wrap_angle
from skills.fetch.types import DispatchStatus
from vlm.fetch.actions import ActionResult, Outcome, describe, history_line, precondition, read_line
from vlm.fetch.embedded_agent import history_features, holding, reference_image
from vlm.fetch.owmm_schema import parse_reply

# Every outcome with its parameters and today's exact text.
TEXTS = [
    (ActionResult(Outcome.INVALID_REPLY, message="invalid reply (not_json): empty reply"),
     "invalid reply (not_json): empty reply"),
    (ActionResult(Outcome.NOTHING_TO_PARSE), "invalid reply: nothing to parse"),
    (ActionResult(Outcome.NO_SCENE_FRAME, frame=9), "failed: there is no scene frame 9"),
    (ActionResult(Outcome.RETRIEVED_FRAME, frame=3),
     "retrieved scene frame 3; the next nav_to_point box refers to Image-3"),
    (ActionResult(Outcome.NAV_NO_DEPTH), "navigation failed: no depth at the box centre in the current view"),
    (ActionResult(Outcome.NAV_NO_DEPTH, frame=2), "navigation failed: no depth at the box centre in scene frame 2"),
    (ActionResult(Outcome.NAV_NO_SPOT), "navigation failed: no reachable free spot near the point"),
    (ActionResult.nav_stopped(0.1234), "navigation failed: base stopped 0.12 m from the planned spot"),
    (ActionResult.nav_succeeded(1.005, -2.5), "navigation succeeded: base at (1.00, -2.50) facing the point"),
    (ActionResult(Outcome.ALREADY_HOLDING), "pick failed: already holding an object"),
    (ActionResult(Outcome.NOTHING_STANDS_OUT), "pick failed: nothing stands out of a surface inside the box"),
    (ActionResult(Outcome.CLOSED_ON_NOTHING), "pick failed: the gripper closed on nothing"),
    (ActionResult.out_of_reach("pick", np.array([1.5, 0.0, 0.9])),
     "pick failed: the point (1.50, 0.00, 0.90) is out of the arm's reach"),
    (ActionResult(Outcome.PICKED), "pick succeeded: holding the object"),
    (ActionResult(Outcome.NOT_HOLDING), "place failed: the robot is not holding anything"),
    (ActionResult(Outcome.NO_DEPTH), "place failed: no depth at the box centre"),
    (ActionResult(Outcome.GRIPPER_EMPTY), "place failed: the gripper is empty (the object was dropped)"),
    (ActionResult.out_of_reach("place", (0.8, -0.25, 1.0)),
     "place failed: the point (0.80, -0.25, 1.00) is out of the arm's reach"),
    (ActionResult(Outcome.PLACED), "place succeeded: the object was released"),
    (ActionResult(Outcome.UNKNOWN_ARM_COMMAND, kind="wave"), "arm: unknown command 'wave'"),
]
ACTION_TEXT = {"invalid": "invalid reply", "search_scene_frame": "search_scene_frame(3)",
               "nav_to_point": "nav_to_point([400, 300, 600, 500])", "pick": "pick([1, 2, 3, 4])",
               "place": "place([5, 6, 7, 8])"}


def _reply(action, info):
    ai = int(info) if action == "search_scene_frame" else "<box>[[" + ", ".join(map(str, info)) + "]]</box>"
    return parse_reply(json.dumps({"reasoning": "r", "action": action, "action_information": ai,
                                   "summarization": "s"}))


@pytest.mark.parametrize("result, text", TEXTS, ids=[f"{r.outcome.name}-{i}" for i, (r, _) in enumerate(TEXTS)])
def test_each_outcome_renders_the_history_text_the_agent_was_trained_on(result, text):
    assert result.text() == text
    assert history_line(4, ACTION_TEXT.get(result.action, "pick([1, 2, 3, 4])"), result) == \
        f"Step 4: {ACTION_TEXT.get(result.action, 'pick([1, 2, 3, 4])')} -> {text}"


@pytest.mark.parametrize("result, text", [t for t in TEXTS if t[0].outcome is not Outcome.UNKNOWN_ARM_COMMAND])
def test_a_rendered_history_line_reads_back_to_the_same_outcome(result, text):
    line = history_line(2, ACTION_TEXT[result.action], result)
    back = read_line(line)
    assert back is not None and back.outcome is result.outcome and back.text() == text
    # Also at the end of a history text (the last summary, then the line).
    assert read_line("I am on my way. " + line).text() == text


def test_a_line_the_dispatcher_did_not_write_reads_as_nothing():
    assert read_line("") is None
    assert read_line("Step 1: pick([1, 2, 3, 4]) -> the robot danced") is None
    # A pick's words under a place are not a place outcome.
    assert read_line("Step 1: place([1, 2, 3, 4]) -> pick succeeded: holding the object") is None


def test_only_retrieve_and_the_successes_are_not_failures():
    ok = {o for o in Outcome if not ActionResult(o, kind="pick").failed}
    assert ok == {Outcome.RETRIEVED_FRAME, Outcome.NAV_SUCCEEDED, Outcome.PICKED, Outcome.PLACED}
    # Every failure's text says "failed" or "invalid", as the history always did.
    for r, text in TEXTS:
        if r.failed and r.outcome is not Outcome.UNKNOWN_ARM_COMMAND:
            assert "failed" in text or r.action == "invalid"


def test_a_pick_holds_and_a_place_or_a_drop_lets_go():
    assert ActionResult(Outcome.PICKED).holding_after(False)
    for o in (Outcome.PLACED, Outcome.GRIPPER_EMPTY, Outcome.CLOSED_ON_NOTHING):
        assert not ActionResult(o).holding_after(True)
    for o in (Outcome.ALREADY_HOLDING, Outcome.NO_DEPTH, Outcome.NAV_SUCCEEDED, Outcome.INVALID_REPLY):
        assert ActionResult(o).holding_after(True) and not ActionResult(o).holding_after(False)
    assert ActionResult.out_of_reach("place", (0, 0, 0)).holding_after(True)
    assert ActionResult(Outcome.PLACED).placed and not ActionResult(Outcome.GRIPPER_EMPTY).placed


def test_a_retrieved_frame_is_the_reference_until_a_nav_to_point_ends():
    assert ActionResult(Outcome.RETRIEVED_FRAME, frame=5).reference_after(0) == 5
    for r in (ActionResult(Outcome.NAV_NO_SPOT), ActionResult(Outcome.NAV_NO_DEPTH, frame=5),
              ActionResult.nav_succeeded(0, 0), ActionResult.nav_stopped(0.3)):
        assert r.reference_after(5) == 0
    for o in (Outcome.NO_SCENE_FRAME, Outcome.INVALID_REPLY, Outcome.PICKED, Outcome.NOT_HOLDING):
        assert ActionResult(o).reference_after(5) == 5


def test_pick_needs_an_empty_gripper_and_place_a_held_object():
    pick, place = _reply("pick", (1, 2, 3, 4)), _reply("place", (1, 2, 3, 4))
    assert pick.ok and place.ok
    frames = lambda k: True  # noqa: E731
    assert precondition(pick, holding=True, has_frame=frames).outcome is Outcome.ALREADY_HOLDING
    assert precondition(pick, holding=False, has_frame=frames) is None
    assert precondition(place, holding=False, has_frame=frames).outcome is Outcome.NOT_HOLDING
    assert precondition(place, holding=True, has_frame=frames) is None


def test_a_search_needs_the_frame_to_exist():
    search = _reply("search_scene_frame", 3)
    assert search.ok and search.frame == 3
    r = precondition(search, holding=False, has_frame=lambda k: k <= 2)
    assert r.outcome is Outcome.NO_SCENE_FRAME and r.text() == "failed: there is no scene frame 3"
    assert precondition(search, holding=False, has_frame=lambda k: k <= 8) is None


def test_an_invalid_reply_is_refused_with_the_parsers_message():
    bad = parse_reply("not json")
    assert not bad.ok
    r = precondition(bad, holding=False, has_frame=lambda k: True)
    assert r.outcome is Outcome.INVALID_REPLY and r.text() == bad.message and r.action == "invalid"
    assert precondition(None, holding=False, has_frame=lambda k: True).text() == "invalid reply: nothing to parse"
    assert describe(bad) == describe(None) == "invalid reply"
    assert describe(_reply("nav_to_point", (400, 300, 600, 500))) == "nav_to_point([400, 300, 600, 500])"


def test_the_status_after_an_outcome_carries_it_typed_and_its_line_as_text():
    s = DispatchStatus().finished(1, "search_scene_frame(3)", ("search_scene_frame", 3),
                                  ActionResult(Outcome.RETRIEVED_FRAME, frame=3))
    assert s.reference_frame == 3 and s.outcome.outcome is Outcome.RETRIEVED_FRAME
    s = s.finished(2, "pick([1, 2, 3, 4])", ("pick",), ActionResult(Outcome.PICKED), grip_above_bottom=0.05)
    assert s.holding and s.reference_frame == 3 and s.grip_above_bottom == 0.05
    s = s.finished(3, "place([1, 2, 3, 4])", ("place",), ActionResult(Outcome.PLACED))
    assert s.placed and not s.holding and s.seq == 3 and not s.busy
    assert s.history == ("Step 1: search_scene_frame(3) -> retrieved scene frame 3; the next nav_to_point box "
                         "refers to Image-3",
                         "Step 2: pick([1, 2, 3, 4]) -> pick succeeded: holding the object",
                         "Step 3: place([1, 2, 3, 4]) -> place succeeded: the object was released")


def test_the_embedded_agents_reading_of_the_text_agrees_with_the_typed_outcomes():
    lines, held, ref = [], False, 0
    for seq, r in enumerate([ActionResult(Outcome.RETRIEVED_FRAME, frame=4), ActionResult(Outcome.NOT_HOLDING),
                             ActionResult.nav_succeeded(1, 2), ActionResult(Outcome.PICKED),
                             ActionResult(Outcome.RETRIEVED_FRAME, frame=6), ActionResult(Outcome.GRIPPER_EMPTY),
                             ActionResult(Outcome.INVALID_REPLY, message="invalid reply (not_json): x")], start=1):
        lines.append(history_line(seq, ACTION_TEXT[r.action], r))
        held, ref = r.holding_after(held), r.reference_after(ref)
        assert holding(lines) == held and reference_image(lines) == ref
        f = history_features(lines)
        assert f[0] == (ref > 0) and f[1] == held and f[2] == r.failed


def test_an_angle_wraps_to_minus_pi_up_to_pi():
    assert wrap_angle(np.pi) == wrap_angle(-np.pi) == -np.pi
    assert wrap_angle(3 * np.pi) == -np.pi
    assert wrap_angle(7.0) == pytest.approx(7.0 - 2 * np.pi)
    assert wrap_angle(0.0) == 0.0
