"""External force at a hand, estimated from what the robot knows (no force-torque sensor).

The G1 has no wrist force-torque sensor. What it does know is its joint state, the torques
its joint position controllers apply, and its own rigid-body model. A generalized-momentum
observer (De Luca & Mattone 2003; Haddadin et al. 2017) turns these into an estimate of the
external joint torques τ_ext, and the hand's translational Jacobian turns those into a force.

Continuous-time form. With p = M(q) v and Drake's sign conventions

    M(q) v̇ + C(q, v) v = τ_g(q) + τ_fe(q, v) + B u + τ_ext,

(M = `CalcMassMatrix`, C v = `CalcBiasTerm`, τ_g + τ_fe = the plant's force elements,
gravity and joint damping included, from `CalcForceElementsContribution` mapped by
`CalcGeneralizedForces` (τ_g alone is `CalcGravityGeneralizedForces`), B u the actuation
mapped to generalized forces by `MakeActuationMatrix`), the observer

    r(t) = K_O [ p(t) − p(0) − ∫₀ᵗ (B u + τ_g + τ_fe + Cᵀ v + r) ds ]

satisfies ṙ = K_O (τ_ext − r): r is τ_ext seen through a first-order low-pass filter with
time constant 1/K_O, and no acceleration is ever measured.

Discrete form used here (matched to Drake's discrete MultibodyPlant). Over one plant step
h the discrete plant (SAP) freezes M, C v, τ_g, τ_fe at the step's start (q_k, v_k), treats
joint damping implicitly (−d v_{k+1}), and reports the actuation it applied, PD terms and
effort limits included, on `get_net_actuation_output_port()` (sampled: at time t_{k+1} the
port holds the u that produced v_{k+1}). With sampled output ports (Drake's default,
`MultibodyPlantConfig.use_sampled_output_ports`, required here) the plant steps in an
unrestricted update, which Drake runs before the discrete updates of the same instant, so
the estimator's update at t sees the state and the actuation of the step just taken at t;
it keeps the previous state itself. Without sampling, the actuation port would report the
*next* step's u and the estimate would be off by the change of u per step (0.3 N in the
tests' free-motion transient, instead of 1e-13 N). Integrating the momentum balance over
the step, p − ∫Ṁv collapses to M(q_k)(v_{k+1} − v_k), so the step's mean external torque
is

    τ̂_{k+1} = M(q_k)(v_{k+1} − v_k)/h + C(q_k, v_k) v_k − τ_g(q_k) − τ_fe(q_k, v_k)
              − B u_{k+1} − d (v_k − v_{k+1}),

(τ_fe from `CalcForceElementsContribution` contains the explicit −d v_k; the last term swaps
it for SAP's implicit −d v_{k+1}), and the observer is the exact zero-order-hold
discretisation of ṙ = K_O (τ̂ − r):

    r_{k+1} = r_k + (1 − exp(−K_O h)) (τ̂_{k+1} − r_k).

This is exact for the plant's own non-contact dynamics: in free motion the estimate is zero
to rounding, and a constant external force is recovered with a pure first-order lag.

Force at the hand. Only the rows of the arm's joints (`velocity_indices`) are used, which
makes the estimator work on a subset of a larger plant (one arm of a humanoid with a
floating base and free objects): contact on links that the arm's joints do not move (the
torso, the other arm) does not enter those rows. With J the translational Jacobian of the
hand point P (world frame, columns of the arm's joints, 3 × n), τ_ext,arm ≈ Jᵀ F and

    F̂ = (J Jᵀ + λ² I)⁻¹ J r_arm       (damped least squares; bias λ²/(σ² + λ²) along a
                                        direction of singular value σ of J).

Lag and error sources, to be read with every plot of the estimate:

* First-order lag with time constant 1/K_O (default 20 ms), and no further delay: after
  the plant has stepped over [t_j, t_j + h], the estimator's state is exactly the ZOH
  response of ṙ = K_O (τ_ext − r) to the external torque applied up to t_j + h (a force
  applied from t_0 reads (1 − exp(−K_O (t − t_0))) of its value). A discrete consumer
  updating at the same instants (the 50 Hz impedance law) reads the estimator's state
  from before that instant's update, i.e. one plant step (2 ms) older, and then holds it
  for its own period (20 ms).
* Unmodelled effects all land in τ_ext, hence in F̂: joint friction and stiction, motor
  dynamics, model errors (masses, inertias) — the estimator uses the plant's *default*
  parameters, i.e. the robot's nominal model — and unmodelled loads such as a grasped
  object's weight (which correctly reads as an external force at the hand).
* Contact away from P: contact on any link the arm's joints move (forearm, fingers) is
  attributed to P through Jᵀ and therefore misread (exact only for forces through P).
* Joint-limit and other constraint forces of the discrete solver read as external torques.
* With more than 3 arm joints, torques in the null space of Jᵀ (e.g. an external moment)
  are discarded; with fewer, or near a singularity, F̂ is the damped least-squares fit.
* Exactness needs `period` equal to the plant's time step; with a longer period the
  step's actuation is taken as the period's (a warning is logged).
"""
from __future__ import annotations

