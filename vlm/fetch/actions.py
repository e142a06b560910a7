"""The Fetch agent's actions in one place: what each may do (its preconditions), the typed
outcomes an action ends with, what an outcome changes (holding, the reference frame, placed),
and the one history text each outcome is rendered as.

The ActionDispatcher and the skills (systems/fetch/), the kinematic episode generator
(skills/fetch/kinematic.py), the expert and the agents all use these values; the history
text is rendered from an `ActionResult` (`ActionResult.text()`, `history_line`) and never
read back for a decision. The one exception is `read_line`, the exact inverse of
`history_line`, for an agent whose only input is the text history (the embedded network:
its training samples carry nothing else).

Actions (vlm/fetch/owmm_schema.ACTIONS):
- `search_scene_frame(k)`: frame k must exist (else NO_SCENE_FRAME); then RETRIEVED_FRAME,
  and the next `nav_to_point` box refers to Image-k.
- `nav_to_point(box)`: NAV_NO_DEPTH, NAV_NO_SPOT, NAV_STOPPED or NAV_SUCCEEDED; any of them
  resets the reference image to the head view.
- `pick(box)`: needs an empty gripper (else ALREADY_HOLDING); NOTHING_STANDS_OUT,
  OUT_OF_REACH, CLOSED_ON_NOTHING or PICKED (then the robot holds the object).
- `place(box)`: needs a held object (else NOT_HOLDING); NO_DEPTH, GRIPPER_EMPTY (the object
  was dropped: nothing is held any more), OUT_OF_REACH or PLACED (released; the episode's
  last action).
- an invalid reply: INVALID_REPLY (the parser's message) or NOTHING_TO_PARSE; nothing moves.
- no reply: AGENT_UNAVAILABLE (the agent's server did not answer within its retries,
  common/http_retry.py; the failure's message); nothing moves and the episode ends. It is not
  a decision of the agent: no metric counts it as a wrong one.

A history line is `Step k: ACTION -> OUTCOME`, ACTION from `describe` (e.g.
`search_scene_frame(3)`, `nav_to_point([400, 300, 600, 500])`, `invalid reply`, `no reply`).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from enum import Enum

from vlm.fetch.owmm_schema import ACTIONS, ParseError

__all__ = ["ACTIONS", "ActionResult", "Outcome", "describe", "history_line", "precondition", "read_line"]

INVALID = "invalid"  # the action kind of an invalid reply
UNAVAILABLE = "unavailable"  # the action kind of no reply (AGENT_UNAVAILABLE)
NO_REPLY = "no reply"  # its ACTION text in a history line


class Outcome(Enum):
    """How an action ended. Value: (the action it belongs to, the history text template);
    OUT_OF_REACH and UNKNOWN_ARM_COMMAND belong to the arm command's kind."""

    INVALID_REPLY = (INVALID, "{message}")
    NOTHING_TO_PARSE = (INVALID, "invalid reply: nothing to parse")
    AGENT_UNAVAILABLE = (UNAVAILABLE, "agent unavailable: {message}")
    NO_SCENE_FRAME = ("search_scene_frame", "failed: there is no scene frame {frame}")
    RETRIEVED_FRAME = ("search_scene_frame",
                       "retrieved scene frame {frame}; the next nav_to_point box refers to Image-{frame}")
    NAV_NO_DEPTH = ("nav_to_point", "navigation failed: no depth at the box centre in {where}")
    NAV_NO_SPOT = ("nav_to_point", "navigation failed: no reachable free spot near the point")
    NAV_STOPPED = ("nav_to_point", "navigation failed: base stopped {gap:.2f} m from the planned spot")
    NAV_SUCCEEDED = ("nav_to_point", "navigation succeeded: base at ({x:.2f}, {y:.2f}) facing the point")
    ALREADY_HOLDING = ("pick", "pick failed: already holding an object")
    NOTHING_STANDS_OUT = ("pick", "pick failed: nothing stands out of a surface inside the box")
    CLOSED_ON_NOTHING = ("pick", "pick failed: the gripper closed on nothing")
    PICKED = ("pick", "pick succeeded: holding the object")
    NOT_HOLDING = ("place", "place failed: the robot is not holding anything")
    NO_DEPTH = ("place", "place failed: no depth at the box centre")
    GRIPPER_EMPTY = ("place", "place failed: the gripper is empty (the object was dropped)")
    PLACED = ("place", "place succeeded: the object was released")
    OUT_OF_REACH = ("", "{kind} failed: the point ({x:.2f}, {y:.2f}, {z:.2f}) is out of the arm's reach")
    UNKNOWN_ARM_COMMAND = ("", "arm: unknown command {kind!r}")

    @property
    def template(self) -> str:
        return self.value[1]


