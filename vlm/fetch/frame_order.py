"""Per-sample scene-frame order of the Fetch decision data (OWMM-Agent shuffles the scene
frames of every sample, so that a model cannot learn "the start receptacle is Image-1").

The rule (`sample_permutation`, `shuffle_sample`):

- Sample `step` of episode `seed` gets the permutation
  `perm = numpy.random.default_rng([seed, 10, step]).permutation(8)` (0-based): the sample's
  Image-k is the episode's scene frame `perm[k-1] + 1`. The head view stays Image-9.
- Every frame id in the sample is renamed from the episode's id j to the sample's id
  `new(j) = inv[j-1] + 1`, `inv` the inverse permutation, consistently: the gold reply's
  `action_information` of a `search_scene_frame` (and the sample's `frame`), `box_image`
  when the box refers to a scene frame, and in every text (history lines, outcomes,
  summaries, the history line of the prompt, the reply's reasoning and summarization) each
  `Image-j`, `scene frame j` and `search_scene_frame(j)` with j in 1..8. Other numbers (step
  numbers, box coordinates, Image-9, an out-of-range frame id in an error) stay as they are.
- The reply is re-serialised with json.dumps in its own key order (the expert's replies are
  json.dumps output, so only the renamed ids change).
"""
from __future__ import annotations

import json
import re

import numpy as np

NUM_FRAMES = 8
PERMUTATION_STREAM = 10  # the rng stream of the frame order ([seed, 10, step])
_FRAME_REF = re.compile(r"(Image-|scene frame |search_scene_frame\()(\d+)")


def sample_permutation(seed: int, step: int, num_frames: int = NUM_FRAMES) -> list[int]:
    """The sample's frame order: its Image-k is the episode's frame perm[k-1] + 1."""
    return [int(v) for v in np.random.default_rng([int(seed), PERMUTATION_STREAM, int(step)]).permutation(num_frames)]


def renaming(perm) -> dict[int, int]:
    """Episode frame id (1-based) -> the sample's frame id."""
    return {int(j) + 1: k + 1 for k, j in enumerate(perm)}


def rename_text(text: str, new: dict[int, int]) -> str:
    def sub(m):
        j = int(m.group(2))
        return m.group(1) + str(new[j]) if j in new else m.group(0)

    return _FRAME_REF.sub(sub, text)


def rename_reply(reply: str, new: dict[int, int]) -> str:
    """The gold reply with its frame ids renamed (an unparsable reply: its text only)."""
    try:
        d = json.loads(reply)
    except ValueError:
        return rename_text(reply, new)
    if not isinstance(d, dict):
        return rename_text(reply, new)
    for key in ("reasoning", "summarization"):
        if isinstance(d.get(key), str):
            d[key] = rename_text(d[key], new)
    info = d.get("action_information")
    if d.get("action") == "search_scene_frame" and isinstance(info, int) and info in new:
        d["action_information"] = new[info]
    elif isinstance(info, str):
        d["action_information"] = rename_text(info, new)
    return json.dumps(d)


def shuffle_sample(meta: dict, perm) -> dict:
    """A sample's fields (vlm/fetch/dataset.py: step, instruction, outcomes, summaries,
    history, reply, action, frame, box, box_image) in the frame order `perm`."""
    new = renaming(perm)
    out = dict(meta)
    out["outcomes"] = [rename_text(t, new) for t in meta.get("outcomes", ())]
    out["summaries"] = [rename_text(t, new) for t in meta.get("summaries", ())]
    out["history"] = rename_text(meta.get("history", ""), new)
    out["reply"] = rename_reply(meta.get("reply", ""), new)
    if meta.get("frame"):
        out["frame"] = new.get(int(meta["frame"]), int(meta["frame"]))
    if meta.get("box_image", -1) > 0:
        out["box_image"] = new[int(meta["box_image"])]
    return out
