"""Gravity feed-forward for the joint position controllers, from the robot's own model."""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem


class GravityCompensation(LeafSystem):
    """tau_ff = -tau_g(q) of the robot model (no knowledge of held objects), added by the
    plant to its PD actuators' torques (the actuation input is feed-forward). Sampled at
    ``period`` and held.

    .. pydrake_system::

        name: GravityCompensation
        input_ports:
        - robot_state
        output_ports:
        - actuation

    ``robot_state`` is [q, v] of the robot (the control plant's ordering); ``actuation``
    is ordered as the simulation plant's actuators (``actuator_order[k]`` is the robot
    position index driven by actuator k). Actuators whose entry of ``exclude`` is True get
    zero (joints whose own controller compensates gravity, e.g. torque-mode arms).
    """

    def __init__(self, *, control_plant, actuator_order, period: float, exclude=None):
        super().__init__()
        self._plant = control_plant
        self._context = control_plant.CreateDefaultContext()  # scratch, never state
        self._order = np.asarray(actuator_order, dtype=int)
        self._keep = np.ones(len(self._order)) if exclude is None else 1.0 - np.asarray(exclude, dtype=float)
        n = control_plant.num_positions()
        self._state_port = self.DeclareVectorInputPort("robot_state", 2 * n)
        state = self.DeclareDiscreteState(len(self._order))
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("actuation", state)

    def torques(self, q: np.ndarray) -> np.ndarray:
        self._plant.SetPositions(self._context, q)
        return -self._plant.CalcGravityGeneralizedForces(self._context)[self._order] * self._keep

    def _update(self, context, discrete_state):
        n = self._plant.num_positions()
        q = self._state_port.Eval(context)[:n]
        discrete_state.get_mutable_vector().SetFromVector(self.torques(q))