_SUCCESSES = frozenset({Outcome.RETRIEVED_FRAME, Outcome.NAV_SUCCEEDED, Outcome.PICKED, Outcome.PLACED})
CURRENT_VIEW = "the current view"


@dataclass(frozen=True)
class ActionResult:
    """One action's outcome and its parameters: `frame` (RETRIEVED_FRAME, NO_SCENE_FRAME;
    NAV_NO_DEPTH: the scene frame the box was grounded in, 0 the head view), `point` (x, y)
    of the base (NAV_SUCCEEDED) or (x, y, z) of the arm target (OUT_OF_REACH) [m], `gap`
    (NAV_STOPPED) [m], `kind` ("pick" / "place": the arm command), `message` (INVALID_REPLY,
    AGENT_UNAVAILABLE)."""

    outcome: Outcome
    frame: int = 0
    point: tuple[float, ...] = ()
    gap: float = 0.0
    kind: str = ""
    message: str = ""

    def __deepcopy__(self, memo):  # immutable: Drake's abstract-state copies share it
        return self

    def __copy__(self):
        return self

    # -- constructors -----------------------------------------------------------------------
    @classmethod
    def invalid(cls, parsed) -> ActionResult:
        """An invalid reply: the parser's ParseError, or None when there was nothing to parse."""
        if parsed is None:
            return cls(Outcome.NOTHING_TO_PARSE)
        return cls(Outcome.INVALID_REPLY, message=parsed.message)

    @classmethod
    def unavailable(cls, message: str) -> ActionResult:
        """No reply: the agent's server did not answer (`message`: the failure, one line)."""
        return cls(Outcome.AGENT_UNAVAILABLE, message=" ".join(str(message).split()))

    @classmethod
    def nav_succeeded(cls, x: float, y: float) -> ActionResult:
        return cls(Outcome.NAV_SUCCEEDED, point=(float(x), float(y)))

    @classmethod
    def nav_stopped(cls, gap: float) -> ActionResult:
        return cls(Outcome.NAV_STOPPED, gap=float(gap))

    @classmethod
    def out_of_reach(cls, kind: str, target) -> ActionResult:
        return cls(Outcome.OUT_OF_REACH, kind=kind, point=tuple(float(v) for v in target[:3]))

    # -- what it means ----------------------------------------------------------------------
    @property
    def action(self) -> str:
        """The action it ended: one of ACTIONS, or INVALID."""
        return self.outcome.value[0] or self.kind

    @property
    def failed(self) -> bool:
        return self.outcome not in _SUCCESSES

    @property
    def placed(self) -> bool:
        return self.outcome is Outcome.PLACED

    def holding_after(self, holding: bool) -> bool:
        """Whether the robot holds the object after this outcome, holding it before or not."""
        if self.outcome is Outcome.PICKED:
            return True
        if self.outcome in (Outcome.PLACED, Outcome.GRIPPER_EMPTY, Outcome.CLOSED_ON_NOTHING):
            return False
        return holding

    def reference_after(self, frame: int) -> int:
        """The image the next nav_to_point box refers to (0 the head view, k scene frame k),
        `frame` before this outcome."""
        if self.outcome is Outcome.RETRIEVED_FRAME:
            return self.frame
        return 0 if self.action == "nav_to_point" else frame

    # -- its text ---------------------------------------------------------------------------
    def text(self) -> str:
        """The OUTCOME part of a history line."""
        o = self.outcome
        if o is Outcome.NAV_NO_DEPTH:
            return o.template.format(where=f"scene frame {self.frame}" if self.frame else CURRENT_VIEW)
        if o is Outcome.NAV_SUCCEEDED:
            return o.template.format(x=self.point[0], y=self.point[1])
        if o is Outcome.OUT_OF_REACH:
            return o.template.format(kind=self.kind, x=self.point[0], y=self.point[1], z=self.point[2])
        return o.template.format(frame=self.frame, gap=self.gap, kind=self.kind, message=self.message)