import logging
import math

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces
from pydrake.systems.framework import LeafSystem

from common.errors import UserError

_log = logging.getLogger(__name__)

# Observer gain K_O [1/s]: time constant 1/K_O = 20 ms, one 50 Hz controller period, so the
# impedance law sees the estimate settle within a few of its samples while SAP's
# step-to-step contact chatter (500 Hz) is attenuated.
OBSERVER_GAIN_PER_S = 50.0
# Damping λ of the least-squares force fit [m]: bias < 0.25 % where J's smallest singular
# value is ≥ 0.1 m (a humanoid arm away from full stretch).
JACOBIAN_DAMPING_M = 0.005


# ---------------------------------------------------------------------------------------
# The math, as plain functions.


def observer_blend(observer_gain: float, period: float) -> float:
    """β = 1 − exp(−K_O h): exact ZOH step of ṙ = K_O (τ − r)."""
    return 1.0 - math.exp(-observer_gain * period)


def momentum_residual(M_rows: np.ndarray, v_prev: np.ndarray, v: np.ndarray, period: float,
                      tau_model_rows: np.ndarray) -> np.ndarray:
    """Mean external torque of one step: M(q_k) (v_{k+1} − v_k)/h − τ_model (selected rows)."""
    return M_rows @ (v - v_prev) / period - tau_model_rows


def observer_step(r: np.ndarray, tau_hat: np.ndarray, beta: float) -> np.ndarray:
    """r_{k+1} = r_k + β (τ̂ − r_k)."""
    return r + beta * (tau_hat - r)


def damped_least_squares_force(J: np.ndarray, tau: np.ndarray, damping: float) -> np.ndarray:
    """F minimising |Jᵀ F − τ|² + λ² |F|²: (J Jᵀ + λ² I)⁻¹ J τ."""
    JJt = J @ J.T + (damping ** 2) * np.eye(J.shape[0])
    return np.linalg.solve(JJt, J @ tau)


# ---------------------------------------------------------------------------------------
# The system.


