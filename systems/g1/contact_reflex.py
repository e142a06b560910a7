"""Contact reflex: an arm that meets an unexpected force stops pushing.

The admittance law (systems/g1/impedance.py) yields to the estimated external force, but
only by e = F/K: a plan that runs 10 cm into an obstacle still presses with K · 10 cm, and
in contact with a stiff block the loop (estimator lag, the 50 Hz law, differential IK and
the joint PD in series) rings at ~3 Hz with ±15 cm offsets and 100-200 N peaks
(docs/g1_compliance.md). The reflex bounds that: per arm, when the estimated force at the
hand exceeds the arm's force limit while the plan does not expect contact, the arm's
desired pose is latched at the compliant pose of that instant moved `retreat` metres along
the estimated force (away from what pushes), and its gripper command is held where it is
(a gripper that had not started closing stays open). The latch holds to the end of the run:
the task may then fail, but nothing is crushed.

* **Planned contact phase** (`planned_contact_start`), from the arm's plan alone: an arm
  that closes its gripper during the run expects contact from `grasp_lead` seconds before
  its first close (the fingers straddle the object); an arm that closes nothing (a tool or
  a closed hand held from the start) expects it from the start of the segment that
  descends to its lowest waypoint (within `TARGET_TOLERANCE`); an arm whose plan never
  moves expects none. Before that time the reflex is armed; from it on it is not (contact
  is then the task's own, and the admittance law alone governs it).
* **Force limit** (`force_limit`), from the retrieved gains, the only task knowledge the
  controller has: the force at which the admittance has yielded `max_deviation` from the
  plan along its softest axis, K_min · max_deviation (not below `min_force`). With the
  database's K 1.5-6 and 2.5 cm this is 3.75-15 N.

Everything is decided in a periodic discrete update (the force estimate is a state
output, the latch and the hold pose are state); the outputs read the latch.
"""
from __future__ import annotations

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from common.types import ARMS, ControlParameters

# A waypoint within this height [m] of the plan's lowest counts as reaching it (the
# perturbation module's obstacle placement uses the same tolerance for its target).
TARGET_TOLERANCE = 0.025
# Phase names reported with a reflex event.
APPROACH = "approach (no contact planned)"
NO_PLAN = "holding (no motion planned)"


def planned_contact_start(times, positions_z, close_at, *, grasp_lead: float) -> float:
    """The time [s] from which the arm's plan expects contact (inf: never).

    `times`, `positions_z`: the plan's knot times and hand-point heights (world);
    `close_at`: its gripper close events (t < 0: closed before the run starts)."""
    closes = [t for t in close_at if t >= 0.0]
    if closes:
        return max(0.0, min(closes) - grasp_lead)
    if len(times) < 2:
        return float("inf")
    z = np.asarray(positions_z, dtype=float)
    lowest = float(z[1:].min())
    for k in range(1, len(times)):
        if z[k] <= lowest + TARGET_TOLERANCE:
            return float(times[k - 1])
    return float("inf")


def force_limit(K_paper, *, k_si_per_unit: float, max_deviation: float, min_force: float) -> float:
    """The reflex threshold [N]: K_min (SI) · max_deviation, at least min_force."""
    return max(float(min_force), float(np.min(K_paper)) * k_si_per_unit * float(max_deviation))