def precondition(parsed, *, holding: bool, has_frame) -> ActionResult | None:
    """The outcome of an action that may not run (None: it may). `parsed`: the reply's
    ParsedAction, ParseError or None; `holding`: whether the gripper holds the object;
    `has_frame(k)`: whether scene frame k exists."""
    if parsed is None or isinstance(parsed, ParseError):
        return ActionResult.invalid(parsed)
    if parsed.action == "search_scene_frame" and not has_frame(parsed.frame):
        return ActionResult(Outcome.NO_SCENE_FRAME, frame=parsed.frame)
    if parsed.action == "pick" and holding:
        return ActionResult(Outcome.ALREADY_HOLDING)
    if parsed.action == "place" and not holding:
        return ActionResult(Outcome.NOT_HOLDING)
    return None


def describe(parsed) -> str:
    """The ACTION part of a history line, for the reply's ParsedAction, ParseError or None."""
    if parsed is None or isinstance(parsed, ParseError):
        return "invalid reply"
    if parsed.action == "search_scene_frame":
        return f"search_scene_frame({parsed.frame})"
    return f"{parsed.action}([{', '.join(f'{v:g}' for v in parsed.box)}])"


def history_line(seq: int, action_text: str, result: ActionResult) -> str:
    return f"Step {seq}: {action_text} -> {result.text()}"


# -- reading a rendered line back (text-only agents) ----------------------------------------------
_FIELD = {"frame": r"(?P<frame>-?\d+)", "where": r"(?:the current view|scene frame (?P<frame>\d+))",
          "gap": r"(?P<gap>-?\d+\.\d\d)", "x": r"(?P<x>-?\d+\.\d\d)", "y": r"(?P<y>-?\d+\.\d\d)",
          "z": r"(?P<z>-?\d+\.\d\d)", "kind": r"(?P<kind>pick|place)"}


def _pattern(template: str) -> re.Pattern:
    seen: set[str] = set()

    def field(m: re.Match) -> str:
        name = m.group(1)
        if name in seen:  # a repeated field (RETRIEVED_FRAME's frame) must say the same
            return f"(?P={name})"
        seen.add(name)
        return _FIELD[name]

    parts = re.split(r"(\{[a-z]+(?::[^}]*)?\})", template)
    return re.compile("".join(re.sub(r"^\{([a-z]+)(?::[^}]*)?\}$", field, p) if p.startswith("{") else re.escape(p)
                              for p in parts) + r"\Z")


_PATTERNS = tuple((o, _pattern(o.template)) for o in Outcome
                  if o not in (Outcome.INVALID_REPLY, Outcome.NOTHING_TO_PARSE, Outcome.AGENT_UNAVAILABLE,
                               Outcome.UNKNOWN_ARM_COMMAND))
_LINE = re.compile(r"Step \d+: (?P<action>invalid reply|no reply|[a-z_]+\([^()]*\)) -> (?P<outcome>.*)\Z",
                   re.DOTALL)
_UNAVAILABLE_PREFIX = Outcome.AGENT_UNAVAILABLE.template.split("{", 1)[0]


def read_line(line: str) -> ActionResult | None:
    """The ActionResult a history line (`history_line`) was rendered from, also at the end
    of a history text (Observation.history_text: the last summary, then the line); None for
    a text that does not end in a line it renders."""
    m = _LINE.search(str(line))
    if m is None:
        return None
    action, text = m.group("action"), m.group("outcome")
    if action == "invalid reply":
        if text == Outcome.NOTHING_TO_PARSE.template:
            return ActionResult(Outcome.NOTHING_TO_PARSE)
        return ActionResult(Outcome.INVALID_REPLY, message=text)
    if action == NO_REPLY:
        if not text.startswith(_UNAVAILABLE_PREFIX):
            return None
        return ActionResult(Outcome.AGENT_UNAVAILABLE, message=text[len(_UNAVAILABLE_PREFIX):])
    kind = action.split("(", 1)[0]
    for o, p in _PATTERNS:
        g = p.match(text)
        if g is None or (o.value[0] or kind) != kind:
            continue
        d = g.groupdict()
        point = tuple(float(d[k]) for k in ("x", "y", "z") if d.get(k) is not None)
        return ActionResult(o, frame=int(d.get("frame") or 0), point=point, gap=float(d.get("gap") or 0.0),
                            kind=d.get("kind") or "")
    return None
