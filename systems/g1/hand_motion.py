"""Desired hand poses and gripper commands from a scenario's motion description."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.trajectories import PiecewisePose

from common.types import ARMS


@dataclass(frozen=True, kw_only=True)
class ArmPlan:
    """One arm's motion, in world: knot times and poses of the hand point H, and the
    gripper's close/open event times."""

    times: tuple[float, ...]
    poses: tuple[RigidTransform, ...]
    close_at: tuple[float, ...] = ()
    open_at: tuple[float, ...] = ()


def closing_fraction(t: float, close_at, open_at, ramp: float) -> float:
    """0 = open, 1 = closed. The last event before `t` decides; transitions ramp linearly
    over `ramp` seconds so the fingers do not slam. Events at t < 0 are already complete."""
    events = sorted([(tc, 1.0) for tc in close_at] + [(to, 0.0) for to in open_at])
    value = 0.0
    for te, target in events:
        if t < te:
            break
        start = value
        alpha = 1.0 if ramp <= 0 or te < 0 else min(1.0, (t - te) / ramp)
        value = start + alpha * (target - start)
    return value


class HandMotionSource(LeafSystem):
    """Desired hand poses (piecewise-linear in position, slerp in rotation between
    waypoints, held before the first and after the last) and gripper closing fractions.

    .. pydrake_system::

        name: HandMotionSource
        output_ports:
        - X_WD_left
        - X_WD_right
        - gripper_command
        - V_WD_left
        - V_WD_right

    ``X_WD_{side}`` is the desired pose of the hand point H in world (RigidTransform);
    ``V_WD_{side}`` its spatial velocity [ω; v] in world (6-vector; zero before the first
    and after the last waypoint);
    ``gripper_command`` is [left, right] closing fractions in [0, 1].
    """

    def __init__(self, *, plans: dict[str, ArmPlan], gripper_ramp: float):
        super().__init__()
        self._plans = plans
        self._ramp = float(gripper_ramp)
        self._trajectories = {}
        for side in ARMS:
            plan = plans[side]
            times, poses = list(plan.times), list(plan.poses)
            if len(times) == 1:  # PiecewisePose needs two knots
                times, poses = [times[0], times[0] + 1.0], [poses[0], poses[0]]
            self._trajectories[side] = PiecewisePose.MakeLinear(times, poses)
        self._pose_ports = {
            side: self.DeclareAbstractOutputPort(
                f"X_WD_{side}", lambda: Value(RigidTransform()),
                lambda context, value, side=side: value.set_value(self.desired_pose(side, context.get_time())),
                prerequisites_of_calc={self.time_ticket()},
            )
            for side in ARMS
        }
        self._gripper_port = self.DeclareVectorOutputPort(
            "gripper_command", 2, self._calc_gripper, prerequisites_of_calc={self.time_ticket()})
        self._velocity_ports = {
            side: self.DeclareVectorOutputPort(
                f"V_WD_{side}", 6,
                lambda context, output, side=side: output.SetFromVector(
                    self.desired_velocity(side, context.get_time())),
                prerequisites_of_calc={self.time_ticket()},
            )
            for side in ARMS
        }

    def desired_pose(self, side: str, t: float) -> RigidTransform:
        traj = self._trajectories[side]
        t = float(np.clip(t, traj.start_time(), traj.end_time()))
        return traj.GetPose(t)

    def desired_velocity(self, side: str, t: float) -> np.ndarray:
        traj = self._trajectories[side]
        if not traj.start_time() <= t < traj.end_time():
            return np.zeros(6)
        return np.asarray(traj.GetVelocity(t)).reshape(6)

    def _calc_gripper(self, context, output: BasicVector):
        t = context.get_time()
        output.SetFromVector([
            closing_fraction(t, self._plans[s].close_at, self._plans[s].open_at, self._ramp) for s in ARMS
        ])

    def get_pose_output_port(self, side: str):
        return self._pose_ports[side]

    def get_velocity_output_port(self, side: str):
        return self._velocity_ports[side]

    def get_gripper_output_port(self):
        return self._gripper_port
