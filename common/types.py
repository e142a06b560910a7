"""Small frozen values that travel between the G1 systems (kept in abstract state).

Drake deep-copies abstract state whenever it clones a context, so these stay small and
immutable: no networks, no indexes, no arrays that grow.
"""
from __future__ import annotations

from dataclasses import dataclass, field

ARMS = ("left", "right")


@dataclass(frozen=True, kw_only=True)
class TaskInference:
    """What perception concluded about the scene."""

    # The semantic task label, e.g. "apply pressure with the massage ball".
    label: str
    # Calibrated probability that the label is right, in [0, 1].
    confidence: float
    # The question trace: tuples (question, answer "yes"/"no", probability of that answer).
    trace: tuple[tuple[str, str, float], ...] = ()
    # Wall time the inference took, in milliseconds.
    latency_ms: float = 0.0
    # Where the label came from: "pinned" (--label), "embedded", "hf:DIR", ...
    source: str = ""


@dataclass(frozen=True, kw_only=True)
class ArmParameters:
    """Impedance and gripper settings for one arm."""

    # Translational stiffness [Kx, Ky, Kz], in the databases' (paper's) scale.
    K: tuple[float, float, float]
    # Translational damping [Dx, Dy, Dz], in the databases' (paper's) scale.
    D: tuple[float, float, float]
    # Finger closing-angle target in radians (see models/g1/gripper.yaml for limits).
    gripper_angle: float


@dataclass(frozen=True, kw_only=True)
class ControlParameters:
    """What retrieval selected: gains per arm, the gripper angle, and why."""

    left: ArmParameters
    right: ArmParameters
    # Database entry ids ("" when abstained).
    impedance_id: str = ""
    gripper_id: str = ""
    # Cosine scores of the selected entries and the top-1/top-2 margin of stage 1.
    impedance_score: float = 0.0
    gripper_score: float = 0.0
    margin: float = 0.0
    # True when retrieval was not confident and the safe fallback was used.
    abstained: bool = False
    # Free text for logs, e.g. "pinned by --gains".
    note: str = field(default="")

    def arm(self, name: str) -> ArmParameters:
        return {"left": self.left, "right": self.right}[name]
