"""OwmmAgent: the decision-point agent (a LeafSystem). When the dispatcher is idle it gathers
the observation (instruction, eight scene frames, head RGB-D, text history), asks its
policy for one reply, parses it with vlm/fetch/owmm_schema.py and publishes the AgentAction.

The observation boundary (skills/fetch/policies.py): a policy with `decide_privileged` (the
scripted expert) gets a PrivilegedObservation (label image, plant state, pose graph, status);
any other policy gets only the Observation, and the label and world-state inputs are not
even evaluated for it.

A policy that raises is an invalid reply (its error goes into the history as a wrong
decision), except for common/http_retry.ServerUnavailable: the policy's server did not answer
within its retries, so there is no decision at all; the action says so (`unavailable`), the
dispatcher ends it as AGENT_UNAVAILABLE, the monitor ends the episode, and this system
decides no more.
"""
from __future__ import annotations

import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I, ImageRgba8U

from common.http_retry import ServerUnavailable
from models.fetch.robot import FetchKinematics
from skills.fetch.policies import PrivilegedObservation, is_privileged, make_observation
from skills.fetch.pose_graph import PoseGraph
from skills.fetch.types import AgentAction, DispatchStatus
from vlm.fetch.owmm_schema import parse_reply


class OwmmAgent(LeafSystem):
    """Asks the policy for an action whenever the dispatcher has reported the previous one.

    .. pydrake_system::

        name: OwmmAgent
        input_ports:
        - color_image
        - depth_image
        - label_image
        - robot_state
        - world_state
        - status
        - scene_frames
        output_ports:
        - action

    The camera ports are evaluated (so rendered) only inside the decision event.
    `scene_frames` is the episode's PoseGraph (frozen; in the diagram a ConstantValueSource
    named "scene_frames"); when it is not connected, the constructor's `pose_graph` is used
    (standalone tests). The policy is a constructor member; `on_decision(observation,
    action)` is an optional recorder hook; it gets the PrivilegedObservation (with
    `label` and `world_state` None for a policy that is not privileged).
    """

    def __init__(self, *, policy, instruction: str, pose_graph: PoseGraph | None = None,
                 kinematics: FetchKinematics, max_steps: int, world_state_size: int, period: float = 0.05,
                 on_decision=None):
        super().__init__()
        self._policy = policy
        self._instruction = instruction
        self._graph = pose_graph if pose_graph is not None else PoseGraph()
        self._kin = kinematics
        self._nq = kinematics.plant.num_positions()
        self._max_steps = max_steps
        self._on_decision = on_decision
        self._privileged = is_privileged(policy)
        self._state = self.DeclareAbstractState(AbstractValue.Make(AgentAction()))
        # The policy's own summarization of each decision so far (its text memory).
        self._summaries = self.DeclareAbstractState(AbstractValue.Make(()))
        self._rgb = self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U()))
        self._depth = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F()))
        self._label = self.DeclareAbstractInputPort("label_image", AbstractValue.Make(ImageLabel16I()))
        self._robot_state = self.DeclareVectorInputPort("robot_state", kinematics.plant.num_multibody_states())
        self._world_state = self.DeclareVectorInputPort("world_state", world_state_size)
        self._status = self.DeclareAbstractInputPort("status", AbstractValue.Make(DispatchStatus()))
        self._scene_frames = self.DeclareAbstractInputPort("scene_frames", AbstractValue.Make(PoseGraph()))
        self._action = self.DeclareStateOutputPort("action", self._state)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)

    # -- ports ----------------------------------------------------------------------------
    def get_color_image_input_port(self):
        return self._rgb

    def get_depth_image_input_port(self):
        return self._depth

    def get_label_image_input_port(self):
        return self._label

    def get_robot_state_input_port(self):
        return self._robot_state

    def get_world_state_input_port(self):
        return self._world_state

    def get_status_input_port(self):
        return self._status

    def get_scene_frames_input_port(self):
        return self._scene_frames

    def get_action_output_port(self):
        return self._action

    def _graph_of(self, context) -> PoseGraph:
        return self._scene_frames.Eval(context) if self._scene_frames.HasValue(context) else self._graph

    def _update(self, context, state):
        last: AgentAction = context.get_abstract_state(self._state).get_value()
        status: DispatchStatus = self._status.Eval(context)
        if (status.busy or status.seq != last.seq or status.placed or last.seq >= self._max_steps
                or last.unavailable):
            return EventStatus.DidNothing()
        x = np.asarray(self._robot_state.Eval(context))
        graph = self._graph_of(context)
        summaries = context.get_abstract_state(self._summaries).get_value()
        obs = make_observation(
            step=last.seq + 1, instruction=self._instruction, frames=graph.frames,
            rgb=np.asarray(self._rgb.Eval(context).data)[:, :, :3],
            depth=np.asarray(self._depth.Eval(context).data)[:, :, 0],
            outcomes=status.history, summaries=summaries)
        full = PrivilegedObservation(
            observation=obs, time=context.get_time(),
            label=np.asarray(self._label.Eval(context).data)[:, :, 0].copy() if self._privileged else None,
            X_WC=self._kin.X_WC(x[:self._nq]).GetAsMatrix4(), robot_q=x[:self._nq].copy(),
            world_state=np.asarray(self._world_state.Eval(context)).copy() if self._privileged else None,
            pose_graph=graph, status=status)
        t0 = time.perf_counter()
        unavailable = ""
        try:
            reply = self._policy.decide_privileged(full) if self._privileged else self._policy.decide(obs)
        except ServerUnavailable as e:  # no reply at all: not a decision of the agent
            reply, unavailable = "", " ".join(str(e).split()) or type(e).__name__
        except Exception as e:  # noqa: BLE001 -- a broken policy is an invalid reply, not a crash
            reply = f"<policy error: {type(e).__name__}: {e}>"
        dt = time.perf_counter() - t0
        parsed = None if unavailable else parse_reply(reply)
        action = AgentAction(seq=last.seq + 1, reply=str(reply), parsed=parsed, time=context.get_time(),
                             decide_seconds=dt, decide_seconds_total=last.decide_seconds_total + dt,
                             unavailable=unavailable)
        if self._on_decision is not None:
            self._on_decision(full, action)
        state.get_mutable_abstract_state(self._state).set_value(action)
        state.get_mutable_abstract_state(self._summaries).set_value(
            tuple(summaries) + (parsed.summarization if parsed is not None and parsed.ok else "",))
        return EventStatus.Succeeded()
