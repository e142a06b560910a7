"""Task-space Cartesian impedance law of HumanoidVLM (seed 000, section 4), one per arm.

The G1 has no wrist force-torque sensor, so the paper runs a *virtual* mass-spring-damper in
task space and reports its force as a proxy for the interaction force. Per arm and per
translational axis i ∈ {x, y, z}:

    M ë_i + D_i ė_i + K_i e_i = F_ext,i,        e = p_WC − p_WD,   ė = d/dt e,
    F_virtual,i = K_i e_i + D_i ė_i,

where p_WD is the desired hand position, p_WC the compliant hand position handed to
differential IK, and F_ext the external force at the hand (world frame), estimated from the
joint controllers' torques by `systems.force_estimator.ExternalForceEstimator`. At rest
(ė = 0) with no disturbance, e → 0 and F_virtual → 0; under a steady F_ext the law settles
at K e = F_ext, so F_virtual → F_ext.

Design decisions, all documented here once:

* **Translational only; rotation passes through.** R_WC = R_WD. The paper keeps rotational
  impedance fixed (not task dependent) "for stability" and gives no rotational equations;
  F_ext is a 3-vector, so a fixed rotational admittance would never be driven and would
  add nothing. The rotational compliance the robot actually has is that of differential IK
  plus the joint PD actuators, set where those are built.
* **ė is relative to the desired trajectory.** The state is (e, ė) itself, not p_WC, so a
  moving p_WD never excites the law: x_d is treated as given per step (sampled and held at
  each update), and its velocity is not differentiated. The compliant target held over
  the period after the update at t_k is p_WC = p_WD(t_k) + e(t_k + h).
* **Exact zero-order-hold discretisation.** With z = (e, ė) per axis,
  ż = A z + B F_ext, A = [[0, 1], [−K/M, −D/M]], B = [0, 1/M]; holding F_ext over the
  period h gives z[k+1] = A_d z[k] + B_d F_ext[k] with [[A_d, B_d], [0, 1]] =
  expm([[A, B], [0, 0]] h). The eigenvalues of A_d are exp(λ h), inside the unit circle for
  every K > 0, D > 0 — stable for any gain of the envelope, whatever h. A_d, B_d are
  recomputed only when the gains change (a small member cache keyed by the gains; never
  in state, which Drake deep-copies).
* **Units.** K, D arrive in the databases' (paper's) scale and are converted by the one
  mapping `paper_to_si` below (see its docstring for the scales and the resulting damping
  ratios of the paper's six control rows). The map is linear and increasing, so the
  paper's ordering of tasks by K and D is kept.
* **Gains at run time.** Gains arrive on the abstract input "control_parameters"
  (`ControlParameters`; this system reads its own arm). They are validated with
  `common.envelope.check_gain_vector` at every update (cached per distinct value): a
  negative, zero, NaN, infinite or above-envelope gain raises `UserError` (one line naming
  the field) *from the discrete update*, so `Simulator.AdvanceTo` raises it and the run
  stops; nothing is clamped. Call `validate_gains` beforehand (e.g. when loading
  `--gains` or a scenario) to fail before the simulation starts.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import BasicVector, LeafSystem
from scipy.linalg import expm

from common.envelope import D_MAX, K_MAX, check_gain_vector
from common.errors import UserError
from common.types import ARMS, ArmParameters, ControlParameters

# ---------------------------------------------------------------------------------------
# Documented defaults (the one place these numbers live).

# SI stiffness per unit of the paper's K scale [N/m]. With VIRTUAL_MASS_KG this puts the
# paper's K in [2, 6] at natural frequencies 14-24 rad/s (2.3-3.9 Hz), well inside the
# 25 Hz Nyquist limit of the 50 Hz controller, and 1 cm of error at K=5 reads 5 N.
K_SI_PER_PAPER_UNIT = 100.0
# SI damping per unit of the paper's D scale [N·s/m]. Chosen with the two values above so
# that ζ = D_paper / sqrt(K_paper) (see `paper_to_si`): the paper's rows land at ζ 0.6-1.3.
D_SI_PER_PAPER_UNIT = 20.0
# Virtual (apparent) mass of the hand per axis [kg]; fixed, as in the paper.
VIRTUAL_MASS_KG = 1.0
# Controller period [s]: the paper's impedance loop runs at 50 Hz on the G1's onboard PC.
PERIOD_S = 0.02
# Distinct gain settings whose discretisation is cached per system (a run sees a handful).
DISCRETIZATION_CACHE_SIZE = 32

# The paper's six representative control rows (section 5): task -> (Kz, Dz), paper scale.
PAPER_CONTROL_ROWS: dict[str, tuple[float, float]] = {
    "follow surface (R)": (3.0, 2.0),
    "apply pressure (R)": (5.0, 3.0),
    "dual placement (R)": (2.0, 1.0),
    "dual placement (L)": (6.0, 1.5),
    "tool interaction (R)": (2.0, 1.5),
    "grasp from table (R)": (4.0, 1.5),
}


# ---------------------------------------------------------------------------------------
# The math, as plain functions.


def paper_to_si(K, D, *, k_scale: float = K_SI_PER_PAPER_UNIT,
                d_scale: float = D_SI_PER_PAPER_UNIT) -> tuple[np.ndarray, np.ndarray]:
    """Maps paper-scale gains to SI: K_SI = k_scale · K [N/m], D_SI = d_scale · D [N·s/m].

    The paper reports K, D (and its forces) in unstated "arbitrary units". This mapping is
    linear and strictly increasing, so the ordering across tasks is the paper's. With the
    defaults (100 N/m, 20 N·s/m per unit) and the default virtual mass of 1 kg,
    ζ = D_SI / (2 sqrt(K_SI M)) = D / sqrt(K) in paper units, and the paper's rows give

        task                  K   D    K_SI   D_SI  ω_n[rad/s]  ζ
        follow surface (R)    3   2    300    40    17.3        1.15
        apply pressure (R)    5   3    500    60    22.4        1.34
        dual placement (R)    2   1    200    20    14.1        0.71
        dual placement (L)    6   1.5  600    30    24.5        0.61
        tool interaction (R)  2   1.5  200    30    14.1        1.06
        grasp from table (R)  4   1.5  400    30    20.0        0.75

    i.e. everything between mildly under-damped and mildly over-damped, which matches the
    paper's reading (pressure: high K and D; fragile egg side soft; poking moderate).
    """
    K = np.asarray(K, dtype=float)
    D = np.asarray(D, dtype=float)
    return k_scale * K, d_scale * D


def damping_ratio(K_si, D_si, mass) -> np.ndarray:
    """ζ = D / (2 sqrt(K M)) per axis (SI inputs)."""
    K_si, D_si, mass = (np.asarray(x, dtype=float) for x in (K_si, D_si, mass))
    return D_si / (2.0 * np.sqrt(K_si * mass))


def validate_gains(arm_parameters: ArmParameters, *, where: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Returns (K, D) of one arm, paper scale, checked against the safety envelope.

    Raises UserError, one line naming `where` and the field (e.g. "...: Kz=nan outside
    (0, 20.0]"). Use it before a run on gains from --gains, a scenario or a database.
    """
    K = check_gain_vector(arm_parameters.K, name="K", upper=K_MAX, where=where)
    D = check_gain_vector(arm_parameters.D, name="D", upper=D_MAX, where=where)
    return K, D


