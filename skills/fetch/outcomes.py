"""The Fetch's outcome texts and history lines, in one place: the ActionDispatcher, the
navigation and arm skills (systems/fetch/) and the kinematic episode generator
(skills/fetch/kinematic.py) all write them from here, so the agent reads the same words
whichever produced them.

A history line is `Step k: ACTION -> OUTCOME` with ACTION from `describe` (e.g.
`search_scene_frame(3)`, `nav_to_point([400, 300, 600, 500])`, `invalid reply`).
"""
from __future__ import annotations

from skills.fetch.types import AgentAction
from vlm.fetch.owmm_schema import ParseError

NOTHING_TO_PARSE = "invalid reply: nothing to parse"
NAV_NO_SPOT = "navigation failed: no reachable free spot near the point"
PICK_ALREADY_HOLDING = "pick failed: already holding an object"
PICK_NOTHING_STANDS_OUT = "pick failed: nothing stands out of a surface inside the box"
PICK_CLOSED_ON_NOTHING = "pick failed: the gripper closed on nothing"
PICK_SUCCEEDED = "pick succeeded: holding the object"
PLACE_NOT_HOLDING = "place failed: the robot is not holding anything"
PLACE_NO_DEPTH = "place failed: no depth at the box centre"
PLACE_GRIPPER_EMPTY = "place failed: the gripper is empty (the object was dropped)"
PLACE_SUCCEEDED = "place succeeded: the object was released"
CURRENT_VIEW = "the current view"


def describe(action: AgentAction) -> str:
    """The ACTION part of a history line."""
    p = action.parsed
    if p is None or isinstance(p, ParseError):
        return "invalid reply"
    if p.action == "search_scene_frame":
        return f"search_scene_frame({p.frame})"
    return f"{p.action}([{', '.join(f'{v:g}' for v in p.box)}])"


def history_line(seq: int, text: str, outcome: str) -> str:
    return f"Step {seq}: {text} -> {outcome}"


def no_scene_frame(k: int) -> str:
    return f"failed: there is no scene frame {k}"


def retrieved_frame(k: int) -> str:
    return f"retrieved scene frame {k}; the next nav_to_point box refers to Image-{k}"


def scene_frame_name(k: int) -> str:
    """Where a nav box was grounded (the retrieved frame; else CURRENT_VIEW)."""
    return f"scene frame {k}"


def nav_no_depth(where: str) -> str:
    return f"navigation failed: no depth at the box centre in {where}"


def nav_succeeded(x: float, y: float) -> str:
    return f"navigation succeeded: base at ({x:.2f}, {y:.2f}) facing the point"


def nav_stopped(gap: float) -> str:
    return f"navigation failed: base stopped {gap:.2f} m from the planned spot"


def arm_out_of_reach(kind: str, target) -> str:
    return f"{kind} failed: the point ({target[0]:.2f}, {target[1]:.2f}, {target[2]:.2f}) is out of the arm's reach"
