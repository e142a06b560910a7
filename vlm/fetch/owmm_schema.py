"""The OWMM-Agent action schema and a strict parser that never raises.

A reply is one JSON object with exactly the keys of OWMM-Agent's released format:

    {"reasoning": str, "action": one of ACTIONS, "action_information": ..., "summarization": str}

`action_information` is, for `search_scene_frame`, the frame id: an int in 1..num_frames
(OWMM-Agent writes it as a bare int; a string of digits is accepted). For `nav_to_point`,
`pick` and `place` it is a box `[x1, y1, x2, y2]` in 0..1000 of the image it refers to (0,0
top-left), written either in OWMM-Agent's InternVL grounding form `"<box>[[x1, y1, x2, y2]]</box>"`
or as a plain JSON list of four numbers; x1 < x2 and y1 < y2.

`parse_reply(text)` returns a `ParsedAction` or a `ParseError` (both small frozen
dataclasses, safe in Drake abstract state). Any invalid reply (not JSON, truncated, wrong
types, out of range, unknown action, missing or extra keys) becomes a `ParseError` whose
`message` goes into the agent's history; nothing raises. A JSON object embedded in prose or a
```json fence is extracted (models often wrap their output), but everything inside it is
checked strictly.
"""
from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass

ACTIONS = ("search_scene_frame", "nav_to_point", "pick", "place")
KEYS = ("reasoning", "action", "action_information", "summarization")
NUM_FRAMES = 8
BOX_MAX = 1000
_BOX_RE = re.compile(r"^\s*<box>\s*\[\s*\[([^\[\]]*)\]\s*\]\s*</box>\s*$")


@dataclass(frozen=True, kw_only=True)
class ParsedAction:
    """A valid action."""

    # One of ACTIONS.
    action: str
    # Frame id (1-based) for search_scene_frame, else None.
    frame: int | None = None
    # Box (x1, y1, x2, y2) in 0..1000 for nav_to_point / pick / place, else None.
    box: tuple[float, float, float, float] | None = None
    reasoning: str = ""
    summarization: str = ""

    @property
    def ok(self) -> bool:
        return True

    def __deepcopy__(self, memo):  # immutable: Drake's state copies may share it
        return self

    def key(self) -> tuple:
        """Identity for dead-loop detection: action and arguments."""
        return (self.action, self.frame, self.box)

    def to_json(self) -> str:
        """The canonical OWMM-Agent form of this action."""
        if self.action == "search_scene_frame":
            info: object = self.frame
        else:
            info = "<box>[[" + ", ".join(f"{v:g}" for v in self.box) + "]]</box>"
        return json.dumps({"reasoning": self.reasoning, "action": self.action,
                           "action_information": info, "summarization": self.summarization})


@dataclass(frozen=True, kw_only=True)
class ParseError:
    """An invalid reply, described for the agent's history."""

    # Machine-readable kind: "not_json", "truncated", "not_object", "missing_key",
    # "extra_key", "wrong_type", "unknown_action", "out_of_range", "bad_box".
    kind: str
    # One line for the history, e.g. "invalid reply (out_of_range): frame id 9 not in 1..8".
    message: str
    # The first 200 characters of the raw reply.
    raw: str = ""

    @property
    def ok(self) -> bool:
        return False

    def __deepcopy__(self, memo):  # immutable: Drake's state copies may share it
        return self

    def key(self) -> tuple:
        return ("invalid", self.kind)


def _error(kind: str, detail: str, raw: str) -> ParseError:
    return ParseError(kind=kind, message=f"invalid reply ({kind}): {detail}", raw=raw[:200])


def _extract_object(text: str) -> str:
    s = text.strip()
    fence = re.match(r"^```(?:json)?\s*(.*?)\s*```$", s, flags=re.S)
    if fence:
        s = fence.group(1)
    if s.startswith("{"):
        return s
    i = s.find("{")
    return s[i:] if i >= 0 else s


def _number(v) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def parse_box(info, raw: str = "") -> tuple[float, float, float, float] | ParseError:
    """A box from OWMM's `<box>[[...]]</box>` string or a list of four numbers."""
    if isinstance(info, str):
        m = _BOX_RE.match(info)
        if not m:
            return _error("bad_box", f"expected '<box>[[x1, y1, x2, y2]]</box>', got {info[:60]!r}", raw)
        parts = [p.strip() for p in m.group(1).split(",")]
        try:
            values = [float(p) for p in parts]
        except ValueError:
            return _error("bad_box", f"box coordinates must be numbers, got {m.group(1)!r}", raw)
    elif isinstance(info, list):
        values = [_number(v) for v in info]
        if any(v is None for v in values):
            return _error("wrong_type", "box coordinates must be finite numbers", raw)
    else:
        return _error("wrong_type", f"box must be a '<box>[[...]]</box>' string or a list, got {type(info).__name__}", raw)
    if len(values) != 4:
        return _error("bad_box", f"box needs 4 coordinates, got {len(values)}", raw)
    if any(not math.isfinite(v) for v in values):
        return _error("bad_box", "box coordinates must be finite", raw)
    if any(v < 0 or v > BOX_MAX for v in values):
        return _error("out_of_range", f"box {values} outside 0..{BOX_MAX}", raw)
    x1, y1, x2, y2 = values
    if not (x1 < x2 and y1 < y2):
        return _error("bad_box", f"box {values} needs x1 < x2 and y1 < y2", raw)
    return (x1, y1, x2, y2)


def parse_reply(text, *, num_frames: int = NUM_FRAMES) -> ParsedAction | ParseError:
    """Parses one reply. Never raises."""
    try:
        return _parse(text, num_frames)
    except Exception as e:  # defensive: the contract is "never an exception"
        return _error("not_json", f"unparseable reply ({type(e).__name__})", str(text)[:200])


