"""The Fetch arm's pick and place plans, plain Python: the arm's parameters (ArmParams), the
phase sequences of a pick and a place (plan_pick, plan_place), the height the swing in
and out must clear (pre_height), and the IK search that turns an ArmCommand into a plan or
a failure outcome (solve_arm_command). systems/fetch/arm.py (FetchArm) executes the plans; the
kinematic episode generator (skills/fetch/kinematic.py) uses the search's yaw and verdict.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from models.fetch.robot import CARRY, FINGER_CLOSED, FINGER_OPEN
from skills.fetch.geometry import yaw_near
from skills.fetch.types import ArmCommand, ArmPhase
from vlm.fetch.actions import ActionResult, Outcome


@dataclass(frozen=True, kw_only=True)
class ArmParams:
    # Height of the pre-grasp / pre-place pose above the target [m].
    approach_height: float = 0.12
    # Lift after grasping / releasing [m].
    lift_height: float = 0.15
    # Release height of the object's bottom above the estimated surface [m]; slightly
    # negative: the object is set down (the arm's PD gives) before the fingers open, so a
    # tall object held a little tilted does not drop and topple.
    release_clearance: float = -0.005
    # Joint-space speed [rad/s or m/s] and minimum duration [s].
    joint_speed: float = 0.8
    min_joint_time: float = 1.5
    # Cartesian tool speed [m/s] and minimum duration [s].
    tool_speed: float = 0.08
    min_tool_time: float = 1.0
    # Time to close / open the fingers [s].
    grip_time: float = 1.2
    # A finger closer than this to fully closed means "nothing between the fingers" [m].
    empty_gap: float = 0.003
    # Event period [s]; also the differential IK integrator's time step.
    period: float = 0.02
    # Margin of the open fingertips (pick) or the held object's bottom (place) over the
    # highest obstacle beside the target (ArmCommand.clear_z) during the swing in and out [m].
    clear_margin: float = 0.08
    # The pre-grasp / pre-place pose is raised for an obstacle up to this much over the
    # target [m]; a taller one (a wall) cannot be cleared, the nominal approach is used.
    max_raise: float = 0.5
    # The grip point is this far above the fingertips [m] (the finger boxes reach 0.019 m
    # past the tool frame).
    fingertip_below_tool: float = 0.019



def plan_pick(params: ArmParams, p_grasp, q_pre, *, lift_z: float | None = None) -> tuple[ArmPhase, ...]:
    """Raise, pre-grasp, descend, close, lift (by lift_height, or to lift_z if higher), check,
    carry."""
    p = np.asarray(p_grasp, dtype=float)
    up = p + (0, 0, params.lift_height)
    if lift_z is not None and lift_z > up[2]:
        up[2] = lift_z
    return (
        ArmPhase(kind="joint", name="raise", q_to=CARRY, gripper=FINGER_OPEN),
        ArmPhase(kind="joint", name="pre-grasp", q_to=q_pre, gripper=FINGER_OPEN),
        ArmPhase(kind="cart", name="descend", p_to=tuple(p), gripper=FINGER_OPEN),
        ArmPhase(kind="grip", name="close", p_to=tuple(p), gripper=FINGER_CLOSED, duration=params.grip_time),
        ArmPhase(kind="cart", name="lift", p_to=tuple(up), gripper=FINGER_CLOSED),
        ArmPhase(kind="check", name="check", p_to=tuple(up), gripper=FINGER_CLOSED, duration=0.1),
        ArmPhase(kind="joint", name="carry", q_to=CARRY, gripper=FINGER_CLOSED),
    )



def plan_place(params: ArmParams, p_release, q_pre, *, lift_z: float | None = None) -> tuple[ArmPhase, ...]:
    """Raise, pre-place, lower, open, retreat (by lift_height, or to lift_z if higher), stow."""
    p = np.asarray(p_release, dtype=float)
    up = p + (0, 0, params.lift_height)
    if lift_z is not None and lift_z > up[2]:
        up[2] = lift_z
    return (
        ArmPhase(kind="joint", name="raise", q_to=CARRY, gripper=FINGER_CLOSED),
        ArmPhase(kind="joint", name="pre-place", q_to=q_pre, gripper=FINGER_CLOSED),
        ArmPhase(kind="cart", name="lower", p_to=tuple(p), gripper=FINGER_CLOSED),
        ArmPhase(kind="grip", name="open", p_to=tuple(p), gripper=FINGER_OPEN, duration=params.grip_time),
        ArmPhase(kind="cart", name="retreat", p_to=tuple(up), gripper=FINGER_OPEN),
        ArmPhase(kind="joint", name="stow", q_to=CARRY, gripper=FINGER_OPEN),
    )



def pre_height(params: ArmParams, target_z: float, clear_z: float | None, low_below_tool: float) -> float:
    """Tool height of the pre-grasp / pre-place pose (and of the lift / retreat): the nominal
    `approach_height` over the target, raised so that the lowest part (`low_below_tool` under
    the tool frame) passes `clear_margin` over an obstacle at `clear_z`, unless that is more
    than `max_raise` over the target (a wall: not cleared anyway)."""
    z = target_z + params.approach_height
    if clear_z is not None:
        need = clear_z + params.clear_margin + low_below_tool
        if z < need <= target_z + params.max_raise:
            z = need
    return float(z)



def _smooth(tau: float) -> float:
    tau = min(max(tau, 0.0), 1.0)
    return 3 * tau ** 2 - 2 * tau ** 3



@dataclass(frozen=True, kw_only=True)
class ArmSolution:
    # Tool yaw of the top-down orientation [rad] (on failure: the first candidate).
    yaw: float
    # The phases (empty on failure) and the failure outcome (None on success).
    plan: tuple[ArmPhase, ...] = ()
    failure: ActionResult | None = None
    # The tool target of the descend / lower phase (pick: the grasp point; place: the
    # release point) in W [m].
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)


def solve_arm_command(kin, params: ArmParams, cmd: ArmCommand, q, *, finger_gap: float) -> ArmSolution:
    """The IK search of a pick or place: tool yaw candidates (a pick's commanded yaw, the
    equivalent nearest the base's, the same turned by pi, then the base's), a pre-pose raised
    over an obstacle beside the target (else the nominal one), the target itself, and the
    lift / retreat height; `kin` a FetchKinematics, `q` the robot's positions (JOINTS order),
    `finger_gap` the smaller finger opening [m] (a place with an empty gripper fails)."""
    base_yaw = float(q[kin.q_index["base_yaw_joint"]])
    yaws = [base_yaw]
    if cmd.kind == "pick" and cmd.yaw is not None:
        # The equivalent grasp with the least wrist turn, then the same grasp turned by pi
        # (the wrist roll may run out of range one way), then the base's yaw (a grasp off
        # the object's axis beats none).
        y0 = yaw_near(float(cmd.yaw), base_yaw)
        yaws = [y0, y0 + (math.pi if y0 < base_yaw else -math.pi), base_yaw]
    if cmd.kind == "pick":
        target = np.asarray(cmd.p_W, dtype=float)
        # The lowest part swinging over an obstacle: the open fingertips on the way in,
        # the object's bottom on the way out.
        low_below_tool = params.fingertip_below_tool
        low_when_lifted = max(cmd.grip_above_bottom, params.fingertip_below_tool)
    elif cmd.kind == "place":
        if finger_gap < params.empty_gap:
            return ArmSolution(yaw=yaws[0], failure=ActionResult(Outcome.GRIPPER_EMPTY))
        target = np.asarray(cmd.p_W, dtype=float) + (0, 0, cmd.grip_above_bottom + params.release_clearance)
        # ... the held object's bottom on the way in, the fingertips on the way out.
        low_below_tool = max(cmd.grip_above_bottom, params.fingertip_below_tool)
        low_when_lifted = params.fingertip_below_tool
    else:
        return ArmSolution(yaw=yaws[0], failure=ActionResult(Outcome.UNKNOWN_ARM_COMMAND, kind=cmd.kind))
    raised = pre_height(params, float(target[2]), cmd.clear_z, low_below_tool)
    nominal = float(target[2] + params.approach_height)
    found = None
    for yaw in yaws:
        # A pre-pose raised over an obstacle first; out of reach, the nominal one.
        for pre_z in ([raised, nominal] if raised > nominal else [nominal]):
            q_pre = kin.solve_tool_ik(q, (target[0], target[1], pre_z), yaw)
            if q_pre is not None:
                break
        q_low = kin.solve_tool_ik(q, target, yaw, q_seed8=q_pre) if q_pre is not None else None
        if q_low is not None:
            found = (yaw, pre_z, q_pre)
            break
    where = tuple(float(v) for v in target)
    if found is None:
        return ArmSolution(yaw=yaws[0], failure=ActionResult.out_of_reach(cmd.kind, target), target=where)
    yaw, pre_z, q_pre = found
    # The lift / retreat: over the obstacle with what hangs under the tool then, if the
    # arm reaches that high; else as high as the pre-pose.
    lift_z = max(pre_z, pre_height(params, float(target[2]), cmd.clear_z, low_when_lifted))
    if lift_z > pre_z and kin.solve_tool_ik(q, (target[0], target[1], lift_z), yaw, q_seed8=q_pre) is None:
        lift_z = pre_z
    plan = (plan_pick(params, target, q_pre, lift_z=lift_z) if cmd.kind == "pick"
            else plan_place(params, target, q_pre, lift_z=lift_z))
    return ArmSolution(yaw=float(yaw), plan=plan, target=where)