def discretize_zoh(K_si, D_si, mass, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation of M ë + D ė + K e = F for three independent axes.

    Returns (A_d, B_d), 6x6 and 6x3, for the stacked state z = [e_x, e_y, e_z, ė_x, ė_y,
    ė_z]: z[k+1] = A_d z[k] + B_d F[k], with F held constant over `period`.
    """
    K_si, D_si, mass = (np.broadcast_to(np.asarray(x, dtype=float), (3,)) for x in (K_si, D_si, mass))
    A_d = np.zeros((6, 6))
    B_d = np.zeros((6, 3))
    for i in range(3):
        augmented = np.array([
            [0.0, 1.0, 0.0],
            [-K_si[i] / mass[i], -D_si[i] / mass[i], 1.0 / mass[i]],
            [0.0, 0.0, 0.0],
        ])
        phi = expm(augmented * period)
        A_d[np.ix_([i, 3 + i], [i, 3 + i])] = phi[:2, :2]
        B_d[[i, 3 + i], i] = phi[:2, 2]
    return A_d, B_d


def impedance_step(A_d: np.ndarray, B_d: np.ndarray, e: np.ndarray, e_dot: np.ndarray,
                   F_ext: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One step of the discretised law: returns (e, ė) at the end of the period."""
    z = A_d @ np.concatenate((e, e_dot)) + B_d @ F_ext
    return z[:3], z[3:]


def virtual_force(K_si, D_si, e, e_dot) -> np.ndarray:
    """The paper's interaction proxy F = K e + D ė (SI, world frame)."""
    return np.asarray(K_si) * e + np.asarray(D_si) * e_dot


@dataclass(frozen=True)
class _Discretization:
    K_si: np.ndarray
    D_si: np.ndarray
    A_d: np.ndarray
    B_d: np.ndarray


def _positive_vector(value, *, name: str) -> np.ndarray:
    v = np.broadcast_to(np.asarray(value, dtype=float), (3,)).copy()
    if not np.all(np.isfinite(v)) or np.any(v <= 0.0):
        raise UserError(f"CartesianImpedance: {name} must be positive and finite, got {value!r}")
    return v


# ---------------------------------------------------------------------------------------
# The system.


class CartesianImpedance(LeafSystem):
    """
    .. pydrake_system::

        name: CartesianImpedance
        input_ports:
        - control_parameters
        - X_WD
        - F_ext
        output_ports:
        - X_WC
        - virtual_force
        - e
        - e_dot
        - gains_si

    Virtual mass-spring-damper between the desired and the compliant hand pose, one arm.

    Inputs: ``control_parameters`` (abstract `ControlParameters`; this arm's K, D in paper
    scale), ``X_WD`` (abstract RigidTransform, desired hand pose in world), ``F_ext``
    (3-vector, N, external force on the hand, world frame).

    Outputs, all computed from discrete state only (no direct feedthrough, so the system
    can sit in a loop with the plant): ``X_WC`` (abstract RigidTransform, compliant hand
    pose for differential IK: R_WD and p_WD sampled at the last update, plus e),
    ``virtual_force`` (3-vector, N: K e + D ė with the gains of the last update),
    ``e`` and ``e_dot`` (3-vectors, m and m/s), ``gains_si`` (6-vector [K_SI; D_SI] in use,
    zero before the first update).

    One periodic discrete update (period ``period``, offset 0, so the first is at t = 0)
    samples the inputs and advances (e, ė) by the exact ZOH step; see the module docstring.
    The same update is also declared as a forced discrete update, so tests and benchmarks
    can step it without a Simulator.
    """

    def __init__(self, *, arm: str, virtual_mass=VIRTUAL_MASS_KG, period: float = PERIOD_S,
                 k_scale: float = K_SI_PER_PAPER_UNIT, d_scale: float = D_SI_PER_PAPER_UNIT,
                 X_WC_initial: RigidTransform | None = None, name: str | None = None):
        """
        Args:
            arm: "left" or "right": which `ArmParameters` of ControlParameters to use.
            virtual_mass: fixed virtual mass [kg], scalar or per axis (x, y, z).
            period: update period [s] (default 50 Hz, the paper's rate).
            k_scale, d_scale: the paper→SI scales of `paper_to_si`.
            X_WC_initial: compliant pose reported before the first update (default
                identity); normally the hand's initial pose.
            name: system name (default "impedance_<arm>").
        """
        super().__init__()
        if arm not in ARMS:
            raise UserError(f"CartesianImpedance: arm must be one of {ARMS}, got {arm!r}")
        if not (np.isfinite(period) and period > 0.0):
            raise UserError(f"CartesianImpedance: period must be positive, got {period!r}")
        for scale_name, scale in (("k_scale", k_scale), ("d_scale", d_scale)):
            if not (np.isfinite(scale) and scale > 0.0):
                raise UserError(f"CartesianImpedance: {scale_name} must be positive, got {scale!r}")
        self._arm = arm
        self._mass = _positive_vector(virtual_mass, name="virtual_mass")
        self._period = float(period)
        self._k_scale = float(k_scale)
        self._d_scale = float(d_scale)
        self._where = f"CartesianImpedance '{name or 'impedance_' + arm}': input control_parameters.{arm}"
        # Gains (paper scale, as received) -> validated SI gains and A_d, B_d.
        self._cache: dict[tuple, _Discretization] = {}
        self.set_name(name or f"impedance_{arm}")

        X_WC_initial = RigidTransform() if X_WC_initial is None else X_WC_initial

        self._control_parameters_port = self.DeclareAbstractInputPort(
            "control_parameters", AbstractValue.Make(object()))
        self._X_WD_port = self.DeclareAbstractInputPort(
            "X_WD", AbstractValue.Make(RigidTransform()))
        self._F_ext_port = self.DeclareVectorInputPort("F_ext", 3)

        self._e_index = self.DeclareDiscreteState(3)
        self._e_dot_index = self.DeclareDiscreteState(3)
        self._gains_index = self.DeclareDiscreteState(6)
        self._X_WC_index = self.DeclareDiscreteState(_pose_to_vector(X_WC_initial))

        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=self._period, offset_sec=0.0,
                                                update=self._update)
        self.DeclareForcedDiscreteUpdateEvent(self._update)

        self._X_WC_port = self.DeclareAbstractOutputPort(
            "X_WC", lambda: AbstractValue.Make(RigidTransform()), self._calc_X_WC,
            prerequisites_of_calc={self.discrete_state_ticket(self._X_WC_index)})
        self._virtual_force_port = self.DeclareVectorOutputPort(
            "virtual_force", BasicVector(3), self._calc_virtual_force,
            prerequisites_of_calc={self.discrete_state_ticket(i) for i in
                                   (self._e_index, self._e_dot_index, self._gains_index)})
        self._e_port = self.DeclareStateOutputPort("e", self._e_index)
        self._e_dot_port = self.DeclareStateOutputPort("e_dot", self._e_dot_index)
        self._gains_port = self.DeclareStateOutputPort("gains_si", self._gains_index)

    # -- port getters ---------------------------------------------------------------------
    def get_control_parameters_input_port(self):
        return self._control_parameters_port

    def get_X_WD_input_port(self):
        return self._X_WD_port

    def get_F_ext_input_port(self):
        return self._F_ext_port

    def get_X_WC_output_port(self):
        return self._X_WC_port

    def get_virtual_force_output_port(self):
        return self._virtual_force_port

    def get_e_output_port(self):
        return self._e_port

    def get_e_dot_output_port(self):
        return self._e_dot_port

    def get_gains_si_output_port(self):
        return self._gains_port

    # -- read-only properties -------------------------------------------------------------
    @property
    def arm(self) -> str:
        return self._arm

    @property
    def period(self) -> float:
        return self._period

    @property
    def virtual_mass(self) -> np.ndarray:
        return self._mass.copy()

    def discretization(self, arm_parameters: ArmParameters) -> _Discretization:
        """Validated SI gains and (A_d, B_d) for `arm_parameters`, from the cache if seen."""
        try:
            key = (tuple(arm_parameters.K), tuple(arm_parameters.D))
            hash(key)
        except TypeError:
            key = None
        cached = self._cache.get(key) if key is not None else None
        if cached is not None:
            return cached
        K, D = validate_gains(arm_parameters, where=self._where)
        K_si, D_si = paper_to_si(K, D, k_scale=self._k_scale, d_scale=self._d_scale)
        A_d, B_d = discretize_zoh(K_si, D_si, self._mass, self._period)
        result = _Discretization(K_si=K_si, D_si=D_si, A_d=A_d, B_d=B_d)
        if key is not None:
            if len(self._cache) >= DISCRETIZATION_CACHE_SIZE:
                self._cache.clear()
            self._cache[key] = result
        return result

    # -- events and outputs ---------------------------------------------------------------
    def _update(self, context, discrete_state):
        params = self._control_parameters_port.Eval(context)
        if not isinstance(params, ControlParameters):
            raise TypeError(f"{self._where}: expected ControlParameters, got {type(params).__name__}")
        disc = self.discretization(params.arm(self._arm))
        F_ext = self._F_ext_port.Eval(context)
        if not np.all(np.isfinite(F_ext)):
            raise RuntimeError(f"CartesianImpedance '{self.get_name()}': input F_ext is not finite: {F_ext}")
        X_WD = self._X_WD_port.Eval(context)
        e = context.get_discrete_state(self._e_index).get_value()
        e_dot = context.get_discrete_state(self._e_dot_index).get_value()
        e_next, e_dot_next = impedance_step(disc.A_d, disc.B_d, e, e_dot, F_ext)
        discrete_state.set_value(self._e_index, e_next)
        discrete_state.set_value(self._e_dot_index, e_dot_next)
        discrete_state.set_value(self._gains_index, np.concatenate((disc.K_si, disc.D_si)))
        X_WC = RigidTransform(X_WD.rotation(), X_WD.translation() + e_next)
        discrete_state.set_value(self._X_WC_index, _pose_to_vector(X_WC))

    def _calc_X_WC(self, context, value):
        value.set_value(_vector_to_pose(context.get_discrete_state(self._X_WC_index).get_value()))

    def _calc_virtual_force(self, context, output):
        gains = context.get_discrete_state(self._gains_index).get_value()
        e = context.get_discrete_state(self._e_index).get_value()
        e_dot = context.get_discrete_state(self._e_dot_index).get_value()
        output.SetFromVector(virtual_force(gains[:3], gains[3:], e, e_dot))


def _pose_to_vector(X: RigidTransform) -> np.ndarray:
    """[qw, qx, qy, qz, x, y, z]."""
    return np.concatenate((X.rotation().ToQuaternion().wxyz(), X.translation()))


def _vector_to_pose(x: np.ndarray) -> RigidTransform:
    q = np.asarray(x[:4], dtype=float)
    return RigidTransform(RotationMatrix(Quaternion(q / np.linalg.norm(q))), x[4:7])
