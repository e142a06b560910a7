"""What a learned or external Fetch agent sees (OWMM-Agent's inputs) and the interface it
answers through.

`Observation`: the instruction, the eight scene frames' RGB, the head camera's RGB-D and the
text history (the outcomes of the previous actions and the agent's own previous
summarizations); read-only copies. No label image, no plant state, no camera poses, no
scene-frame depth (the dispatcher grounds boxes with those itself). A `Policy` is any object
with `decide(observation) -> str` (a reply in OWMM-Agent's JSON) and a `name`. The scripted
expert's privileged interface is in skills/fetch/policies.py.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


def _frozen(a) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, kw_only=True, eq=False)
class FrameView:
    """What the agent sees of one pre-mapped scene frame: its id (Image-k) and its RGB."""

    index: int
    rgb: np.ndarray  # (H, W, 3) uint8, read-only


@dataclass(frozen=True, kw_only=True, eq=False)
class Observation:
    """Everything a learned or external policy may look at for one decision."""

    # Decision number, 1-based.
    step: int
    instruction: str
    # The scene frames in their id order (Image-1 .. Image-8).
    frames: tuple[FrameView, ...]
    # Head camera: RGB (H, W, 3) uint8 and depth (H, W) float32 [m] (inf where nothing).
    rgb: np.ndarray
    depth: np.ndarray
    # One line per finished action, oldest first ("Step k: ACTION -> OUTCOME").
    outcomes: tuple[str, ...] = ()
    # The agent's own summarization of each previous decision, oldest first ("" for an
    # invalid reply).
    summaries: tuple[str, ...] = ()

    def history_text(self) -> str:
        """The history line of OWMM-Agent's prompt: the last summarization and the last
        action's outcome ("" at the first decision)."""
        last_summary = self.summaries[-1] if self.summaries else ""
        last_outcome = self.outcomes[-1] if self.outcomes else ""
        return " ".join(s for s in (last_summary, last_outcome) if s)


def make_observation(*, step: int, instruction: str, frames, rgb, depth, outcomes=(), summaries=()) -> Observation:
    """An Observation with read-only copies of its arrays. `frames`: objects with `index` and
    `rgb` (pose-graph SceneFrames or FrameViews); only those two are kept."""
    return Observation(step=int(step), instruction=str(instruction),
                       frames=tuple(FrameView(index=int(f.index), rgb=_frozen(f.rgb)) for f in frames),
                       rgb=_frozen(rgb), depth=_frozen(depth), outcomes=tuple(outcomes), summaries=tuple(summaries))


@runtime_checkable
class Policy(Protocol):
    name: str

    def decide(self, observation: Observation) -> str:
        ...


class ReplayPolicy:
    """Replies from a list, in order; "" once the list is exhausted (an invalid reply)."""

    name = "replay"

    def __init__(self, replies):
        self._replies = list(replies)
        self._i = 0

    def decide(self, observation: Observation) -> str:
        r = self._replies[self._i] if self._i < len(self._replies) else ""
        self._i += 1
        return r
