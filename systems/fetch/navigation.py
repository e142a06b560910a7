"""FetchNavigation: the base's navigation skill (a LeafSystem). When a new NavCommand arrives
it plans a path in an event (skills/fetch/navigation.py: GridPlanner, make_segments) and
then outputs the desired base (x, y, yaw) and head state of the time-parameterised path.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from common.angles import wrap_angle
from models.fetch.robot import BASE, HEAD, JOINTS
from skills.fetch.geometry import head_look_at
from skills.fetch.navigation import (
    GridPlanner,
    NavParams,
    evaluate_segments,
    make_segments,
)
from skills.fetch.types import NavCommand, NavState
from vlm.fetch.actions import ActionResult, Outcome


class FetchNavigation(LeafSystem):
    """Plans and drives the base to the free spot nearest a world point.

    .. pydrake_system::

        name: FetchNavigation
        input_ports:
        - command
        - robot_state
        output_ports:
        - base_desired
        - head_desired
        - state

    `command` is a NavCommand (abstract); `robot_state` the Fetch state [q; v] (the plant's
    `fetch_state`, `robot_state_size` entries; by default two per joint of JOINTS).
    `base_desired` is [x, y, yaw, vx, vy, vyaw] for the base PD actuators; `head_desired`
    [pan, tilt]. Planning happens in a periodic unrestricted update when a command with a
    new seq arrives; the outputs read state (and time) only.
    """

    def __init__(self, *, planner: GridPlanner, params: NavParams, initial_pose, robot_q_index: dict,
                 robot_state_size: int | None = None):
        super().__init__()
        self._planner = planner
        self._p = params
        self._iq = robot_q_index  # joint name -> index in robot q
        # [q; v] with one dof per joint (the station passes the plant's size).
        nx = robot_state_size if robot_state_size is not None else 2 * len(JOINTS)
        init = NavState(hold=tuple(float(v) for v in initial_pose),
                        head_final=(0.0, params.driving_tilt), head_driving=(0.0, params.driving_tilt))
        self._state = self.DeclareAbstractState(AbstractValue.Make(init))
        self._command = self.DeclareAbstractInputPort("command", AbstractValue.Make(NavCommand()))
        self._robot_state = self.DeclareVectorInputPort("robot_state", nx)
        st = {self.abstract_state_ticket(self._state), self.time_ticket()}
        self._base_desired = self.DeclareVectorOutputPort("base_desired", 2 * len(BASE), self._calc_base,
                                                          prerequisites_of_calc=st)
        self._head_desired = self.DeclareVectorOutputPort("head_desired", len(HEAD), self._calc_head,
                                                          prerequisites_of_calc=st)
        self._state_port = self.DeclareStateOutputPort("state", self._state)
        self.DeclarePeriodicUnrestrictedUpdateEvent(params.period, 0.0, self._update)

    # -- ports ----------------------------------------------------------------------------
    def get_command_input_port(self):
        return self._command

    def get_robot_state_input_port(self):
        return self._robot_state

    def get_base_desired_output_port(self):
        return self._base_desired

    def get_head_desired_output_port(self):
        return self._head_desired

    def get_state_output_port(self):
        return self._state_port

    def _base_q(self, x):
        return np.array([x[self._iq["base_x_joint"]], x[self._iq["base_y_joint"]], x[self._iq["base_yaw_joint"]]])

    def _update(self, context, state):
        s: NavState = context.get_abstract_state(self._state).get_value()
        cmd: NavCommand = self._command.Eval(context)
        x = self._robot_state.Eval(context)
        t = context.get_time()
        if cmd.seq > s.seq:
            s = self._start(cmd, x, t, s)
        elif s.active:
            s = self._check(s, x, t)
        state.get_mutable_abstract_state(self._state).set_value(s)
        return EventStatus.Succeeded()

    def _start(self, cmd: NavCommand, x, t: float, s: NavState) -> NavState:
        q = self._base_q(x)
        target = np.asarray(cmd.p_W, dtype=float)
        pts = self._planner.plan(q[:2], target, max_goal_distance=self._p.max_goal_distance)
        if pts is None:
            return replace(s, seq=cmd.seq, segments=(), hold=tuple(q), active=False,
                           result=ActionResult(Outcome.NAV_NO_SPOT), success=False)
        end = pts[-1]
        d = target[:2] - end
        final_yaw = math.atan2(d[1], d[0]) if np.linalg.norm(d) > 0.05 else q[2]
        segs = make_segments(t, tuple(q), pts, final_yaw, self._p)
        torso = x[self._iq["torso_lift_joint"]]
        head_final = head_look_at(end, final_yaw, torso, target) if np.linalg.norm(d) > 0.05 \
            else (0.0, self._p.driving_tilt)
        return replace(s, seq=cmd.seq, segments=segs, hold=tuple(segs[-1].end), active=True,
                       head_final=head_final, result=None, success=False)

    def _check(self, s: NavState, x, t: float) -> NavState:
        end = s.segments[-1]
        if t < end.t1:
            return s
        q = self._base_q(x)
        err_p = math.hypot(q[0] - end.end[0], q[1] - end.end[1])
        err_yaw = abs(wrap_angle(q[2] - end.end[2]))
        head = np.array([x[self._iq["head_pan_joint"]], x[self._iq["head_tilt_joint"]]])
        err_head = float(np.max(np.abs(head - np.asarray(s.head_final))))
        if err_p < self._p.tol_position and err_yaw < self._p.tol_yaw and err_head < self._p.tol_head:
            return replace(s, active=False, success=True,
                           result=ActionResult.nav_succeeded(q[0], q[1]))
        if t > end.t1 + self._p.settle_timeout:
            return replace(s, active=False, success=False,
                           result=ActionResult.nav_stopped(err_p))
        return s

    def _calc_base(self, context, output: BasicVector):
        s: NavState = context.get_abstract_state(self._state).get_value()
        q, v = evaluate_segments(s.segments, s.hold, context.get_time())
        output.SetFromVector(np.concatenate([q, v]))

    def _calc_head(self, context, output: BasicVector):
        s: NavState = context.get_abstract_state(self._state).get_value()
        t = context.get_time()
        # The head turns to the target during the final turn in place.
        if s.segments and t < s.segments[-1].t0:
            output.SetFromVector(np.array(s.head_driving))
        else:
            output.SetFromVector(np.array(s.head_final))