class ContactReflex(LeafSystem):
    """
    .. pydrake_system::

        name: contact_reflex
        input_ports:
        - control_parameters
        - gripper_command
        - X_WD_left
        - X_WC_left
        - F_ext_left
        - X_WD_right
        - X_WC_right
        - F_ext_right
        output_ports:
        - X_WD_left
        - X_WD_right
        - gripper_command
        - reflex

    Per arm: ``X_WD_{side}`` (planned desired hand pose), ``X_WC_{side}`` (the impedance
    law's compliant pose), ``F_ext_{side}`` (estimated force at the hand, N, world);
    ``gripper_command`` [left, right] closing fractions; ``control_parameters`` (the
    retrieved K of each arm sets its force limit). Outputs: the desired poses and gripper
    command, passed through until an arm's reflex latches, then held (see the module
    docstring); ``reflex``: [latched, time, |F|, F_x, F_y, F_z] per arm (left, then right).
    """

    def __init__(self, *, contact_start: dict[str, float], k_si_per_unit: float, max_deviation: float,
                 min_force: float, retreat: float, period: float, name: str = "contact_reflex"):
        super().__init__()
        self.set_name(name)
        self._start = {side: float(contact_start[side]) for side in ARMS}
        self._k_scale = float(k_si_per_unit)
        self._max_dev = float(max_deviation)
        self._min_force = float(min_force)
        self._retreat = float(retreat)
        self._params = self.DeclareAbstractInputPort("control_parameters", AbstractValue.Make(object()))
        self._gripper_in = self.DeclareVectorInputPort("gripper_command", 2)
        self._X_WD_in, self._X_WC_in, self._F_in = {}, {}, {}
        for side in ARMS:
            self._X_WD_in[side] = self.DeclareAbstractInputPort(f"X_WD_{side}", Value(RigidTransform()))
            self._X_WC_in[side] = self.DeclareAbstractInputPort(f"X_WC_{side}", Value(RigidTransform()))
            self._F_in[side] = self.DeclareVectorInputPort(f"F_ext_{side}", 3)
        # Per arm: [latched, time, |F|, Fx, Fy, Fz, gripper fraction held, hold pose (x, y, z,
        # qw, qx, qy, qz)].
        self._n = 14
        self._state = self.DeclareDiscreteState(np.zeros(self._n * len(ARMS)))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareForcedDiscreteUpdateEvent(self._update)
        for side in ARMS:
            self.DeclareAbstractOutputPort(
                f"X_WD_{side}", lambda: Value(RigidTransform()),
                lambda context, value, side=side: value.set_value(self._pose(context, side)))
        self.DeclareVectorOutputPort("gripper_command", 2, self._calc_gripper)
        self.DeclareVectorOutputPort("reflex", 6 * len(ARMS), self._calc_reflex,
                                     prerequisites_of_calc={self.xd_ticket()})

    def _arm_state(self, context, side):
        k = ARMS.index(side)
        return context.get_discrete_state(self._state).get_value()[k * self._n:(k + 1) * self._n]

    def limit(self, context, side) -> float:
        params: ControlParameters = self._params.Eval(context)
        return force_limit(params.arm(side).K, k_si_per_unit=self._k_scale,
                           max_deviation=self._max_dev, min_force=self._min_force)

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value().copy()
        t = context.get_time()
        gripper = self._gripper_in.Eval(context)
        for k, side in enumerate(ARMS):
            s = x[k * self._n:(k + 1) * self._n]
            if s[0] or t >= self._start[side]:
                continue
            F = np.asarray(self._F_in[side].Eval(context), dtype=float)
            f = float(np.linalg.norm(F))
            if f <= self.limit(context, side):
                continue
            X_WC: RigidTransform = self._X_WC_in[side].Eval(context)
            p = X_WC.translation() + self._retreat * F / f
            q = X_WC.rotation().ToQuaternion().wxyz()
            s[:] = np.concatenate([[1.0, t, f], F, [gripper[k]], p, q])
        discrete_state.get_mutable_vector(self._state).SetFromVector(x)

    def _pose(self, context, side) -> RigidTransform:
        s = self._arm_state(context, side)
        if not s[0]:
            return self._X_WD_in[side].Eval(context)
        q = s[10:14]
        return RigidTransform(Quaternion(q / np.linalg.norm(q)), s[7:10])

    def _calc_gripper(self, context, output: BasicVector):
        g = np.array(self._gripper_in.Eval(context), dtype=float)
        for k, side in enumerate(ARMS):
            s = self._arm_state(context, side)
            if s[0]:
                g[k] = s[6]
        output.SetFromVector(g)

    def _calc_reflex(self, context, output: BasicVector):
        output.SetFromVector(np.concatenate([self._arm_state(context, side)[:6] for side in ARMS]))

    def event(self, context, side: str | None = None) -> dict | None:
        """The first latched reflex ({arm, time, force, F, phase, limit}), or None; `side`
        restricts it to one arm."""
        found = []
        for s in ARMS if side is None else [side]:
            st = self._arm_state(context, s)
            if st[0]:
                phase = APPROACH if np.isfinite(self._start[s]) else NO_PLAN
                found.append({"arm": s, "time": float(st[1]), "force": float(st[2]),
                              "F": [float(v) for v in st[3:6]], "phase": phase,
                              "limit": self.limit(context, s), "contact_planned_from": self._start[s]
                              if np.isfinite(self._start[s]) else None})
        return min(found, key=lambda e: e["time"]) if found else None
