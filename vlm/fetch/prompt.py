"""The prompt a real VLM backend (vlm/fetch/hf_agent.py, vlm/fetch/openai_agent.py) gets for
one decision: text with nine `<image>` markers and the nine images they stand for.

Images, in prompt order: Image-1 .. Image-8 are `observation.frames` in their id order, Image-9
is the head camera's current view `observation.rgb`; each is resized (PIL, bicubic) to
image_size x image_size RGB (512 x 512 like OWMM-Agent). The depth is not shown to the model
(OWMM-Agent's prompt has none; the dispatcher grounds boxes with it).

Text: by default `owmm_schema.build_prompt(instruction, observation.history_text())`, the
released OWMM-Agent layout. A fine-tuned checkpoint answers best in the wording it was trained
on, so a template file can replace it. Template format (UTF-8 plain text):

    Image-1: <image>
    ...                                  (exactly NUM_IMAGES = 9 `<image>` markers in all: the
    Image-9: <image>                      first eight are the scene frames, the ninth the view)
    Task: {instruction}
    History: {history}
    Answer in JSON: {"reasoning": "...", "action": "...", ...}

- `{instruction}` (required) becomes the task instruction, `{history}` (optional; without it
  the model never sees its history, which is logged as a warning) the history line
  (`Observation.history_text()`, "" at the first decision).
- A placeholder is a brace pair around a bare name (`{name}`, letters, digits, `_`); any
  other name in that form is an unknown placeholder and an error. Every other brace is
  literal text, so JSON can be written as it is (`{"action": "pick"}`, nested objects too).
- To write a placeholder-like text literally, double its braces: `{{instruction}}` gives the
  text `{instruction}`. (Only this doubled-name form collapses; `{{` elsewhere stays `{{`.)
- The markers are literal `<image>`; no other image syntax is recognised.
An unreadable file, one without `{instruction}`, with an unknown placeholder or with another
number of `<image>` markers is a one-line UserError naming the file.

An `<image>` written inside the instruction or the history (the model's own summaries end up
there) is replaced with "[image]" before it is put into the prompt, so the markers always
stay nine.

`split_prompt(text)` cuts a prompt at its markers into text pieces; `interleave(text, images)`
gives the chat-message content order: [("text", str) | ("image", image), ...] (empty text
pieces dropped).
"""
from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.errors import UserError
from vlm.fetch.observation import Observation
from vlm.fetch.owmm_schema import NUM_FRAMES, build_prompt

log = logging.getLogger(__name__)

IMAGE_MARKER = "<image>"
NUM_IMAGES = NUM_FRAMES + 1
DEFAULT_IMAGE_SIZE = 512
PLACEHOLDERS = ("instruction", "history")
# `{{name}}` (a literal `{name}`) first, then the placeholder `{name}`.
_FIELD_RE = re.compile(r"\{\{([A-Za-z_][A-Za-z0-9_]*)\}\}|\{([A-Za-z_][A-Za-z0-9_]*)\}")


def _safe_text(s: str) -> str:
    """Text put into a prompt: an `<image>` in it would add a marker."""
    return str(s).replace(IMAGE_MARKER, "[image]")


@dataclass(frozen=True)
class Template:
    """A validated prompt template (see the module docstring for the format)."""

    path: str
    text: str

    def render(self, *, instruction: str, history: str) -> str:
        values = {"instruction": _safe_text(instruction), "history": _safe_text(history)}

        def field(m: re.Match) -> str:
            return "{" + m.group(1) + "}" if m.group(1) is not None else values[m.group(2)]

        return _FIELD_RE.sub(field, self.text)


