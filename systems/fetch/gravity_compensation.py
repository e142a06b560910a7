"""The Fetch's feed-forward gravity torques from the robot-only control plant
(models/fetch/robot.py), one entry per actuator.
"""
from __future__ import annotations

from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import MatrixGain

from models.fetch.robot import make_control_plant


class FetchGravityCompensation(Diagram):
    """Feed-forward actuation u = -Bᵀ τ_g(q) that cancels gravity on the robot's joints
    (added by the plant to its PD actuators' output).

    .. pydrake_system::

        name: gravity_compensation
        input_ports:
        - robot_state
        output_ports:
        - actuation

    Drake's InverseDynamics in gravity-compensation mode on the control plant, then the
    transposed actuation matrix, both C++; it replaces a Python LeafSystem with the same
    ports and values (no measurable episode speed-up). Keeps `plant` alive.
    """

    def __init__(self, *, plant: MultibodyPlant | None = None):
        super().__init__()
        plant = plant or make_control_plant()
        builder = DiagramBuilder()
        gravity = builder.AddNamedSystem("inverse_dynamics", InverseDynamics(
            plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
        to_actuators = builder.AddNamedSystem("to_actuators", MatrixGain(plant.MakeActuationMatrix().T))
        builder.Connect(gravity.GetOutputPort("generalized_force"), to_actuators.get_input_port())
        builder.ExportInput(gravity.GetInputPort("estimated_state"), "robot_state")
        builder.ExportOutput(to_actuators.get_output_port(), "actuation")
        builder.BuildInto(self)
        self.set_name("gravity_compensation")
        self._control_plant = plant  # InverseDynamics holds a raw pointer to it