class ExternalForceEstimator(LeafSystem):
    """
    .. pydrake_system::

        name: ExternalForceEstimator
        input_ports:
        - state
        - actuation
        output_ports:
        - F_ext
        - tau_ext
        - tau_hand

    Generalized-momentum observer → external force at a hand point, world frame.

    Inputs: ``state`` (the plant's full state [q; v], connect
    ``plant.get_state_output_port()``), ``actuation`` (the plant's net actuation, one entry
    per actuator, connect ``plant.get_net_actuation_output_port()``).

    Outputs (read discrete state, no direct feedthrough): ``F_ext`` (3-vector, N, force
    exerted by the environment on the hand at point P, world frame), ``tau_ext``
    (n-vector, the observer residual r on the arm's joints, in the order of
    `velocity_indices`), ``tau_hand`` (n-vector, Jᵀ F_ext: the part of tau_ext that the
    estimated force at P explains, same order).

    Periodic discrete update at ``period`` (default: the plant's time step), offset 0. The
    first update only records (q, v) (the plant has not stepped yet); estimates start at
    the second. The estimator keeps its own plant context (a member, holding the plant's
    default parameters) for M, C v, τ_g, τ_fe and J. See the module docstring for the
    observer, its lag and its error sources.
    """

    def __init__(self, *, plant, hand_frame, velocity_indices, p_HP=(0.0, 0.0, 0.0),
                 observer_gain: float = OBSERVER_GAIN_PER_S, period: float | None = None,
                 jacobian_damping: float = JACOBIAN_DAMPING_M, name: str | None = None):
        """
        Args:
            plant: the finalized MultibodyPlant the robot runs on (its model is "what the
                robot knows").
            hand_frame: the hand's Frame in `plant`.
            velocity_indices: indices into the plant's generalized velocities of the arm's
                joints (e.g. `joint.velocity_start()` of each arm joint).
            p_HP: the point P where the force is estimated, in the hand frame [m].
            observer_gain: K_O [1/s]; the estimate lags τ_ext with time constant 1/K_O.
            period: update period [s]; default (None) the plant's time step, required for a
                continuous plant.
            jacobian_damping: λ [m] of the damped least-squares force fit.
            name: system name (default "force_estimator_<model instance>_<hand frame>").
        """
        super().__init__()
        if not plant.is_finalized():
            raise UserError("ExternalForceEstimator: the plant must be finalized")
        if period is None:
            if plant.time_step() == 0.0:
                raise UserError("ExternalForceEstimator: period is required for a continuous plant")
            period = plant.time_step()
        if not (math.isfinite(period) and period > 0.0):
            raise UserError(f"ExternalForceEstimator: period must be positive, got {period!r}")
        if plant.time_step() > 0.0 and not math.isclose(period, plant.time_step(), rel_tol=1e-9):
            _log.warning("ExternalForceEstimator: period %g s differs from the plant step %g s; "
                         "the estimate is then approximate", period, plant.time_step())
        if not (math.isfinite(observer_gain) and observer_gain > 0.0):
            raise UserError(f"ExternalForceEstimator: observer_gain must be positive, got {observer_gain!r}")
        if not (math.isfinite(jacobian_damping) and jacobian_damping >= 0.0):
            raise UserError(f"ExternalForceEstimator: jacobian_damping must be ≥ 0, got {jacobian_damping!r}")
        nq, nv = plant.num_positions(), plant.num_velocities()
        indices = np.array(list(velocity_indices), dtype=int)
        if indices.size == 0 or len(set(indices.tolist())) != indices.size \
                or indices.min() < 0 or indices.max() >= nv:
            raise UserError(f"ExternalForceEstimator: velocity_indices must be distinct indices "
                            f"in [0, {nv}), got {list(velocity_indices)!r}")

        self._plant = plant
        self._plant_context = plant.CreateDefaultContext()
        self._hand_frame = hand_frame
        self._p_HP = np.asarray(p_HP, dtype=float).reshape(3)
        self._indices = indices
        self._period = float(period)
        self._observer_gain = float(observer_gain)
        self._beta = observer_blend(self._observer_gain, self._period)
        self._damping = float(jacobian_damping)
        self._nq = nq
        # Actuation → generalized forces, arm rows only.
        self._B_rows = plant.MakeActuationMatrix()[indices, :]
        # Joint damping per generalized velocity (SAP applies it implicitly).
        damping = np.zeros(nv)
        for joint_index in plant.GetJointIndices():
            joint = plant.get_joint(joint_index)
            if joint.num_velocities() > 0:
                damping[joint.velocity_start():joint.velocity_start() + joint.num_velocities()] = \
                    joint.default_damping_vector()
        self._damping_rows = damping[indices]
        self._forces = MultibodyForces(plant)
        instance_name = plant.GetModelInstanceName(hand_frame.model_instance())
        self.set_name(name or f"force_estimator_{instance_name}_{hand_frame.name()}")

        self._state_port = self.DeclareVectorInputPort("state", nq + nv)
        self._actuation_port = self.DeclareVectorInputPort(
            "actuation", plant.get_net_actuation_output_port().size())

        self._x_prev_index = self.DeclareDiscreteState(nq + nv)
        # 1.0 once (q, v) of a previous sample is stored.
        self._primed_index = self.DeclareDiscreteState(1)
        self._r_index = self.DeclareDiscreteState(indices.size)
        self._F_index = self.DeclareDiscreteState(3)
        self._tau_hand_index = self.DeclareDiscreteState(indices.size)

        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=self._period, offset_sec=0.0,
                                                update=self._update)
        self.DeclareForcedDiscreteUpdateEvent(self._update)

        self._F_ext_port = self.DeclareStateOutputPort("F_ext", self._F_index)
        self._tau_ext_port = self.DeclareStateOutputPort("tau_ext", self._r_index)
        self._tau_hand_port = self.DeclareStateOutputPort("tau_hand", self._tau_hand_index)

    # -- port getters and properties ------------------------------------------------------
    def get_state_input_port(self):
        return self._state_port

    def get_actuation_input_port(self):
        return self._actuation_port

    def get_F_ext_output_port(self):
        return self._F_ext_port

    def get_tau_ext_output_port(self):
        return self._tau_ext_port

    def get_tau_hand_output_port(self):
        return self._tau_hand_port

    @property
    def period(self) -> float:
        return self._period

    @property
    def time_constant(self) -> float:
        """1/K_O [s], the observer's first-order lag."""
        return 1.0 / self._observer_gain

    # -- the update -----------------------------------------------------------------------
    def _update(self, context, discrete_state):
        x = self._state_port.Eval(context)
        discrete_state.set_value(self._x_prev_index, x)
        if context.get_discrete_state(self._primed_index).get_value()[0] == 0.0:
            discrete_state.set_value(self._primed_index, [1.0])
            return
        u = self._actuation_port.Eval(context)
        x_prev = context.get_discrete_state(self._x_prev_index).get_value()
        nq, idx = self._nq, self._indices
        v_prev, v = x_prev[nq:], x[nq:]

        plant, pc = self._plant, self._plant_context
        plant.SetPositionsAndVelocities(pc, x_prev)
        M_rows = plant.CalcMassMatrix(pc)[idx, :]
        Cv = plant.CalcBiasTerm(pc)[idx]
        plant.CalcForceElementsContribution(pc, self._forces)
        # τ_g + τ_fe (gravity is a force element), including the explicit joint damping
        # −d v_k, which is swapped for SAP's implicit −d v_{k+1}.
        tau_elements = plant.CalcGeneralizedForces(pc, self._forces)[idx]
        tau_model = (self._B_rows @ u + tau_elements - Cv
                     + self._damping_rows * (v_prev[idx] - v[idx]))
        tau_hat = momentum_residual(M_rows, v_prev, v, self._period, tau_model)
        r = observer_step(context.get_discrete_state(self._r_index).get_value(), tau_hat, self._beta)

        J = plant.CalcJacobianTranslationalVelocity(
            pc, JacobianWrtVariable.kV, self._hand_frame, self._p_HP,
            plant.world_frame(), plant.world_frame())[:, idx]
        F = damped_least_squares_force(J, r, self._damping)
        discrete_state.set_value(self._r_index, r)
        discrete_state.set_value(self._F_index, F)
        discrete_state.set_value(self._tau_hand_index, J.T @ F)
