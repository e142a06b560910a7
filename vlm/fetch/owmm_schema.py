"""The OWMM-Agent action schema and a strict parser that never raises.

A reply is one JSON object with exactly the keys of OWMM-Agent's released format:

    {"reasoning": str, "action": one of ACTIONS, "action_information": ..., "summarization": str}

`action_information` is, for `search_scene_frame`, the frame id: an int in 1..num_frames
(OWMM-Agent writes it as a bare int; a string of ASCII digits is accepted). For `nav_to_point`,
`pick` and `place` it is a box `[x1, y1, x2, y2]` in 0..1000 of the image it refers to (0,0
top-left), written either in OWMM-Agent's InternVL grounding form `"<box>[[x1, y1, x2, y2]]</box>"`
or as a plain JSON list of four numbers; x1 < x2 and y1 < y2.

`parse_reply(text)` returns a `ParsedAction` or a `ParseError` (both small frozen
dataclasses, safe in Drake abstract state). Whatever the input (any object, any text), nothing
raises: every invalid reply becomes a `ParseError` whose `kind` (one of ERROR_KINDS) says what
is wrong and whose `message` goes into the agent's history. A JSON object embedded in prose or a
```json fence is extracted (models often wrap their output), but everything inside it is
checked strictly: no repeated keys (anywhere), no NaN / Infinity, numbers only in ASCII digits
and within a double's range, nesting at most MAX_DEPTH deep, replies at most MAX_REPLY_CHARS.

`ParsedAction.to_json()` is lossless: `parse_reply(a.to_json()) == a` for every valid action
(whose JSON fits in MAX_REPLY_CHARS).
"""
from __future__ import annotations

import json
import math
import operator
import re
from dataclasses import dataclass

ACTIONS = ("search_scene_frame", "nav_to_point", "pick", "place")
KEYS = ("reasoning", "action", "action_information", "summarization")
NUM_FRAMES = 8
BOX_MAX = 1000
# Longest reply accepted [characters]; OWMM-Agent replies are a few hundred characters.
MAX_REPLY_CHARS = 100_000
# Deepest nesting of JSON arrays / objects accepted (a valid reply has 2: object > box list).
MAX_DEPTH = 16

# `kind` of a ParseError -> when it is reported. The checks run in this order and the first
# failing one wins (duplicate_key / non_finite / non_ascii_digit / not_json / truncated come from
# decoding the JSON: the first problem in the text wins among them).
ERROR_KINDS = {
    "wrong_type": "the reply is not a str (None, bytes, any other object); or, later, a field has "
                  "the wrong JSON type: reasoning / action / summarization not a string, frame id "
                  "not an integer, box neither a '<box>' string nor a list, a box coordinate not a "
                  "number (booleans are not numbers)",
    "too_large": "the reply is longer than MAX_REPLY_CHARS characters",
    "not_json": "empty, no JSON in it, a JSON syntax error, or a second JSON value right after the object",
    "too_deep": "arrays / objects nested deeper than MAX_DEPTH",
    "duplicate_key": "a key repeated in any object of the reply",
    "non_finite": "NaN / Infinity / -Infinity, or a number too large for a double (1e400, a "
                  "400-digit integer), in the JSON or in the '<box>' string (also nan / inf there)",
    "non_ascii_digit": "a number written with non-ASCII digits (Arabic-Indic, full-width, "
                       "superscript, ...): bare in the JSON, in the '<box>' string or in a frame id string",
    "truncated": "the JSON ends early: the end of the reply is reached inside the object",
    "not_object": "the JSON value is not an object",
    "missing_key": "one of KEYS is missing",
    "extra_key": "a key not in KEYS",
    "unknown_action": "action is not one of ACTIONS",
    "out_of_range": "frame id not in 1..num_frames, or a box coordinate outside 0..BOX_MAX",
    "bad_box": "a box that is not '<box>[[x1, y1, x2, y2]]</box>' or not four coordinates, a "
               "coordinate in the '<box>' string that is not a decimal number, or not x1 < x2 "
               "and y1 < y2",
    "internal_error": "the defensive catch-all: a parser bug, never expected",
}
_BOX_RE = re.compile(r"^\s*<box>\s*\[\s*\[([^\[\]]*)\]\s*\]\s*</box>\s*$")
# A coordinate inside the '<box>' string: a decimal number in ASCII digits (no '_', no inf / nan).
_COORD_RE = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_FRAME_RE = re.compile(r"[0-9]+")
# Tokens for the nesting pre-scan: a JSON string (possibly unterminated) or a bracket.
_TOKEN_RE = re.compile(r'"(?:[^"\\]|\\.)*+"?|[\[\]{}]', re.DOTALL)
# What may be left where the decoder stopped when a reply is cut inside a literal or number.
_PARTIAL_TOKENS = frozenset({w[:i] for w in ("true", "false", "null", "NaN", "Infinity", "-Infinity")
                             for i in range(1, len(w))} | {"-", ".", "e", "E", "e+", "e-", "E+", "E-"})
