"""The ActionDispatcher: runs one agent action at a time and reports its typed outcome and the
history line rendered from it (vlm/fetch/actions.py: preconditions, outcomes, texts).

- `search_scene_frame(k)`: retrieves pose-graph frame k; the next `nav_to_point` box refers
  to that frame's image (OWMM-Agent's convention). The robot does not move.
- `nav_to_point(box)`: backprojects the box centre with the depth and camera pose of the image
  it refers to (the retrieved frame, else the current head view) and sends the world point
  to FetchNavigation (nearest free goal, networkx A*, base trajectory).
- `pick(box)`: box + head depth -> top-down grasp point, yaw (across a box's short side) and
  the height of obstacles beside the object (skills/fetch/geometry.estimate_grasp) -> FetchArm.
- `place(box)`: box + head depth -> point on the surface and the height of obstacles beside it
  -> FetchArm, with the held object's grasp height from the pick so the object is released
  just above the surface.
- invalid replies: the parser's structured error becomes the outcome; nothing moves.
- no reply (`action.unavailable`: the agent's server did not answer): AGENT_UNAVAILABLE;
  nothing moves.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem
from pydrake.systems.sensors import ImageDepth32F

from models.fetch.robot import FetchKinematics
from skills.fetch.geometry import (
    Intrinsics,
    box_centre_point,
    estimate_grasp,
    estimate_place,
    obstacle_height,
)
from skills.fetch.pose_graph import PoseGraph
from skills.fetch.types import (
    AgentAction,
    ArmCommand,
    ArmState,
    DispatchStatus,
    Immutable,
    NavCommand,
    NavState,
)
from vlm.fetch.actions import NO_REPLY, UNAVAILABLE, ActionResult, Outcome, describe, precondition


@dataclass(frozen=True, kw_only=True)
class _Active(Immutable):
    # The running action's seq, kind and one-line description ("" when idle).
    seq: int = 0
    kind: str = ""
    text: str = ""
    # Pick: grasp height above the surface, handed to the place later.
    grip_above_bottom: float = 0.0


class ActionDispatcher(LeafSystem):
    """Turns agent actions into skill commands and skill results into history text.

    .. pydrake_system::

        name: ActionDispatcher
        input_ports:
        - action
        - depth_image
        - robot_state
        - nav_state
        - arm_state
        - scene_frames
        output_ports:
        - nav_command
        - arm_command
        - status

    `action` is an AgentAction; `depth_image` the head camera's ImageDepth32F (evaluated,
    so rendered, only when an action that needs it starts); `nav_state` / `arm_state` the
    skills' state outputs; `scene_frames` the episode's PoseGraph (frozen; when it is not
    connected, the constructor's `pose_graph` is used). `status` is a DispatchStatus
    (history for the agent).
    """

    def __init__(self, *, pose_graph: PoseGraph | None = None, kinematics: FetchKinematics,
                 intrinsics: Intrinsics, period: float = 0.02):
        super().__init__()
        self._graph = pose_graph if pose_graph is not None else PoseGraph()
        self._kin = kinematics
        self._nq = kinematics.plant.num_positions()
        self._K = intrinsics
        self._status = self.DeclareAbstractState(AbstractValue.Make(DispatchStatus()))
        self._nav = self.DeclareAbstractState(AbstractValue.Make(NavCommand()))
        self._arm = self.DeclareAbstractState(AbstractValue.Make(ArmCommand()))
        self._active = self.DeclareAbstractState(AbstractValue.Make(_Active()))
        self._action = self.DeclareAbstractInputPort("action", AbstractValue.Make(AgentAction()))
        self._depth = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F()))
        self._robot_state = self.DeclareVectorInputPort("robot_state", kinematics.plant.num_multibody_states())
        self._nav_state = self.DeclareAbstractInputPort("nav_state", AbstractValue.Make(NavState()))
        self._arm_state = self.DeclareAbstractInputPort("arm_state", AbstractValue.Make(ArmState()))
        self._scene_frames = self.DeclareAbstractInputPort("scene_frames", AbstractValue.Make(PoseGraph()))
        self._nav_command = self.DeclareStateOutputPort("nav_command", self._nav)
        self._arm_command = self.DeclareStateOutputPort("arm_command", self._arm)
        self._status_port = self.DeclareStateOutputPort("status", self._status)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)

    # -- ports ----------------------------------------------------------------------------
    def get_action_input_port(self):
        return self._action

    def get_depth_image_input_port(self):
        return self._depth

    def get_robot_state_input_port(self):
        return self._robot_state

    def get_nav_state_input_port(self):
        return self._nav_state

    def get_arm_state_input_port(self):
        return self._arm_state

    def get_scene_frames_input_port(self):
        return self._scene_frames

    def get_nav_command_output_port(self):
        return self._nav_command

    def get_arm_command_output_port(self):
        return self._arm_command

    def get_status_output_port(self):
        return self._status_port

    def _graph_of(self, context) -> PoseGraph:
        return self._scene_frames.Eval(context) if self._scene_frames.HasValue(context) else self._graph

    def _update(self, context, state):
        status: DispatchStatus = context.get_abstract_state(self._status).get_value()
        active: _Active = context.get_abstract_state(self._active).get_value()
        action: AgentAction = self._action.Eval(context)
        if active.seq == 0 and action.seq > status.seq:
            self._start(context, state, status, action)
        elif active.seq:
            self._poll(context, state, status, active)
        return EventStatus.Succeeded()

    # -- starting an action ---------------------------------------------------------------
    def _finish(self, state, status: DispatchStatus, action_seq: int, text: str, key: tuple, result: ActionResult,
                **changes):
        state.get_mutable_abstract_state(self._status).set_value(
            status.finished(action_seq, text, key, result, **changes))
        state.get_mutable_abstract_state(self._active).set_value(_Active())

    def _base_xy(self, context) -> tuple[float, float]:
        x = np.asarray(self._robot_state.Eval(context))
        return float(x[self._kin.q_index["base_x_joint"]]), float(x[self._kin.q_index["base_y_joint"]])

    def _base_yaw(self, context) -> float:
        x = np.asarray(self._robot_state.Eval(context))
        return float(x[self._kin.q_index["base_yaw_joint"]])

    def _ego(self, context):
        x = np.asarray(self._robot_state.Eval(context))
        X_WC = self._kin.X_WC(x[:self._nq]).GetAsMatrix4()
        depth = np.asarray(self._depth.Eval(context).data)[:, :, 0]
        return X_WC, depth

    def _start(self, context, state, status: DispatchStatus, action: AgentAction):
        p = action.parsed
        if action.unavailable:
            self._finish(state, status, action.seq, NO_REPLY, (UNAVAILABLE,),
                         ActionResult.unavailable(action.unavailable))
            return
        text = describe(p)
        graph = self._graph_of(context)
        refused = precondition(p, holding=status.holding, has_frame=lambda k: graph.frame(k) is not None)
        key = p.key() if p is not None else ("invalid", "none")
        if refused is not None:
            self._finish(state, status, action.seq, text, key, refused)
            return
        if p.action == "search_scene_frame":
            self._finish(state, status, action.seq, text, key, ActionResult(Outcome.RETRIEVED_FRAME, frame=p.frame))
            return
        if p.action == "nav_to_point":
            frame = graph.frame(status.reference_frame) if status.reference_frame else None
            if frame is not None:
                X_WC, depth = frame.X_WC, frame.depth
            else:
                X_WC, depth = self._ego(context)
            point = box_centre_point(self._K, X_WC, depth, p.box)
            if point is None:
                self._finish(state, status, action.seq, text, key,
                             ActionResult(Outcome.NAV_NO_DEPTH, frame=frame.index if frame is not None else 0))
                return
            cmd = NavCommand(seq=action.seq, p_W=tuple(float(v) for v in point))
            state.get_mutable_abstract_state(self._nav).set_value(cmd)
            self._begin(state, status, _Active(seq=action.seq, kind="nav", text=text), reference_frame=0)
            return
        if p.action == "pick":
            X_WC, depth = self._ego(context)
            g = estimate_grasp(self._K, X_WC, depth, p.box, base_yaw=self._base_yaw(context),
                               robot_xy=self._base_xy(context))
            if g is None:
                self._finish(state, status, action.seq, text, key, ActionResult(Outcome.NOTHING_STANDS_OUT))
                return
            cmd = ArmCommand(seq=action.seq, kind="pick", p_W=g.p_WG, yaw=g.yaw, clear_z=g.clear_z,
                             grip_above_bottom=g.p_WG[2] - g.surface_z)
            state.get_mutable_abstract_state(self._arm).set_value(cmd)
            self._begin(state, status, _Active(seq=action.seq, kind="pick", text=text,
                                               grip_above_bottom=g.p_WG[2] - g.surface_z))
            return
        if p.action == "place":
            X_WC, depth = self._ego(context)
            pt = estimate_place(self._K, X_WC, depth, p.box)
            if pt is None:
                self._finish(state, status, action.seq, text, key, ActionResult(Outcome.NO_DEPTH))
                return
            clear_z = obstacle_height(self._K, X_WC, depth, pt, robot_xy=self._base_xy(context))
            cmd = ArmCommand(seq=action.seq, kind="place", p_W=pt, grip_above_bottom=status.grip_above_bottom,
                             clear_z=clear_z)
            state.get_mutable_abstract_state(self._arm).set_value(cmd)
            self._begin(state, status, _Active(seq=action.seq, kind="place", text=text))
            return

    def _begin(self, state, status, active: _Active, **changes):
        state.get_mutable_abstract_state(self._active).set_value(active)
        state.get_mutable_abstract_state(self._status).set_value(replace(status, busy=True, **changes))

    # -- waiting for the skill --------------------------------------------------------------
    def _poll(self, context, state, status: DispatchStatus, active: _Active):
        action: AgentAction = self._action.Eval(context)
        key = action.parsed.key() if action.parsed is not None else ("invalid",)
        if active.kind == "nav":
            s: NavState = self._nav_state.Eval(context)
            if s.seq == active.seq and not s.active and s.result is not None:
                self._finish(state, status, active.seq, active.text, key, s.result)
            return
        s: ArmState = self._arm_state.Eval(context)
        if s.seq != active.seq or s.active or s.result is None:
            return
        if active.kind == "pick":
            self._finish(state, status, active.seq, active.text, key, s.result,
                         grip_above_bottom=active.grip_above_bottom if s.success else 0.0)
        else:
            self._finish(state, status, active.seq, active.text, key, s.result)
