"""Shared pieces of the Fetch LeafSystem unit tests (tests/test_fetch_skill_systems.py,
tests/test_fetch_decision_systems.py): robot states, simulator stepping, fixtures."""


import numpy as np
from pydrake.math import RotationMatrix
from pydrake.systems.analysis import Simulator

from models.fetch.robot import (
    ARM8,
    CARRY,
    FINGER_OPEN,
    JOINTS,
)

HEAD_DRIVING = (0.0, 0.45)


# -- shared helpers ------------------------------------------------------------------------
def robot_x(*, base=(0.0, 0.0, 0.0), q8=CARRY, head=HEAD_DRIVING, fingers=(FINGER_OPEN, FINGER_OPEN)) -> np.ndarray:
    """The Fetch state [q; v] (JOINTS order, which is the control plant's q order), at rest."""
    q = np.zeros(len(JOINTS))
    q[[JOINTS.index(n) for n in ("base_x_joint", "base_y_joint", "base_yaw_joint")]] = base
    q[[JOINTS.index(n) for n in ARM8]] = q8
    q[[JOINTS.index(n) for n in ("head_pan_joint", "head_tilt_joint")]] = head
    q[[JOINTS.index(n) for n in ("r_gripper_finger_joint", "l_gripper_finger_joint")]] = fingers
    return np.concatenate([q, np.zeros(len(JOINTS))])


def angle_between(R_a: RotationMatrix, R_b: RotationMatrix) -> float:
    return R_a.inverse().multiply(R_b).ToAngleAxis().angle()


def advance(simulator: Simulator, dt: float) -> None:
    simulator.AdvanceTo(simulator.get_context().get_time() + dt)


def out(system, context, name):
    return system.GetOutputPort(name).Eval(context)





# A posture away from the named ones, inside the joint limits.
Q8_BENT = (0.2, 0.5, -0.3, 0.4, 1.0, 0.3, 0.8, 0.2)
