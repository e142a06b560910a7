"""FetchToolIk: differential IK of the Fetch's tool frame, solved only while the arm uses it
(a LeafSystem).

The same step as Drake's DifferentialInverseKinematicsIntegrator (DoDifferentialInverseKinematics
towards the desired tool pose, integrated over one period from the held positions; no
solution holds them; with `use_robot_state` the step starts from the measured positions),
except that nothing is solved while `use_robot_state` is true: FetchArm asserts it exactly
when its output is unused (idle, joint-space phases), and the integrator solved its QP
there too, at every period of every episode: ~9 % of the Fetch's CPU time while it drives
(perf); over whole expert episodes the paired CPU-time ratio is 1.04. Then the
held positions just follow the robot, so the first solved step starts from the measured
positions; the integrator's starts from those plus the one step it had taken towards the
pose the arm was already holding.

    robot_state ─┐
    X_WE_desired ─┼─► FetchToolIk ─► joint_positions
    use_robot_state ─┘
"""
from __future__ import annotations

import logging

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsParameters,
    DifferentialInverseKinematicsStatus,
    DoDifferentialInverseKinematics,
)
from pydrake.systems.framework import LeafSystem

log = logging.getLogger(__name__)


class FetchToolIk(LeafSystem):
    """Differential IK of `frame_E` of the control plant `plant` (the robot alone) at
    `period` [s] with `params` (its time step must be `period`).

    .. pydrake_system::

        name: FetchToolIk
        input_ports:
        - robot_state
        - X_WE_desired
        - use_robot_state
        output_ports:
        - joint_positions

    `robot_state` is the plant's [q; v]; `X_WE_desired` a RigidTransform; `use_robot_state`
    a bool. `joint_positions` (the plant's q) is discrete state group 0, the held positions;
    group 1 is 1.0 while the IK finds no solution (logged when that starts and ends). A
    discrete update, like the integrator's, so it sees the plant's and FetchArm's updates of
    the same tick.
    """

    def __init__(self, *, plant, frame_E, period: float, params: DifferentialInverseKinematicsParameters):
        super().__init__()
        if abs(params.get_time_step() - period) > 1e-12:
            raise ValueError(f"FetchToolIk: the parameters' time step {params.get_time_step()} "
                             f"is not the period {period}")
        self._plant, self._frame_E, self._params, self._period = plant, frame_E, params, period
        # Scratch context of the control plant: every solve sets its positions first (its
        # velocities stay zero, as in Drake's integrator), so it carries nothing between
        # calls. A constructor member, not state (Drake deep-copies state).
        self._plant_context = plant.CreateDefaultContext()
        n, nx = plant.num_positions(), plant.num_multibody_states()
        self._n = n
        self._robot_state = self.DeclareVectorInputPort("robot_state", nx)
        self._X_WE = self.DeclareAbstractInputPort("X_WE_desired", AbstractValue.Make(RigidTransform()))
        self._use_robot = self.DeclareAbstractInputPort("use_robot_state", AbstractValue.Make(True))
        self._q = self.DeclareDiscreteState(plant.GetPositions(self._plant_context))
        self._failing = self.DeclareDiscreteState(1)
        self.DeclareStateOutputPort("joint_positions", self._q)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)

    @property
    def parameters(self) -> DifferentialInverseKinematicsParameters:
        """The differential-IK parameters each step solves with."""
        return self._params

    def _measured(self, context) -> np.ndarray:
        return np.asarray(self._robot_state.Eval(context))[:self._n]

    def _initialize(self, context, discrete_state):
        discrete_state.get_mutable_vector(self._q).SetFromVector(self._measured(context))

    def _update(self, context, discrete_state):
        if self._use_robot.Eval(context):
            discrete_state.get_mutable_vector(self._q).SetFromVector(self._measured(context))
            return
        q = context.get_discrete_state(self._q).get_value()
        pc = self._plant_context
        self._plant.SetPositions(pc, q)
        result = DoDifferentialInverseKinematics(self._plant, pc, self._X_WE.Eval(context), self._frame_E, self._params)
        failing = result.status == DifferentialInverseKinematicsStatus.kNoSolutionFound
        if failing != bool(context.get_discrete_state(self._failing).get_value()[0]):
            discrete_state.get_mutable_vector(self._failing).SetAtIndex(0, float(failing))
            log.warning("tool IK %s at t=%.3f s", "found no solution" if failing else "finds solutions again",
                        context.get_time())
        if failing:
            return  # hold the positions
        qdot = self._plant.MapVelocityToQDot(pc, result.joint_velocities)
        discrete_state.get_mutable_vector(self._q).SetFromVector(q + self._period * qdot)
