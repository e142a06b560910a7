"""What a Fetch agent sees and how it answers.

Two interfaces, kept apart on purpose:

- `Policy.decide(observation: Observation) -> str`: learned and external agents (the
  embedded network, a transformers VLM, an OpenAI-compatible server, replay). An
  `Observation` holds exactly what OWMM-Agent's model sees: the instruction, the eight scene
  frames' RGB, the head camera's RGB-D and the text history (the outcomes of the previous
  actions and the agent's own previous summarizations). No label image, no plant state, no
  camera poses, no scene-frame depth (the dispatcher grounds boxes with those itself). Its
  arrays are read-only copies.
- `PrivilegedPolicy.decide_privileged(obs: PrivilegedObservation) -> str`: the scripted
  expert (skills/fetch/expert.py), which reads the ground truth: label images, the plant's
  state, the camera pose, the full pose graph and the dispatcher's status.

systems/fetch/agent.py (OwmmAgent) builds a `PrivilegedObservation` (and evaluates the
label and world-state inputs) only for a policy that has `decide_privileged`; any other
policy gets the `Observation` alone. The reply is OWMM-Agent's JSON either way
(vlm/fetch/owmm_schema.parse_reply).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from skills.fetch.pose_graph import PoseGraph
from skills.fetch.types import DispatchStatus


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


@dataclass(frozen=True, kw_only=True, eq=False)
class PrivilegedObservation:
    """The ground truth around one decision: for the scripted expert and the recorders
    (diagrams/fetch/run.py), never for a learned agent."""

    observation: Observation
    time: float
    # Head camera labels (H, W) (None when the policy is not privileged: not rendered) and
    # pose X_WC (4x4).
    label: np.ndarray | None
    X_WC: np.ndarray
    robot_q: np.ndarray
    # The plant's full state (None when the policy is not privileged).
    world_state: np.ndarray | None
    # The scene frames with depth, labels and camera poses.
    pose_graph: PoseGraph
    status: DispatchStatus

    # Shorthands for what the agent also sees.
    @property
    def step(self) -> int:
        return self.observation.step

    @property
    def instruction(self) -> str:
        return self.observation.instruction

    @property
    def rgb(self) -> np.ndarray:
        return self.observation.rgb

    @property
    def depth(self) -> np.ndarray:
        return self.observation.depth


@runtime_checkable
class Policy(Protocol):
    def decide(self, observation: Observation) -> str:
        ...


@runtime_checkable
class PrivilegedPolicy(Protocol):
    def decide_privileged(self, obs: PrivilegedObservation) -> str:
        ...


def is_privileged(policy) -> bool:
    return callable(getattr(policy, "decide_privileged", None))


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
