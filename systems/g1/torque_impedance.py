"""Torque-level Cartesian impedance for one G1 arm (`--control torque`).

The arm's seven joints take a pure effort input (no PD gains at the plant); this system
computes it from the measured robot state:

    τ = g(q) + Jᵀ W − B (M + h B)⁻¹ M v + N τ_posture,   clamped to the effort limits,

    W = [K_R e_R + D_R ω_d ;  K (p_d − p) + D v_d]      (hand wrench, world frame),
    B = Jᵀ diag(D_R + h K_R, D + h K) J + N (D_N + h K_N)
    τ_posture = K_N (q_0 − q)

with J the 6 × 7 spatial Jacobian of the hand point H (rows [ω; v], columns the arm's
joints), p, R the measured hand position and rotation, p_d, R_d, ω_d, v_d the plan's
desired hand pose and velocity (HandMotionSource), e_R the rotation vector of R_d Rᵀ,
g(q) the robot model's gravity torques, M the arm block of its mass matrix, h the plant's
step and q_0 the initial posture. Design decisions, documented once:

* **The same stiffness as the position path.** K, D arrive in the databases' (paper's)
  scale and map to SI with the position path's own `paper_to_si` (K_SI = 100 N/m,
  D_SI = 20 N s/m per paper unit, models/g1/g1_station.yaml: impedance). The admittance
  law settles at K_SI (x − x_d) = F_ext; here the static balance of the arm's joints,
  Jᵀ (K_SI (x_d − x) + F_ext) = 0, gives the same K_SI e = F_ext for any full-rank J,
  measured at the true hand pose (a deflecting waist does not add compliance: the arm
  makes up for it). The damping terms vanish at rest and the null-space term does not
  reach the hand (below), so the effective stiffness is K_SI per axis.
* **Damping that a 10 ms step can carry.** Seen from the hand point, the wrist is light
  (the operational-space inertia has eigenvalues down to 0.04 kg in translation and
  6e-4 kg m² in rotation), so an explicit D ẋ torque sampled at 10 ms would go unstable
  (h D/Λ ≫ 2). The velocity terms are therefore evaluated at the velocity the next step
  reaches under them, v⁺ = (M + h B)⁻¹ M v (a linearly implicit damper, as SAP treats the
  plant's own PD actuators, with the spring's h K in B as SAP's q + h v⁺ gives). For the
  arm's slow modes this is B v to first order in h M⁻¹ B; on the light wrist it stops
  the motion in one step instead of reversing it. It is zero at rest, so it changes no
  static force.
* **Rotation** has a fixed stiffness K_R and damping D_R (models/g1/g1_station.yaml:
  torque), as the paper keeps rotational impedance task independent; the databases have
  translational K, D only.
* **Null space.** The arm's seventh degree of freedom (the elbow's swivel) is held near
  the initial posture by τ_posture through the dynamically consistent projector
  N = I − Jᵀ J̄ᵀ, J̄ = M⁻¹ Jᵀ Λ, Λ = (J M⁻¹ Jᵀ + λ² I)⁻¹ (λ: damping near singular poses):
  J̄ᵀ N = 0, so it adds no hand force.
* **Gravity** is the robot model's (no held objects; like the position path's
  feed-forward). Coriolis and centrifugal terms are left out (hand speeds ≤ 0.4 m/s).
* **Effort limits.** τ is clamped to the actuators' effort limits (the URDF's). A
  periodic event (``monitor_period``, 25 Hz in the pipeline) samples the law and counts the
  samples at which a joint is clamped (output ``saturations``); the first is logged as a
  warning. It is a sample, not every plant step: the event sees the state the plant's
  next step starts from at the event's own time, so it is a second evaluation of the law,
  and at every step it would double the controller's cost.
* **Rate.** The torque is an output computed from the robot state input (direct
  feedthrough, cached per context), so the plant's step uses the state at its own start
  without a sampling delay.
  The Jacobian, mass matrix and gravity come from the robot model given to the
  constructor, in a scratch context owned by this system (never state).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import BasicVector, LeafSystem

from common.errors import UserError
from common.types import ARMS, ControlParameters
from systems.g1.impedance import D_SI_PER_PAPER_UNIT, K_SI_PER_PAPER_UNIT, paper_to_si, validate_gains

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class TorqueGains:
    """The fixed (not retrieved) gains of the torque mode (models/g1/g1_station.yaml: torque)."""

    # Rotational stiffness of the hand [N m/rad] and damping [N m s/rad].
    rotational_stiffness: float = 10.0
    rotational_damping: float = 0.3
    # Null-space posture stiffness [N m/rad] and damping [N m s/rad] per arm joint.
    posture_stiffness: float = 5.0
    posture_damping: float = 0.5
    # Damping of the task-space inverse near singular poses (λ² added to J M⁻¹ Jᵀ).
    singular_damping: float = 1e-3


@dataclass(frozen=True)
class TorqueCommand:
    """One evaluation of the law: the clamped torques, the hand force proxy and how many
    joints were clamped."""

    tau: np.ndarray
    virtual_force: np.ndarray
    saturated: int


def rotation_error(R_WD: RotationMatrix, R_WH: RotationMatrix) -> np.ndarray:
    """Rotation vector (axis · angle, world frame) that turns R_WH into R_WD."""
    aa = R_WD.multiply(R_WH.inverse()).ToAngleAxis()
    return aa.axis() * aa.angle()


def impedance_torque(*, J, M, v_arm, g, wrench, B_task, posture_error, posture_gains, h,
                     singular_damping=1e-3):
    """The law of the module docstring for given model quantities (unclamped).

    J: 6 × n hand Jacobian (rows [ω; v], arm columns); M: n × n arm mass matrix; v_arm:
    arm joint velocities; g: gravity-compensating torques (−τ_g); wrench: the 6-vector W;
    B_task: 6 diagonal task damping (D + h K, [rot; trans]); posture_error: q_0 − q;
    posture_gains: (K_N, D_N); h: step [s]. Returns τ (n)."""
    n = M.shape[0]
    Minv = np.linalg.inv(M)
    Lam = np.linalg.inv(J @ Minv @ J.T + singular_damping * np.eye(6))
    J_bar = Minv @ J.T @ Lam
    N = np.eye(n) - J.T @ J_bar.T
    K_N, D_N = posture_gains
    B = J.T @ np.diag(B_task) @ J + N * (D_N + h * K_N)
    v_next = np.linalg.solve(M + h * B, M @ v_arm)
    return g + J.T @ wrench - B @ v_next + N @ (K_N * posture_error)


class TorqueImpedance(LeafSystem):
    """
    .. pydrake_system::

        name: TorqueImpedance
        input_ports:
        - robot_state
        - control_parameters
        - X_WD
        - V_WD
        output_ports:
        - arm_torque
        - virtual_force
        - saturations

    Inputs: ``robot_state`` ([q, v] of the robot, the control plant's ordering),
    ``control_parameters`` (abstract ControlParameters; this arm's K, D, paper scale),
    ``X_WD`` (abstract RigidTransform: desired pose of the hand point H in world),
    ``V_WD`` (6-vector [ω; v]: its desired spatial velocity in world).

    Outputs: ``arm_torque`` (the arm's joint torques, in `joint_names` order, clamped to
    the effort limits; direct feedthrough), ``virtual_force`` (3-vector, N:
    K (p − p_d) + D (ṗ − v_d), the hand force the spring-damper balances: the same sign
    and meaning as CartesianImpedance's proxy), ``saturations`` (1-vector: samples, every
    `monitor_period`, at which a joint was clamped).
    """

    def __init__(self, *, plant, arm: str, hand_frame, joint_names, posture, period: float,
                 gains: TorqueGains = TorqueGains(), k_scale: float = K_SI_PER_PAPER_UNIT,
                 d_scale: float = D_SI_PER_PAPER_UNIT, effort_limits=None, monitor_period: float | None = None,
                 name: str | None = None):
        """
        Args:
            plant: the robot-only control plant (models/g1/robot.py: ControlPlant.plant).
            arm: "left" or "right" (which ArmParameters it reads).
            hand_frame: the hand point's frame in `plant`.
            joint_names: the arm's joints, the order of ``arm_torque``.
            posture: the robot's posture the null space holds (plant positions, all joints).
            period: the plant's step h [s] (the implicit damping).
            gains: rotational and null-space gains.
            k_scale, d_scale: the paper → SI scales (the position path's, `paper_to_si`).
            effort_limits: per joint [N m] (default: the plant's actuators' limits).
            monitor_period: sampling period of the saturation count [s] (default: `period`).
            name: system name (default "torque_impedance_<arm>").
        """
        super().__init__()
        if arm not in ARMS:
            raise UserError(f"TorqueImpedance: arm must be one of {ARMS}, got {arm!r}")
        if not (np.isfinite(period) and period > 0.0):
            raise UserError(f"TorqueImpedance: period must be positive, got {period!r}")
        self._plant = plant
        self._context = plant.CreateDefaultContext()  # scratch, never state
        self._arm = arm
        self._frame = hand_frame
        joints = [plant.GetJointByName(n) for n in joint_names]
        self._v_idx = np.array([j.velocity_start() for j in joints], dtype=int)
        self._q_idx = np.array([j.position_start() for j in joints], dtype=int)
        self._q0 = np.asarray(posture, dtype=float)[self._q_idx].copy()
        if effort_limits is None:
            effort_limits = [plant.GetJointActuatorByName(f"{n}_actuator").effort_limit() for n in joint_names]
        self._limits = np.asarray(effort_limits, dtype=float)
        self._h = float(period)
        self._gains = gains
        self._k_scale, self._d_scale = float(k_scale), float(d_scale)
        self._where = f"TorqueImpedance '{name or 'torque_impedance_' + arm}': input control_parameters.{arm}"
        self._gain_cache: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self.set_name(name or f"torque_impedance_{arm}")

        n = plant.num_positions() + plant.num_velocities()
        self._state_port = self.DeclareVectorInputPort("robot_state", n)
        self._params_port = self.DeclareAbstractInputPort("control_parameters", AbstractValue.Make(object()))
        self._X_WD_port = self.DeclareAbstractInputPort("X_WD", Value(RigidTransform()))
        self._V_WD_port = self.DeclareVectorInputPort("V_WD", 6)
        k = len(joints)
        self._command_port = self.DeclareAbstractOutputPort(
            "command", lambda: Value(TorqueCommand(np.zeros(k), np.zeros(3), 0)), self._calc_command)
        self.DeclareVectorOutputPort("arm_torque", BasicVector(k), self._calc_tau)
        self.DeclareVectorOutputPort("virtual_force", BasicVector(3), self._calc_virtual_force)
        self._count = self.DeclareDiscreteState(1)
        monitor_period = self._h if monitor_period is None else float(monitor_period)
        self.DeclarePeriodicDiscreteUpdateEvent(monitor_period, 0.0, self._count_saturations)
        self.DeclareStateOutputPort("saturations", self._count)

    @property
    def arm(self) -> str:
        return self._arm

    def si_gains(self, params: ControlParameters) -> tuple[np.ndarray, np.ndarray]:
        """This arm's validated (K_SI, D_SI), cached per distinct value."""
        arm = params.arm(self._arm)
        key = (tuple(arm.K), tuple(arm.D))
        if key not in self._gain_cache:
            K, D = validate_gains(arm, where=self._where)
            self._gain_cache[key] = paper_to_si(K, D, k_scale=self._k_scale, d_scale=self._d_scale)
        return self._gain_cache[key]

    def compute(self, context) -> TorqueCommand:
        params = self._params_port.Eval(context)
        if not isinstance(params, ControlParameters):
            raise TypeError(f"{self._where}: expected ControlParameters, got {type(params).__name__}")
        K, D = self.si_gains(params)
        x = self._state_port.Eval(context)
        plant, ctx = self._plant, self._context
        plant.SetPositionsAndVelocities(ctx, x)
        nq = plant.num_positions()
        q, v = x[:nq], x[nq:]
        X_WH = self._frame.CalcPoseInWorld(ctx)
        J_full = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, self._frame, np.zeros(3),
                                                   plant.world_frame(), plant.world_frame())
        V_WH = J_full @ v
        J = J_full[:, self._v_idx]
        M = plant.CalcMassMatrix(ctx)[np.ix_(self._v_idx, self._v_idx)]
        g = -plant.CalcGravityGeneralizedForces(ctx)[self._v_idx]
        X_WD = self._X_WD_port.Eval(context)
        V_WD = self._V_WD_port.Eval(context)
        gr = self._gains
        e_p = X_WD.translation() - X_WH.translation()
        e_R = rotation_error(X_WD.rotation(), X_WH.rotation())
        wrench = np.concatenate((gr.rotational_stiffness * e_R + gr.rotational_damping * V_WD[:3],
                                 K * e_p + D * V_WD[3:]))
        B_task = np.concatenate((np.full(3, gr.rotational_damping + self._h * gr.rotational_stiffness),
                                 D + self._h * K))
        tau = impedance_torque(J=J, M=M, v_arm=v[self._v_idx], g=g, wrench=wrench, B_task=B_task,
                               posture_error=self._q0 - q[self._q_idx],
                               posture_gains=(gr.posture_stiffness, gr.posture_damping), h=self._h,
                               singular_damping=gr.singular_damping)
        clamped = np.clip(tau, -self._limits, self._limits)
        virtual = -(K * e_p + D * (V_WD[3:] - V_WH[3:]))
        return TorqueCommand(tau=clamped, virtual_force=virtual, saturated=int(np.sum(clamped != tau)))

    def _calc_command(self, context, value):
        value.set_value(self.compute(context))

    def _calc_tau(self, context, output):
        output.SetFromVector(self._command_port.Eval(context).tau)

    def _calc_virtual_force(self, context, output):
        output.SetFromVector(self._command_port.Eval(context).virtual_force)

    def _count_saturations(self, context, discrete_state):
        command = self._command_port.Eval(context)
        if command.saturated:
            count = context.get_discrete_state(self._count).get_value()[0]
            if count == 0:
                log.warning("%s: joint torque clamped to the effort limit at t=%.3f s (%d joints); "
                            "later clamps are counted, not logged", self.get_name(), context.get_time(),
                            command.saturated)
            discrete_state.get_mutable_vector(self._count).SetFromVector([count + 1])