def _parse(text, num_frames: int) -> ParsedAction | ParseError:
    if not isinstance(text, str):
        return _error("wrong_type", f"reply must be text, got {type(text).__name__}", repr(text))
    if not text.strip():
        return _error("not_json", "empty reply", text)
    body = _extract_object(text)
    try:
        obj = json.loads(body)
    except json.JSONDecodeError as e:
        stripped = body.rstrip()
        if stripped.startswith("{") and (not stripped.endswith("}") or e.pos >= len(stripped) - 1):
            return _error("truncated", f"JSON ends early ({e.msg} at char {e.pos})", text)
        return _error("not_json", f"{e.msg} at char {e.pos}", text)
    if not isinstance(obj, dict):
        return _error("not_object", f"expected a JSON object, got {type(obj).__name__}", text)
    missing = [k for k in KEYS if k not in obj]
    if missing:
        return _error("missing_key", f"missing {', '.join(missing)}", text)
    extra = sorted(k for k in obj if k not in KEYS)
    if extra:
        return _error("extra_key", f"unexpected {', '.join(extra)}", text)
    for k in ("reasoning", "summarization", "action"):
        if not isinstance(obj[k], str):
            return _error("wrong_type", f"{k} must be a string, got {type(obj[k]).__name__}", text)
    action = obj["action"].strip()
    if action not in ACTIONS:
        return _error("unknown_action", f"{action[:40]!r} is not one of {', '.join(ACTIONS)}", text)
    info = obj["action_information"]
    if action == "search_scene_frame":
        if isinstance(info, str) and info.strip().isdigit():
            info = int(info.strip())
        if isinstance(info, bool) or not isinstance(info, int):
            if isinstance(info, float) and info.is_integer():
                info = int(info)
            else:
                return _error("wrong_type", f"frame id must be an integer, got {info!r:.40}", text)
        if not 1 <= info <= num_frames:
            return _error("out_of_range", f"frame id {info} not in 1..{num_frames}", text)
        return ParsedAction(action=action, frame=int(info), reasoning=obj["reasoning"],
                            summarization=obj["summarization"])
    box = parse_box(info, text)
    if isinstance(box, ParseError):
        return box
    return ParsedAction(action=action, box=box, reasoning=obj["reasoning"],
                        summarization=obj["summarization"])


def box_to_pixels(box, width: int, height: int) -> tuple[int, int, int, int]:
    """0..1000 box -> pixel box (u1, v1, u2, v2), clipped to the image, u2/v2 exclusive."""
    x1, y1, x2, y2 = box
    u1 = int(math.floor(x1 / BOX_MAX * width)); v1 = int(math.floor(y1 / BOX_MAX * height))
    u2 = int(math.ceil(x2 / BOX_MAX * width)); v2 = int(math.ceil(y2 / BOX_MAX * height))
    return (max(0, min(u1, width - 1)), max(0, min(v1, height - 1)),
            max(1, min(u2, width)), max(1, min(v2, height)))


def pixels_to_box(u1, v1, u2, v2, width: int, height: int) -> tuple[int, int, int, int]:
    """Pixel box (u2/v2 exclusive) -> integer 0..1000 box, as OWMM-Agent writes them."""
    x1 = int(math.floor(u1 / width * BOX_MAX)); y1 = int(math.floor(v1 / height * BOX_MAX))
    x2 = int(math.ceil(u2 / width * BOX_MAX)); y2 = int(math.ceil(v2 / height * BOX_MAX))
    x2 = max(x2, x1 + 1); y2 = max(y2, y1 + 1)
    return (max(0, x1), max(0, y1), min(BOX_MAX, x2), min(BOX_MAX, y2))


JSON_FORMAT_HINT = {
    "reasoning": "Think about the current view, the scene frames and the history, and infer the next action.",
    "action": "One of search_scene_frame, nav_to_point, pick, place.",
    "action_information": "For nav_to_point, pick or place: \"<box>[[x1, y1, x2, y2]]</box>\", a box in 0-1000 "
                          "coordinates of the image it refers to; for search_scene_frame: the frame id (1-8).",
    "summarization": "Summarize the task progress, combining this action with the history.",
}


def build_prompt(instruction: str, history: str = "", num_frames: int = NUM_FRAMES) -> str:
    """The human turn of one decision, in OWMM-Agent's layout: the scene frames as
    Image-1..Image-N, then the current head view as Image-(N+1), the task, the history and the
    JSON format. `<image>` marks where each image's tokens go (InternVL convention)."""
    frames = "\n".join(f"Image-{k}:<image>" for k in range(1, num_frames + 1))
    hist = f" Robot's history: \"{history}\"" if history else ""
    return (
        "You control a single mobile manipulator robot. You get the robot's task, "
        f"{num_frames} frames of the scene recorded on the robot's earlier tour, and one image of the "
        "robot's current view, and you output the robot's next action: \"search_scene_frame\", "
        "\"nav_to_point\", \"pick\" or \"place\".\n"
        f"Frames of the scene from the robot's tour:\n{frames}\n"
        "If the target is not in the current view, choose the frame that shows where the robot must go "
        "and output \"search_scene_frame\" with its id; the next nav_to_point box then refers to that frame.\n"
        f"The robot's current view is Image-{num_frames + 1}:<image>. If you can see where to navigate, "
        "what to pick or where to place, output the action with a box.\n"
        "Explain your choice and summarize the progress together with the history.\n"
        f"Robot's task: {instruction}{hist} Answer in pure JSON of this form: {json.dumps(JSON_FORMAT_HINT)}")