# (the decoder reports an escape that ends the text as invalid, even when complete)
_PARTIAL_ESCAPE_RE = re.compile(r"u[0-9a-fA-F]{0,4}")
_NON_FINITE_WORDS = frozenset({"nan", "inf", "infinity"})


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
        """The canonical OWMM-Agent form of this action, lossless: parse_reply(a.to_json()) == a.

        Box coordinates are written as integers when integral and otherwise as the shortest
        decimal that reads back as the same double (repr)."""
        if self.action == "search_scene_frame":
            info: object = int(self.frame)
        else:
            info = "<box>[[" + ", ".join(_format_coord(v) for v in self.box) + "]]</box>"
        return json.dumps({"reasoning": self.reasoning, "action": self.action,
                           "action_information": info, "summarization": self.summarization})


def _format_coord(v) -> str:
    f = float(v)
    if not math.isfinite(f):
        raise ValueError(f"box coordinate {v!r} is not finite")
    return str(int(f)) if f.is_integer() else float.__repr__(f)


@dataclass(frozen=True, kw_only=True)
class ParseError:
    """An invalid reply, described for the agent's history."""

    # Machine-readable kind, one of ERROR_KINDS ("not_json", "truncated", "not_object",
    # "missing_key", "extra_key", "wrong_type", "unknown_action", "out_of_range", "bad_box",
    # "duplicate_key", "non_finite", "non_ascii_digit", "too_deep", "too_large", "internal_error").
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


class _Reject(Exception):
    """Raised by the JSON hooks; becomes a ParseError of `kind`."""

    def __init__(self, kind: str, detail: str):
        super().__init__(detail)
        self.kind, self.detail = kind, detail


def _error(kind: str, detail: str, raw) -> ParseError:
    return ParseError(kind=kind, message=f"invalid reply ({kind}): {detail}",
                      raw=raw[:200] if type(raw) is str else _safe_repr(raw))


def _safe_repr(x, n: int = 200) -> str:
    """repr(x)[:n] that never raises (custom __repr__, ints beyond the str conversion limit)."""
    try:
        if isinstance(x, (str, bytes, bytearray)):
            x = x[: n + 2]
        r = repr(x)
        return r[:n] if type(r) is str else f"<{type(x).__name__}>"
    except Exception:  # noqa: BLE001 - any __repr__ may raise
        return f"<{type(x).__name__}>"


def _clip(s: str, n: int = 60) -> str:
    return s if len(s) <= n else s[:n] + "..."


def _non_ascii_digit(s: str) -> bool:
    return any(c.isdigit() and not ("0" <= c <= "9") for c in s)


# -- JSON decoding ------------------------------------------------------------------------------
def _float(s: str) -> float:
    f = float(s)  # s is an ASCII JSON number: json's scanner only matches [0-9]
    if not math.isfinite(f):
        raise _Reject("non_finite", f"number {_clip(s, 24)} is too large for a double")
    return f


def _int(s: str) -> int:
    if not math.isfinite(float(s)):  # float() has no digit limit and overflows to inf
        raise _Reject("non_finite", f"integer {_clip(s, 24)} ({len(s.lstrip('-'))} digits) is too large for a double")
    return int(s)  # at most 309 digits here: below the int/str conversion limit


