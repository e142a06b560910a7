"""The episode monitor: ground-truth stage flags, success, dead loops and termination.

Stages (sticky once reached):
  at_object  the base came within 1.0 m (horizontal) of the target object;
  holding    the object was lifted 3 cm above its start height and is within 0.15 m of the tool;
  at_goal    while holding, the base came within 1.0 m of the goal receptacle's footprint;
  placed     a place action released the object and it rests on the goal's surface.
success_strict: at the end the object rests on the goal receptacle's placement surface (centre
  over the surface, bottom within 3 cm above it, slower than 5 cm/s) and is not held.
success_lenient: at the end a place action has released the object, and the object is within
  `lenient_radius` (1.7 m, OWMM-Agent's released threshold) of the goal receptacle's surface
  (horizontal distance to the surface rectangle), not held.
dead_loop: the same action with the same arguments `repeats` times in a row, or
  `no_progress` decisions in a row without reaching a new stage.
The episode ends `settle_time` after a successful place, when the agent's server did not
answer (the last outcome is AGENT_UNAVAILABLE: done_reason AGENT_UNAVAILABLE_REASON), when the
decision budget is spent (and the last action finished), on a dead loop (if
`stop_on_dead_loop`), or at `max_time`.
"""
from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from models.fetch.robot import FetchKinematics
from skills.fetch.stages import (
    STAGE_RADIUS,
    no_progress,
    rect_distance,
    repeated_action,
)
from skills.fetch.types import AgentAction, DispatchStatus, StageFlags
from vlm.fetch.actions import Outcome

AGENT_UNAVAILABLE_REASON = "agent unavailable"


class EpisodeMonitor(LeafSystem):
    """Evaluation only: nothing in the control path reads it.

    .. pydrake_system::

        name: EpisodeMonitor
        input_ports:
        - world_state
        - status
        - action
        output_ports:
        - flags
    """

    def __init__(self, *, episode, plant, target_body, kinematics: FetchKinematics, fetch_instance,
                 max_steps: int, max_time: float, repeats: int, no_progress: int, stop_on_dead_loop: bool,
                 lenient_radius: float, world_state_size: int, period: float = 0.1, settle_time: float = 1.0):
        super().__init__()
        self._ep = episode
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        self._body = target_body
        self._kin = kinematics
        self._fetch = fetch_instance
        self._goal = episode.home.furniture_named(episode.goal_receptacle)
        obj = episode.target_object
        self._start_z = episode.home.furniture_named(episode.start_receptacle).height + obj.height / 2
        self._half_height = obj.height / 2
        self._max_steps, self._max_time = max_steps, max_time
        self._repeats, self._no_progress, self._stop = repeats, no_progress, stop_on_dead_loop
        self._lenient = lenient_radius
        self._settle = settle_time
        self._flags = self.DeclareAbstractState(AbstractValue.Make(StageFlags()))
        self._placed_at = self.DeclareAbstractState(AbstractValue.Make(-1.0))
        self._world = self.DeclareVectorInputPort("world_state", world_state_size)
        self._status = self.DeclareAbstractInputPort("status", AbstractValue.Make(DispatchStatus()))
        self._action = self.DeclareAbstractInputPort("action", AbstractValue.Make(AgentAction()))
        self._flags_port = self.DeclareStateOutputPort("flags", self._flags)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)

    # -- ports ----------------------------------------------------------------------------
    def get_world_state_input_port(self):
        return self._world

    def get_status_input_port(self):
        return self._status

    def get_action_input_port(self):
        return self._action

    def get_flags_output_port(self):
        return self._flags_port

    def evaluate(self, world_state, status: DispatchStatus, action: AgentAction, flags: StageFlags,
                 time: float, placed_at: float) -> tuple[StageFlags, float]:
        plant, ctx = self._plant, self._context
        plant.SetPositionsAndVelocities(ctx, world_state)
        X = plant.EvalBodyPoseInWorld(ctx, self._body)
        V = plant.EvalBodySpatialVelocityInWorld(ctx, self._body)
        p = X.translation()
        q = plant.GetPositions(ctx, self._fetch)
        base = q[:2]
        tool = self._kin.X_WT(q).translation()
        held = (p[2] > self._start_z + 0.03) and np.linalg.norm(p - tool) < 0.15
        goal = self._goal
        steps = action.seq
        at_object = flags.at_object or math.hypot(p[0] - base[0], p[1] - base[1]) <= STAGE_RADIUS
        holding = flags.holding or held
        at_goal = flags.at_goal or (held and rect_distance(goal, base) <= STAGE_RADIUS)
        bottom = p[2] - self._half_height
        resting = (goal.on_surface(p) and goal.height - 0.01 <= bottom <= goal.height + 0.03
                   and np.linalg.norm(V.translational()) < 0.05)
        strict = resting and not held
        lenient = status.placed and not held and rect_distance(goal, p) <= self._lenient
        placed = flags.placed or (status.placed and resting)
        stages = (at_object, holding, at_goal, placed)
        old = (flags.at_object, flags.holding, flags.at_goal, flags.placed)
        last_progress = steps if stages != old else flags.last_progress_step
        dead, reason = flags.dead_loop, flags.dead_loop_reason
        keys = status.keys
        if not dead and repeated_action(keys, self._repeats):
            dead, reason = True, repeated_action(keys, self._repeats)
        if (not dead and not status.busy and status.seq == steps
                and no_progress(steps, last_progress, self._no_progress)):
            dead, reason = True, no_progress(steps, last_progress, self._no_progress)
        if status.placed and placed_at < 0:
            placed_at = time
        done, why = flags.done, flags.done_reason
        if not done:
            if placed_at >= 0 and time - placed_at >= self._settle:
                done, why = True, "placed"
            elif status.outcome is not None and status.outcome.outcome is Outcome.AGENT_UNAVAILABLE:
                done, why = True, AGENT_UNAVAILABLE_REASON
            elif steps >= self._max_steps and not status.busy and status.seq == steps:
                done, why = True, "decision budget spent"
            elif dead and self._stop:
                done, why = True, "dead loop"
            elif time >= self._max_time:
                done, why = True, "time budget spent"
        new = StageFlags(at_object=bool(at_object), holding=bool(holding), at_goal=bool(at_goal), placed=bool(placed),
                         success_strict=bool(strict), success_lenient=bool(lenient or strict and status.placed),
                         dead_loop=bool(dead), dead_loop_reason=reason, steps=steps, last_progress_step=last_progress,
                         done=bool(done), done_reason=why,
                         extra=(("object_x", float(p[0])), ("object_y", float(p[1])), ("object_z", float(p[2]))))
        return new, placed_at

    def _update(self, context, state):
        flags = context.get_abstract_state(self._flags).get_value()
        placed_at = context.get_abstract_state(self._placed_at).get_value()
        if flags.done:
            return EventStatus.DidNothing()
        new, placed_at = self.evaluate(self._world.Eval(context), self._status.Eval(context),
                                       self._action.Eval(context), flags, context.get_time(), placed_at)
        state.get_mutable_abstract_state(self._flags).set_value(new)
        state.get_mutable_abstract_state(self._placed_at).set_value(placed_at)
        return EventStatus.Succeeded()
