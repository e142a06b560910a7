"""FetchGravityCompensation: the Fetch's feed-forward gravity torques from the robot-only
control plant (models/fetch/robot.py), one entry per actuator.
"""
from __future__ import annotations

from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, LeafSystem

from models.fetch.robot import make_control_plant


class FetchGravityCompensation(LeafSystem):
    """Feed-forward actuation that cancels gravity on the robot's joints (added by the plant
    to its PD actuators' output).

    .. pydrake_system::

        name: FetchGravityCompensation
        input_ports:
        - robot_state
        output_ports:
        - actuation
    """

    def __init__(self, *, plant: MultibodyPlant | None = None):
        super().__init__()
        self._plant = plant or make_control_plant()
        self._context = self._plant.CreateDefaultContext()
        self._B = self._plant.MakeActuationMatrix()
        self._nq = self._plant.num_positions()
        self._state = self.DeclareVectorInputPort("robot_state", self._plant.num_multibody_states())
        self._actuation = self.DeclareVectorOutputPort("actuation", self._B.shape[1], self._calc,
                                                       prerequisites_of_calc={self._state.ticket()})

    def get_robot_state_input_port(self):
        return self._state

    def get_actuation_output_port(self):
        return self._actuation

    def _calc(self, context, output: BasicVector):
        x = self._state.Eval(context)
        self._plant.SetPositions(self._context, x[:self._nq])
        tau_g = self._plant.CalcGravityGeneralizedForces(self._context)
        output.SetFromVector(-self._B.T @ tau_g)
