"""What a Fetch agent sees and how it answers: the Observation (instruction, the eight scene
frames, the head RGB-D, the history; exactly what the paper's model sees) and the policy
interface. A policy is any object with `decide(observation: Observation) -> str` (a reply
in OWMM-Agent's JSON). The scripted expert (skills/fetch/expert.py) and the replay policy
below are two; a VLM backend is a third. systems/fetch/agent.py (OwmmAgent) calls them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skills.fetch.pose_graph import PoseGraph
from skills.fetch.types import DispatchStatus


@dataclass(frozen=True, kw_only=True, eq=False)
class Observation:
    """Everything a policy may look at for one decision (held only during the call)."""

    step: int
    time: float
    instruction: str
    # Head camera: RGB (H, W, 3) uint8, depth (H, W) [m], labels (H, W) (ground truth; only
    # the expert may use it), camera pose X_WC (4x4).
    rgb: np.ndarray
    depth: np.ndarray
    label: np.ndarray
    X_WC: np.ndarray
    robot_q: np.ndarray
    # The plant's full state (ground truth; expert only).
    world_state: np.ndarray
    pose_graph: PoseGraph
    status: DispatchStatus



class ReplayPolicy:
    """Replies from a list, in order; "" once the list is exhausted (an invalid reply)."""

    def __init__(self, replies):
        self._replies = list(replies)
        self._i = 0

    def decide(self, observation: Observation) -> str:
        r = self._replies[self._i] if self._i < len(self._replies) else ""
        self._i += 1
        return r
