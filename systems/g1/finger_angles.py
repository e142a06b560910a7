"""FingerAngles: the measured closing angle of each G1 hand (finger a) from the robot state,
for the telemetry log.
"""
from __future__ import annotations

from pydrake.systems.framework import LeafSystem

from common.types import ARMS
from models.g1.robot import instance_position_index


class FingerAngles(LeafSystem):
    """[left, right] measured closing angle (finger a) from the robot state."""

    def __init__(self, *, plant, g1):
        super().__init__()
        self._idx = [instance_position_index(plant, g1, plant.GetJointByName(f"{s}_finger_a_joint", g1))
                     for s in ARMS]
        self.DeclareVectorInputPort("robot_state", plant.num_positions(g1) + plant.num_velocities(g1))
        self.DeclareVectorOutputPort("finger_angles", 2, lambda ctx, out: out.SetFromVector(
            self.get_input_port().Eval(ctx)[self._idx]))
