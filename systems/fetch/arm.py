"""FetchArm: the pick / place phase sequencer for the Fetch arm (a LeafSystem).

When a new ArmCommand arrives it plans the phases (skills/fetch/arm.py: solve_arm_command,
the IK search over yaws and pre-pose heights, then plan_pick / plan_place) and then, phase by
phase, moves the torso + arm in joint space between postures or the tool in straight Cartesian
lines through
differential IK (systems/fetch/tool_ik.py: approach, descend, lift), and commands the fingers.

The top-down tool turns to the commanded grasp yaw (perception: across a box's short side),
taking the equivalent yaw (mod pi) nearest the base's. The pre-grasp / pre-place pose and the
lift / retreat are raised over an obstacle beside the target (ArmCommand.clear_z, e.g. a
headboard next to the object), so the joint-space swing in and out passes above it.

Grasps are real contact grasps: the two finger boxes squeeze the object through the plant's
hydroelastic contact (friction 1.0); nothing welds the object to the hand. A pick succeeds
when, after lifting, the fingers are still held apart by something (proprioception only).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from models.fetch.robot import (
    ARM8,
    CARRY,
    FINGER_OPEN,
    FINGERS,
    FetchKinematics,
    tool_rotation,
)
from skills.fetch.arm import ArmParams, _smooth, solve_arm_command
from skills.fetch.types import ArmCommand, ArmPhase, ArmState
from vlm.fetch.actions import ActionResult, Outcome


class FetchArm(LeafSystem):
    """Runs one pick or place at a time.

    .. pydrake_system::

        name: FetchArm
        input_ports:
        - command
        - robot_state
        - ik_positions
        output_ports:
        - X_WE_desired
        - use_robot_state
        - arm_desired
        - gripper_desired
        - state

    `command` is an ArmCommand; `robot_state` the Fetch state [q; v]; `ik_positions` the
    differential IK integrator's joint positions (the control plant's q, JOINTS order).
    `X_WE_desired` and `use_robot_state` drive the integrator
    (tool frame `grip_frame` in the world); `arm_desired` is torso + 7 arm joint targets (8),
    `gripper_desired` the two finger targets. IK for the pre-grasp posture runs in the event
    that accepts a command; outputs read state, time and (in Cartesian phases) the integrator.
    """

    def __init__(self, *, kinematics: FetchKinematics, params: ArmParams, initial_q8=CARRY):
        super().__init__()
        self._kin = kinematics
        self._p = params
        self._i8 = [kinematics.q_index[n] for n in ARM8]
        self._if = [kinematics.q_index[n] for n in FINGERS]
        # Sizes from the control plant (same robot as in the world plant).
        self._nq = kinematics.plant.num_positions()
        init = ArmState(q_hold=tuple(float(v) for v in initial_q8), gripper=FINGER_OPEN)
        self._state = self.DeclareAbstractState(AbstractValue.Make(init))
        self._command = self.DeclareAbstractInputPort("command", AbstractValue.Make(ArmCommand()))
        self._robot_state = self.DeclareVectorInputPort("robot_state", kinematics.plant.num_multibody_states())
        self._ik = self.DeclareVectorInputPort("ik_positions", self._nq)
        st = {self.abstract_state_ticket(self._state), self.time_ticket()}
        self._X_WE_desired = self.DeclareAbstractOutputPort(
            "X_WE_desired", lambda: AbstractValue.Make(RigidTransform()), self._calc_X_WE, prerequisites_of_calc=st)
        self._use_robot_state = self.DeclareAbstractOutputPort(
            "use_robot_state", lambda: AbstractValue.Make(True), self._calc_use_robot_state, prerequisites_of_calc=st)
        self._arm_desired = self.DeclareVectorOutputPort("arm_desired", len(ARM8), self._calc_arm,
                                                         prerequisites_of_calc=st | {self._ik.ticket()})
        self._gripper_desired = self.DeclareVectorOutputPort("gripper_desired", len(FINGERS), self._calc_gripper,
                                                             prerequisites_of_calc=st)
        self._state_port = self.DeclareStateOutputPort("state", self._state)
        self.DeclarePeriodicUnrestrictedUpdateEvent(params.period, 0.0, self._update)

    # -- ports ----------------------------------------------------------------------------
    def get_command_input_port(self):
        return self._command

    def get_robot_state_input_port(self):
        return self._robot_state

    def get_ik_positions_input_port(self):
        return self._ik

    def get_X_WE_desired_output_port(self):
        return self._X_WE_desired

    def get_use_robot_state_output_port(self):
        return self._use_robot_state

    def get_arm_desired_output_port(self):
        return self._arm_desired

    def get_gripper_desired_output_port(self):
        return self._gripper_desired

    def get_state_output_port(self):
        return self._state_port

    # -- events ---------------------------------------------------------------------------
    def _update(self, context, state):
        s: ArmState = context.get_abstract_state(self._state).get_value()
        cmd: ArmCommand = self._command.Eval(context)
        x = np.asarray(self._robot_state.Eval(context))
        t = context.get_time()
        if cmd.seq > s.seq:
            s = self._start(cmd, x, t, s, context)
        elif s.active:
            s = self._advance(s, x, t, context)
        state.get_mutable_abstract_state(self._state).set_value(s)
        return EventStatus.Succeeded()

    def _start(self, cmd: ArmCommand, x, t, s: ArmState, context) -> ArmState:
        q = x[:self._nq]
        sol = solve_arm_command(self._kin, self._p, cmd, q, finger_gap=min(float(x[i]) for i in self._if))
        base = replace(s, seq=cmd.seq, kind=cmd.kind, yaw=sol.yaw, result=None, success=False)
        if sol.failure:
            return replace(base, active=False, result=sol.failure)
        s = replace(base, plan=sol.plan, index=0, active=True)
        return self._enter(s, 0, x, t, context)

    def _enter(self, s: ArmState, index: int, x, t, context) -> ArmState:
        if index >= len(s.plan):
            return self._finish(s, x)
        ph = s.plan[index]
        q8 = tuple(float(x[i]) for i in self._i8)
        p_from = tuple(float(v) for v in self._kin.X_WT(x[:self._nq]).translation())
        if ph.kind == "joint":
            delta = max(abs(a - b) for a, b in zip(ph.q_to, q8))
            ph = replace(ph, duration=max(self._p.min_joint_time, delta / self._p.joint_speed))
        elif ph.kind == "cart":
            dist = float(np.linalg.norm(np.subtract(ph.p_to, p_from)))
            ph = replace(ph, duration=max(self._p.min_tool_time, dist / self._p.tool_speed))
        plan = s.plan[:index] + (ph,) + s.plan[index + 1:]
        # Joint phases start from the last command (continuity); Cartesian ones from the tool.
        q_start = s.q_hold if (ph.kind == "joint" and s.q_hold) else q8
        return replace(s, plan=plan, index=index, t_phase=t, q_from=q_start, p_from=p_from,
                       gripper=ph.gripper, gripper_from=s.gripper)

    def _advance(self, s: ArmState, x, t, context) -> ArmState:
        ph = s.plan[s.index]
        if ph.kind == "check":
            gaps = [float(x[i]) for i in self._if]
            if min(gaps) < self._p.empty_gap:
                # Nothing held: open, go back to the tuck and report.
                fail = (ArmPhase(kind="joint", name="stow", q_to=CARRY, gripper=FINGER_OPEN),)
                s = replace(s, plan=s.plan[:s.index + 1] + fail, result=ActionResult(Outcome.CLOSED_ON_NOTHING),
                            success=False)
        if t - s.t_phase < ph.duration:
            return s
        # Phase done: remember where the arm was commanded to be.
        q_hold = s.q_hold
        if ph.kind == "joint":
            q_hold = tuple(ph.q_to)
        else:
            ik = np.asarray(self._ik.Eval(context))
            q_hold = tuple(float(ik[i]) for i in self._i8)
        s = replace(s, q_hold=q_hold)
        return self._enter(s, s.index + 1, x, t, context)

    def _finish(self, s: ArmState, x) -> ArmState:
        if s.result is not None:  # a failure was reported on the way
            return replace(s, index=len(s.plan), active=False)
        if s.kind == "pick":
            msg = ActionResult(Outcome.PICKED)
        else:
            msg = ActionResult(Outcome.PLACED)
        return replace(s, index=len(s.plan), active=False, result=msg, success=True)

    # -- outputs --------------------------------------------------------------------------
    def _phase(self, context):
        s: ArmState = context.get_abstract_state(self._state).get_value()
        if s.active and s.index < len(s.plan):
            return s, s.plan[s.index]
        return s, None

    def _calc_X_WE(self, context, output):
        s, ph = self._phase(context)
        if ph is None or ph.kind == "joint":
            p = np.asarray(s.p_from)
        elif ph.kind == "cart":
            a = _smooth((context.get_time() - s.t_phase) / ph.duration)
            p = np.asarray(s.p_from) + a * (np.asarray(ph.p_to) - np.asarray(s.p_from))
        else:
            p = np.asarray(ph.p_to)
        output.set_value(RigidTransform(tool_rotation(s.yaw), p))

    def _calc_use_robot_state(self, context, output):
        s, ph = self._phase(context)
        output.set_value(ph is None or ph.kind == "joint")

    def _calc_arm(self, context, output: BasicVector):
        s, ph = self._phase(context)
        if ph is None:
            output.SetFromVector(np.asarray(s.q_hold))
        elif ph.kind == "joint":
            a = _smooth((context.get_time() - s.t_phase) / ph.duration)
            q0, q1 = np.asarray(s.q_from), np.asarray(ph.q_to)
            output.SetFromVector(q0 + a * (q1 - q0))
        else:
            ik = np.asarray(self._ik.Eval(context))
            output.SetFromVector(ik[self._i8])

    def _calc_gripper(self, context, output: BasicVector):
        # Grip phases ramp the fingers (a slow, even opening does not push the object).
        s, ph = self._phase(context)
        g = s.gripper
        if ph is not None and ph.kind == "grip":
            a = _smooth((context.get_time() - s.t_phase) / (0.8 * ph.duration))
            g = s.gripper_from + a * (s.gripper - s.gripper_from)
        output.SetFromVector(np.full(len(FINGERS), g))
