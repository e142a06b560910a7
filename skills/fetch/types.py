"""Small frozen values that travel between the Fetch systems (kept in abstract state).

Drake deep-copies abstract state when it clones a context, so these stay small and
immutable: tuples of floats, short strings and ActionResults (vlm/fetch/actions.py), no images.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

from vlm.fetch.actions import ActionResult, history_line
from vlm.fetch.owmm_schema import ParsedAction, ParseError


class Immutable:
    """Mixin for frozen dataclasses: deep copies return the same object (they are
    immutable), so Drake's per-event state copies stay cheap."""

    def __deepcopy__(self, memo):
        return self

    def __copy__(self):
        return self


@dataclass(frozen=True, kw_only=True)
class AgentAction(Immutable):
    """What the agent decided at one decision point."""

    # Decision number, 1-based; 0 means "no action yet".
    seq: int = 0
    # The raw reply text (JSON) as the agent produced it.
    reply: str = ""
    # The parse result: a valid action or a structured error.
    parsed: ParsedAction | ParseError | None = None
    # Simulation time of the decision [s].
    time: float = 0.0
    # Wall time the policy's decide took for this decision, and summed over decisions 1..seq
    # [s] (a measurement of the machine: summary.json's seconds_per_decision, not compared
    # between runs).
    decide_seconds: float = 0.0
    decide_seconds_total: float = 0.0
    # Not "" when the policy gave no reply because its server did not answer within the
    # retries (common/http_retry.ServerUnavailable: the failure, one line); `reply` is then
    # "" and `parsed` None, the dispatcher ends the action as AGENT_UNAVAILABLE and the
    # monitor ends the episode.
    unavailable: str = ""


@dataclass(frozen=True, kw_only=True)
class DispatchStatus(Immutable):
    """What the dispatcher reports back to the agent and the monitor."""

    # The last action seq whose outcome is final (agent decides again when seq == its own).
    seq: int = 0
    # True while a skill runs.
    busy: bool = False
    # The last finished action's outcome (None before the first).
    outcome: ActionResult | None = None
    # History lines of all finished actions, oldest first (the agent's text history,
    # rendered from their outcomes: vlm/fetch/actions.history_line).
    history: tuple[str, ...] = ()
    # Keys (action, frame, box) of the finished actions, oldest first.
    keys: tuple[tuple, ...] = ()
    # The image the next nav box refers to: 0 = ego view, k = scene frame k (1-based).
    reference_frame: int = 0
    # True after a successful pick until a place releases the object.
    holding: bool = False
    # Height of the grasp point above the held object's bottom [m] (from the pick).
    grip_above_bottom: float = 0.0
    # True once a place released the object (the episode's final action).
    placed: bool = False

    def finished(self, seq: int, action_text: str, key: tuple, result: ActionResult, **changes) -> DispatchStatus:
        """The status once action `seq` (`action_text` from vlm/fetch/actions.describe, `key`
        its ParsedAction / ParseError key) ended with `result`: its history line, and the
        holding / placed / reference-frame changes the outcome means, unless `changes` sets
        them (or other fields)."""
        changes = {"holding": result.holding_after(self.holding), "placed": self.placed or result.placed,
                   "reference_frame": result.reference_after(self.reference_frame), **changes}
        return replace(self, seq=seq, busy=False, outcome=result,
                       history=self.history + (history_line(seq, action_text, result),),
                       keys=self.keys + (key,), **changes)


@dataclass(frozen=True, kw_only=True)
class NavCommand(Immutable):
    # Command number; the skill acts on each new seq once.
    seq: int = 0
    # World point to go near (x, y, z) [m].
    p_W: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True, kw_only=True)
class BaseSegment(Immutable):
    """One piece of the base trajectory: linear interpolation of (x, y, yaw) in [t0, t1]
    with a smooth (cubic) time scaling."""

    t0: float
    t1: float
    start: tuple[float, float, float]
    end: tuple[float, float, float]


@dataclass(frozen=True, kw_only=True)
class NavState(Immutable):
    # Last command seq accepted.
    seq: int = 0
    # Planned base trajectory; the last segment's end is held afterwards.
    segments: tuple[BaseSegment, ...] = ()
    # Held base pose when there is no plan (x, y, yaw).
    hold: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # Head target (pan, tilt) at the end of the plan, and while driving.
    head_final: tuple[float, float] = (0.0, 0.6)
    head_driving: tuple[float, float] = (0.0, 0.6)
    # True while executing; False when idle.
    active: bool = False
    # Final outcome for `seq`: None while running.
    result: ActionResult | None = None
    success: bool = False


@dataclass(frozen=True, kw_only=True)
class ArmCommand(Immutable):
    seq: int = 0
    # "pick" or "place".
    kind: str = ""
    # Grasp point (pick) or surface point under the release (place), in W [m].
    p_W: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # Height of the grasp point above the object's bottom [m] (pick: estimated from the
    # depth; place: from the pick). The held object hangs this far under the tool.
    grip_above_bottom: float = 0.0
    # Pick only: tool yaw of the top-down grasp [rad] (the fingers close along (-sin, cos));
    # None keeps the base's yaw.
    yaw: float | None = None
    # Highest obstacle beside the pick / place point on the arm's way in and out [m]: the
    # pre-grasp / pre-place pose and the lift / retreat go high enough that the open
    # fingertips or the held object's bottom pass over it. None: nothing there.
    clear_z: float | None = None


@dataclass(frozen=True, kw_only=True)
class ArmPhase(Immutable):
    """One step of an arm plan."""

    # "joint": interpolate torso + arm joints to q_to; "cart": move the tool (differential IK)
    # in a straight line to p_to; "grip": hold the tool and command the fingers; "check":
    # verify something is between the fingers.
    kind: str
    # Short name for logs, e.g. "descend".
    name: str
    q_to: tuple[float, ...] = ()
    p_to: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # Finger command during this phase (each finger, 0 closed .. 0.05 open) [m].
    gripper: float = 0.05
    duration: float = 1.0


@dataclass(frozen=True, kw_only=True)
class ArmState(Immutable):
    # Last command seq accepted and its kind.
    seq: int = 0
    kind: str = ""
    # The plan and the index of the running phase (== len(plan) when finished).
    plan: tuple[ArmPhase, ...] = ()
    index: int = 0
    # Start time of the running phase [s] and where it started (joints / tool position).
    t_phase: float = 0.0
    q_from: tuple[float, ...] = ()
    p_from: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # Tool yaw of the top-down orientation [rad].
    yaw: float = 0.0
    # Joint command (torso + 7 arm joints) held when idle, and the finger command.
    q_hold: tuple[float, ...] = ()
    gripper: float = 0.05
    # Finger command at the start of the running phase (grip phases ramp from it).
    gripper_from: float = 0.05
    # True while running.
    active: bool = False
    # Outcome for `seq` (None while running) and success flag.
    result: ActionResult | None = None
    success: bool = False


@dataclass(frozen=True, kw_only=True)
class StageFlags(Immutable):
    """The episode monitor's ground-truth view (evaluation only; no system acts on it)."""

    at_object: bool = False
    holding: bool = False
    at_goal: bool = False
    placed: bool = False
    # Object resting on the goal receptacle's surface (strict) / released within 1.7 m (lenient).
    success_strict: bool = False
    success_lenient: bool = False
    dead_loop: bool = False
    dead_loop_reason: str = ""
    steps: int = 0
    # Decision index at which the last stage was first reached.
    last_progress_step: int = 0
    done: bool = False
    done_reason: str = ""
    extra: tuple[tuple[str, float], ...] = field(default=())