def _constant(s: str):
    raise _Reject("non_finite", f"{s} is not a JSON number")


def _object(pairs: list) -> dict:
    obj = {}
    for k, v in pairs:
        if k in obj:
            raise _Reject("duplicate_key", f"key {_clip(k, 40)!r} appears more than once")
        obj[k] = v
    return obj


_DECODER = json.JSONDecoder(parse_float=_float, parse_int=_int, parse_constant=_constant,
                            object_pairs_hook=_object, strict=True)


def _extract_object(text: str) -> str:
    """The JSON part of a reply: a ```json fence removed, then from the first '{' on (unless
    the reply is a JSON array or string)."""
    s = text.strip()
    if len(s) >= 6 and s.startswith("```") and s.endswith("```"):
        s = s[3:-3]
        if s[:4].lower() == "json":
            s = s[4:]
        s = s.strip()
    if s[:1] in ('[', '"'):  # a JSON array or string, not prose: decoded whole (not_object)
        return s
    i = s.find("{")
    return s[i:] if i > 0 else s


def _depth(body: str) -> int:
    """Nesting depth of the first JSON value in body (brackets inside strings ignored); stops
    as soon as it exceeds MAX_DEPTH, so json's recursive scanner never goes deeper."""
    depth = deepest = 0
    for m in _TOKEN_RE.finditer(body):
        c = body[m.start()]
        if c == '"':
            continue
        if c in "[{":
            depth += 1
            if depth > deepest:
                deepest = depth
                if deepest > MAX_DEPTH:
                    return deepest
        else:
            depth -= 1
            if depth <= 0:
                return deepest
    return deepest


def _ends_early(e: json.JSONDecodeError, body: str) -> bool:
    """Whether the decoder failed because the text ended: inside a string, or after a partial
    token ('-', '1.', '1e', 'tr', 'Infin', a partial \\u escape) or nothing at all."""
    rest = body[e.pos:]
    return (e.msg.startswith("Unterminated string") or rest == "" or rest in _PARTIAL_TOKENS
            or (e.msg.startswith("Invalid \\uXXXX") and _PARTIAL_ESCAPE_RE.fullmatch(rest) is not None))


def _decode(text: str):
    """The reply's JSON value, or a ParseError."""
    body = _extract_object(text)
    if _depth(body) > MAX_DEPTH:
        return _error("too_deep", f"arrays / objects nested deeper than {MAX_DEPTH}", text)
    try:
        obj, end = _DECODER.raw_decode(body)
    except _Reject as r:
        return _error(r.kind, r.detail, text)
    except RecursionError:  # not expected after _depth, kept as a guard
        return _error("too_deep", f"arrays / objects nested deeper than {MAX_DEPTH}", text)
    except json.JSONDecodeError as e:
        if 0 <= e.pos < len(body) and _non_ascii_digit(body[e.pos]):
            return _error("non_ascii_digit", f"numbers must use ASCII digits 0-9, got {body[e.pos]!r} "
                                             f"at char {e.pos}", text)
        if body.startswith("{") and _ends_early(e, body):
            return _error("truncated", f"JSON ends early ({e.msg}, char {e.pos})", text)
        return _error("not_json", f"{e.msg} (char {e.pos})", text)
    if body[end:].lstrip()[:1] in ("{", "["):
        return _error("not_json", f"more than one JSON value (another one at char {end})", text)
    return obj