def load_template(path: str | Path) -> Template:
    """Reads and checks a template file; a one-line UserError naming the file otherwise."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        reason = e.strerror if isinstance(e, OSError) and e.strerror else type(e).__name__
        raise UserError(f"{p}: cannot read the prompt template ({reason})") from None
    names = [m.group(2) for m in _FIELD_RE.finditer(text) if m.group(2) is not None]
    unknown = sorted({n for n in names if n not in PLACEHOLDERS})
    if unknown:
        raise UserError(f"{p}: prompt template: unknown placeholder {{{unknown[0]}}} (known: "
                        + ", ".join("{" + n + "}" for n in PLACEHOLDERS)
                        + "; write {{name}} for a literal {name})")
    if "instruction" not in names:
        raise UserError(f"{p}: prompt template has no {{instruction}} placeholder")
    markers = text.count(IMAGE_MARKER)
    if markers != NUM_IMAGES:
        raise UserError(f"{p}: prompt template has {markers} {IMAGE_MARKER} markers, needs exactly "
                        f"{NUM_IMAGES} (Image-1..{NUM_FRAMES} scene frames, Image-{NUM_IMAGES} current view)")
    if "history" not in names:
        log.warning("%s: prompt template has no {history} placeholder: the model will not see its history", p)
    return Template(path=str(p), text=text)


def resize_rgb(rgb, size: int):
    """A PIL RGB image of size x size from an (H, W, 3|4) or (H, W) uint8 array."""
    from PIL import Image

    a = np.asarray(rgb)
    if a.ndim == 2:
        a = np.repeat(a[:, :, None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] not in (3, 4) or a.dtype != np.uint8:
        raise ValueError(f"image must be H x W x 3 uint8, got shape {a.shape} {a.dtype}")
    image = Image.fromarray(np.ascontiguousarray(a[:, :, :3]))
    if image.size != (size, size):
        image = image.resize((size, size), Image.Resampling.BICUBIC)
    return image


@dataclass(frozen=True)
class Prompt:
    """One decision's prompt: text with NUM_IMAGES `<image>` markers, and the images (PIL,
    RGB, image_size x image_size) in marker order."""

    text: str
    images: tuple

    def segments(self) -> list[tuple[str, object]]:
        return interleave(self.text, self.images)


class PromptBuilder:
    """Observation -> Prompt, with the default OWMM-Agent text or a template file."""

    def __init__(self, *, template: str | Path | None = None, image_size: int = DEFAULT_IMAGE_SIZE):
        self.template = load_template(template) if template else None
        self.image_size = int(image_size)
        if self.image_size < 1:
            raise UserError(f"image_size must be at least 1, got {image_size}")

    def text(self, observation: Observation) -> str:
        history = observation.history_text()
        if self.template is not None:
            return self.template.render(instruction=observation.instruction, history=history)
        return build_prompt(_safe_text(observation.instruction), _safe_text(history))

    def images(self, observation: Observation) -> tuple:
        frames = observation.frames
        if len(frames) != NUM_FRAMES:
            raise ValueError(f"the observation has {len(frames)} scene frames, the prompt needs {NUM_FRAMES}")
        return tuple(resize_rgb(f.rgb, self.image_size) for f in frames) + (
            resize_rgb(observation.rgb, self.image_size),)

    def build(self, observation: Observation) -> Prompt:
        return Prompt(text=self.text(observation), images=self.images(observation))


def split_prompt(text: str) -> list[str]:
    """The text pieces around the `<image>` markers: one more than there are markers."""
    return text.split(IMAGE_MARKER)


def interleave(text: str, images) -> list[tuple[str, object]]:
    """[("text", piece) | ("image", image), ...] in prompt order, empty pieces dropped; a
    ValueError when the number of markers is not the number of images."""
    pieces = split_prompt(text)
    images = list(images)
    if len(pieces) - 1 != len(images):
        raise ValueError(f"the prompt has {len(pieces) - 1} {IMAGE_MARKER} markers for {len(images)} images")
    out: list[tuple[str, object]] = []
    for i, piece in enumerate(pieces):
        if piece:
            out.append(("text", piece))
        if i < len(images):
            out.append(("image", images[i]))
    return out
