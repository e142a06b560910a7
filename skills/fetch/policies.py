"""What a Fetch agent sees and how it answers (the privileged half; the Observation and the
Policy protocol are in vlm/fetch/observation.py, below this floor, so that the VLM backends
can use them).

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
from vlm.fetch.observation import FrameView, Observation, Policy, make_observation

__all__ = ["FrameView", "Observation", "Policy", "PrivilegedObservation", "PrivilegedPolicy", "is_privileged",
           "make_observation"]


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
class PrivilegedPolicy(Protocol):
    def decide_privileged(self, obs: PrivilegedObservation) -> str:
        ...


def is_privileged(policy) -> bool:
    return callable(getattr(policy, "decide_privileged", None))