# -- fields -------------------------------------------------------------------------------------
def _number(v):
    """A finite float, "nan" for a non-finite / overflowing number, None for a non-number."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    try:
        f = float(v)
    except (OverflowError, ValueError, TypeError):
        return "nan"
    return f if math.isfinite(f) else "nan"


def _box_from_text(inner: str, raw):
    values = []
    for part in inner.split(","):
        p = part.strip()
        if _COORD_RE.fullmatch(p):
            f = float(p)
            if not math.isfinite(f):
                return _error("non_finite", f"box coordinate {_clip(p, 24)} is too large for a double", raw)
            values.append(f)
        elif p.lstrip("+-").lower() in _NON_FINITE_WORDS:
            return _error("non_finite", f"box coordinate {p!r} is not a finite number", raw)
        elif _non_ascii_digit(p):
            return _error("non_ascii_digit", f"box coordinates must use ASCII digits 0-9, got {_clip(p, 24)!r}", raw)
        else:
            return _error("bad_box", f"box coordinates must be numbers, got {_clip(inner)!r}", raw)
    return values


def parse_box(info, raw="") -> tuple[float, float, float, float] | ParseError:
    """A box from OWMM's `<box>[[...]]</box>` string or a list of four numbers. Never raises."""
    try:
        return _parse_box(info, raw)
    except Exception as e:  # noqa: BLE001 - defensive: arbitrary Python objects may be passed in
        return _error("internal_error", f"box check failed ({type(e).__name__})", raw)


def _parse_box(info, raw) -> tuple[float, float, float, float] | ParseError:
    if isinstance(info, str):
        m = _BOX_RE.match(info)
        if not m:
            return _error("bad_box", f"expected '<box>[[x1, y1, x2, y2]]</box>', got {_clip(info)!r}", raw)
        values = _box_from_text(m.group(1), raw)
        if isinstance(values, ParseError):
            return values
    elif isinstance(info, (list, tuple)):
        values = [_number(v) for v in info]
        if any(v is None for v in values):
            return _error("wrong_type", "box coordinates must be numbers", raw)
        if any(v == "nan" for v in values):
            return _error("non_finite", "box coordinates must be finite numbers", raw)
    else:
        return _error("wrong_type",
                      f"box must be a '<box>[[...]]</box>' string or a list, got {type(info).__name__}", raw)
    if len(values) != 4:
        return _error("bad_box", f"box needs 4 coordinates, got {len(values)}", raw)
    if any(v < 0 or v > BOX_MAX for v in values):
        return _error("out_of_range", f"box [{', '.join(_clip(f'{v:g}', 12) for v in values)}] "
                                      f"outside 0..{BOX_MAX}", raw)
    x1, y1, x2, y2 = values
    if not (x1 < x2 and y1 < y2):
        return _error("bad_box", f"box [{', '.join(f'{v:g}' for v in values)}] needs x1 < x2 and y1 < y2", raw)
    return (x1, y1, x2, y2)


def _frame(info, num_frames: int, raw) -> int | ParseError:
    if isinstance(info, str):
        s = info.strip()
        if _FRAME_RE.fullmatch(s):
            if len(s.lstrip("0")) > 18:
                return _error("out_of_range", f"frame id {_clip(s, 24)} not in 1..{num_frames}", raw)
            info = int(s)
        elif _non_ascii_digit(s):
            return _error("non_ascii_digit", f"frame id must use ASCII digits 0-9, got {_clip(s, 24)!r}", raw)
        else:
            return _error("wrong_type", f"frame id must be an integer, got {_clip(repr(info), 40)}", raw)
    if isinstance(info, float) and info.is_integer():  # finite: the decoder rejects the rest
        info = int(info)
    if isinstance(info, bool) or not isinstance(info, int):
        return _error("wrong_type", f"frame id must be an integer, got {_clip(_safe_repr(info), 40)}", raw)
    if not 1 <= info <= num_frames:
        return _error("out_of_range", f"frame id {_clip(str(info), 24)} not in 1..{num_frames}", raw)
    return info


# -- the reply ----------------------------------------------------------------------------------
def parse_reply(text, *, num_frames: int = NUM_FRAMES) -> ParsedAction | ParseError:
    """Parses one reply. Never raises: any input gives a ParsedAction or a ParseError."""
    try:
        return _parse(text, num_frames)
    except Exception as e:  # noqa: BLE001 - defensive: the contract is "never an exception"; a bug if reached
        return _error("internal_error", f"parser failed ({type(e).__name__})", text)


