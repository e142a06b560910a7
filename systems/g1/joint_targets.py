"""Joint-level targets for the plant's PD actuators: arm joints from differential IK,
finger joints from the gripper command and the retrieved closing angle, everything else
held at the initial posture.

Deflection compensation (optional, `deflection`): the PD actuators are springs of
stiffness kp per joint, so under an external joint torque τ_ext the arm settles at
q = q_d + τ_ext / kp, and the hand sits off the compliant target the impedance law
computed — a second, unmodelled spring in series with the law's K (measured: the object
feels 0.4-0.7 K; benchmarks/g1_stiffness.py). With the force estimator's τ̂_ext per arm
the target becomes q_d − c, c = τ̂_ext / kp low-passed with time constant
`deflection_time_constant`, so at steady state the joints settle at q_d and the hand at the
compliant target: the stiffness the object feels is the law's K. The low-pass keeps the
compensation out of the contact dynamics: above ~1/(2π T) the arm keeps the PD's own
spring in series with the law, which is what keeps a press on a stiff surface from
ringing (without it, the pressing and surface-following scenes lose their force band)."""
from __future__ import annotations

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import LeafSystem

from common.envelope import GRIPPER_OPEN, check_gripper_angle
from common.types import ARMS, ArmParameters, ControlParameters

# Model value of the control_parameters port: both grippers open.
_OPEN_ARM = ArmParameters(K=(1.0, 1.0, 1.0), D=(1.0, 1.0, 1.0), gripper_angle=GRIPPER_OPEN)


def finger_target(fraction: float, angle: float, open_angle: float) -> float:
    """Finger joint target for a closing fraction in [0, 1]: open at 0, `angle` at 1."""
    f = float(np.clip(fraction, 0.0, 1.0))
    return open_angle + f * (angle - open_angle)


class JointTargets(LeafSystem):
    """Assembles the desired state [q_d, v_d] of the robot's actuated joints.

    .. pydrake_system::

        name: JointTargets
        input_ports:
        - arm_position
        - arm_velocity
        - gripper_command
        - control_parameters
        output_ports:
        - desired_state

    ``arm_position`` / ``arm_velocity``: commanded positions and velocities of the active
    (differential-IK) joints. ``gripper_command``: [left, right] closing fractions.
    ``control_parameters``: ControlParameters; its per-arm ``gripper_angle`` is the
    closing target. Inputs index the robot's positions (plant order); the output is
    ordered as the robot's actuators, which is what the plant's desired-state port takes.
    The output is sampled at ``period`` (the control rate) and held in discrete state.
    """

    def __init__(self, *, hold_positions, active_indices, finger_indices: dict[str, list[int]],
                 actuator_order, open_angle: float, period: float, position_limits=None,
                 deflection: dict[str, tuple[list[int], list[float]]] | None = None,
                 deflection_time_constant: float = 0.3):
        """`deflection`: per arm, (the robot position indices of its joints in the order of
        the force estimator's tau_ext, their PD kp [N m/rad]); each arm then gets an input
        ``tau_ext_{side}`` and its targets are compensated, low-passed with
        `deflection_time_constant` [s] (module docstring)."""
        super().__init__()
        self._deflection = {side: (np.asarray(i, dtype=int), 1.0 / np.asarray(kp, dtype=float))
                            for side, (i, kp) in (deflection or {}).items()}
        self._tau_ports = {side: self.DeclareVectorInputPort(f"tau_ext_{side}", len(i))
                           for side, (i, _) in self._deflection.items()}
        self._blend = 1.0 - np.exp(-period / deflection_time_constant) if deflection_time_constant > 0 else 1.0
        self._hold = np.asarray(hold_positions, dtype=float).copy()
        self._active = np.asarray(active_indices, dtype=int)
        self._fingers = {side: np.asarray(finger_indices[side], dtype=int) for side in ARMS}
        self._open = float(open_angle)
        # Targets are clipped into the joint limits (differential IK does not know them; a
        # PD target beyond a limit would only press the joint into its stop).
        n_all = len(self._hold)
        lo, hi = (np.full(n_all, -np.inf), np.full(n_all, np.inf)) if position_limits is None else position_limits
        self._lo, self._hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        # actuator k drives the robot position actuator_order[k]
        self._order = np.asarray(actuator_order, dtype=int)
        n_active = len(self._active)
        n = len(self._order)
        self._q_port = self.DeclareVectorInputPort("arm_position", n_active)
        self._v_port = self.DeclareVectorInputPort("arm_velocity", n_active)
        self._g_port = self.DeclareVectorInputPort("gripper_command", 2)
        self._p_port = self.DeclareAbstractInputPort("control_parameters", Value(ControlParameters(
            left=_OPEN_ARM, right=_OPEN_ARM)))
        q0 = self._hold[self._order]
        state = self.DeclareDiscreteState(np.concatenate([q0, np.zeros(n)]))
        # The low-passed joint offsets c of the deflection compensation (robot positions).
        self._offset = self.DeclareDiscreteState(n_all)
        # Sampled at the control rate (differential IK's), held between samples.
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("desired_state", state)

    def _update(self, context, discrete_state):
        offset = context.get_discrete_state(self._offset).get_value().copy()
        for side, (idx, compliance) in self._deflection.items():
            offset[idx] += self._blend * (compliance * self._tau_ports[side].Eval(context) - offset[idx])
        discrete_state.get_mutable_vector(self._offset).SetFromVector(offset)
        discrete_state.get_mutable_vector(0).SetFromVector(self.compute(context, offset))

    def compute(self, context, offset=None) -> np.ndarray:
        q = self._hold.copy()
        v = np.zeros_like(q)
        q[self._active] = self._q_port.Eval(context)
        if offset is not None:
            q -= offset
        q[self._active] = np.clip(q[self._active], self._lo[self._active], self._hi[self._active])
        v[self._active] = self._v_port.Eval(context)
        command = self._g_port.Eval(context)
        params: ControlParameters = self._p_port.Eval(context)
        for i, side in enumerate(ARMS):
            angle = check_gripper_angle(params.arm(side).gripper_angle, where=f"control_parameters.{side}")
            q[self._fingers[side]] = finger_target(command[i], angle, self._open)
        return np.concatenate([q[self._order], v[self._order]])