def _parse(text, num_frames: int) -> ParsedAction | ParseError:
    if not isinstance(text, str):
        return _error("wrong_type", f"reply must be text, got {type(text).__name__}", text)
    text = str.__str__(text)  # a plain str, whatever a subclass overrides
    if len(text) > MAX_REPLY_CHARS:
        return _error("too_large", f"reply has {len(text)} characters, more than {MAX_REPLY_CHARS}", text)
    if not text.strip():
        return _error("not_json", "empty reply", text)
    obj = _decode(text)
    if isinstance(obj, ParseError):
        return obj
    if not isinstance(obj, dict):
        return _error("not_object", f"expected a JSON object, got {type(obj).__name__}", text)
    missing = [k for k in KEYS if k not in obj]
    if missing:
        return _error("missing_key", f"missing {', '.join(missing)}", text)
    extra = sorted(k for k in obj if k not in KEYS)
    if extra:
        return _error("extra_key", f"unexpected {_clip(', '.join(_clip(repr(k), 30) for k in extra[:5]))}", text)
    for k in ("reasoning", "summarization", "action"):
        if not isinstance(obj[k], str):
            return _error("wrong_type", f"{k} must be a string, got {type(obj[k]).__name__}", text)
    action = obj["action"].strip()
    if action not in ACTIONS:
        return _error("unknown_action", f"{_clip(action, 40)!r} is not one of {', '.join(ACTIONS)}", text)
    info = obj["action_information"]
    if action == "search_scene_frame":
        frame = _frame(info, num_frames, text)
        if isinstance(frame, ParseError):
            return frame
        return ParsedAction(action=action, frame=frame, reasoning=obj["reasoning"],
                            summarization=obj["summarization"])
    box = parse_box(info, text)
    if isinstance(box, ParseError):
        return box
    return ParsedAction(action=action, box=box, reasoning=obj["reasoning"],
                        summarization=obj["summarization"])


# -- pixels -------------------------------------------------------------------------------------
def _integers(a, b) -> tuple[int, int] | None:
    try:  # Python and NumPy integers: exact arithmetic
        return operator.index(a), operator.index(b)
    except TypeError:
        return None


def _floor_div(a, b) -> int:
    """floor(a / b); exact for integers."""
    ints = _integers(a, b)
    return ints[0] // ints[1] if ints else math.floor(a / b)


def _ceil_div(a, b) -> int:
    """ceil(a / b); exact for integers."""
    ints = _integers(a, b)
    return -((-ints[0]) // ints[1]) if ints else math.ceil(a / b)


def box_to_pixels(box, width: int, height: int) -> tuple[int, int, int, int]:
    """0..1000 box -> pixel box (u1, v1, u2, v2), clipped to the image, u2/v2 exclusive;
    never empty: 0 <= u1 < u2 <= width and 0 <= v1 < v2 <= height."""
    x1, y1, x2, y2 = (float(v) for v in box)
    u1 = math.floor(x1 / BOX_MAX * width)
    v1 = math.floor(y1 / BOX_MAX * height)
    u2 = math.ceil(x2 / BOX_MAX * width)
    v2 = math.ceil(y2 / BOX_MAX * height)
    u1 = max(0, min(u1, width - 1))
    v1 = max(0, min(v1, height - 1))
    return (u1, v1, max(u1 + 1, min(u2, width)), max(v1 + 1, min(v2, height)))


def pixels_to_box(u1, v1, u2, v2, width: int, height: int) -> tuple[int, int, int, int]:
    """Pixel box (u2/v2 exclusive) -> integer 0..1000 box, as OWMM-Agent writes them; always a
    valid box (0 <= x1 < x2 <= 1000, 0 <= y1 < y2 <= 1000), whatever the pixels (clipped)."""
    x1 = _floor_div(u1 * BOX_MAX, width)
    y1 = _floor_div(v1 * BOX_MAX, height)
    x2 = _ceil_div(u2 * BOX_MAX, width)
    y2 = _ceil_div(v2 * BOX_MAX, height)
    x1 = max(0, min(x1, BOX_MAX - 1))
    y1 = max(0, min(y1, BOX_MAX - 1))
    return (x1, y1, max(x1 + 1, min(x2, BOX_MAX)), max(y1 + 1, min(y2, BOX_MAX)))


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
