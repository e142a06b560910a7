"""The Fetch without physics: a kinematic robot and target-object state and the effect of
one agent action on it, computed with the geometry the ActionDispatcher and the skills use
(plain Python; diagrams/fetch/kinematic_episode.py renders the states and asks the expert).

`KinematicFetch.apply(action, ego_depth)` does what ActionDispatcher + FetchNavigation +
FetchArm do, skipping the motion and keeping the end state, and returns the new
DispatchStatus (DispatchStatus.finished: the typed outcome of vlm/fetch/actions.py and the
history line rendered from it, so in the dispatcher's exact words):

- `search_scene_frame(k)`: reference frame k (the robot does not move).
- `nav_to_point(box)`: the box centre backprojected with the depth and camera pose of the
  image it refers to (box_centre_point); the goal spot of GridPlanner.goal_point (the free
  cell FetchNavigation's path ends at: nearest reachable free cell seen from the target,
  wall clearance); the base ends there facing the point, the head looking at it
  (head_look_at with the current torso), as FetchNavigation ends a path. The path itself is
  skipped; the outcome reports the planned spot (physics reports the measured base, within
  the 0.08 m tolerance).
- `pick(box)`: estimate_grasp on the head depth, then the arm's IK search
  (skills/fetch/arm.solve_arm_command: same yaw, same out-of-reach verdict). The gripper
  holds the object when the grasp point lies between the fingers (within the object's
  half-width along the closing axis plus 1 cm, the finger pads' 2 cm across, and between
  its bottom and top); the object then keeps its pose relative to the tool at the grasp,
  centred between the fingers (the fingers push it there), and the arm ends in CARRY with
  the fingers at the object's half-width. Otherwise "the gripper closed on nothing" and the
  arm stows open. (Approximations: no slip, tilt or push of the object in the fingers; the
  other objects never move.)
- `place(box)`: estimate_place + obstacle_height + the IK search; on success the object is
  released at the release point (its pose relative to the tool kept, its bottom on the
  estimated surface) and `placed_on_goal` says whether it rests on the goal receptacle's
  surface (the strict success of the physics episode).
"""
from __future__ import annotations

import math

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from common.angles import wrap_angle
from models.fetch.robot import (
    ARM8,
    CARRY,
    FINGER_OPEN,
    FINGERS,
    FetchKinematics,
    tool_rotation,
)
from scenarios.fetch.homes import Episode
from skills.fetch.arm import ArmParams, solve_arm_command
from skills.fetch.geometry import (
    Intrinsics,
    box_centre_point,
    estimate_grasp,
    estimate_place,
    head_look_at,
    obstacle_height,
)
from skills.fetch.navigation import GridPlanner, NavParams
from skills.fetch.pose_graph import PoseGraph
from skills.fetch.types import AgentAction, ArmCommand, DispatchStatus
from vlm.fetch.actions import ActionResult, Outcome, describe, precondition

# A grasp holds the object when the grasp point is within the object's half-width along
# the fingers' closing axis plus this [m] ...
CLOSING_SLACK = 0.01
# ... and within the object's half-extent across it plus the finger pads' half-width [m].
PAD_HALF_WIDTH = 0.02


def start_positions(kin: FetchKinematics, start_pose) -> np.ndarray:
    """The robot at an episode's start, as FetchStation's defaults: base at the start pose,
    torso and arm in CARRY, head pan 0 and tilt 0.45 (FetchNavigation's driving tilt),
    fingers open."""
    q = np.zeros(kin.plant.num_positions())
    qi = kin.q_index
    q[qi["base_x_joint"]], q[qi["base_y_joint"]], q[qi["base_yaw_joint"]] = start_pose
    for n, v in zip(ARM8, CARRY):
        q[qi[n]] = v
    q[qi["head_tilt_joint"]] = 0.45
    for n in FINGERS:
        q[qi[n]] = FINGER_OPEN
    return q


def object_extent(obj) -> tuple[float, float, float]:
    """Half sizes (x, y, z) of a PlacedObject in its own frame [m]."""
    if obj.shape == "box":
        return (obj.size[0] / 2, obj.size[1] / 2, obj.size[2] / 2)
    if obj.shape == "cylinder":
        return (obj.size[0], obj.size[0], obj.size[1] / 2)
    return (obj.size[0],) * 3


class KinematicFetch:
    """The robot's joint positions, the target object's pose and the dispatcher's status of
    one kinematic episode; `apply` runs one action."""

    def __init__(self, *, episode: Episode, kinematics: FetchKinematics, intrinsics: Intrinsics,
                 planner: GridPlanner, pose_graph: PoseGraph, nav_params: NavParams = NavParams(),
                 arm_params: ArmParams = ArmParams(), X_WO: RigidTransform | None = None):
        self.episode = episode
        self._kin = kinematics
        self._K = intrinsics
        self._planner = planner
        self._graph = pose_graph
        self._nav = nav_params
        self._arm = arm_params
        self._qi = kinematics.q_index
        self._obj = episode.target_object
        self._half = object_extent(self._obj)
        f = episode.home.furniture_named(self._obj.receptacle)
        self.q = start_positions(kinematics, episode.start_pose)
        # Target object: its world pose while not held (default: its initial pose, as
        # diagrams/fetch/world.object_initial_pose), its pose in the tool frame while held.
        self.X_WO = X_WO if X_WO is not None else RigidTransform(
            RollPitchYaw(0, 0, self._obj.yaw), [self._obj.x, self._obj.y, f.height + self._obj.height / 2 + 0.001])
        self.X_TO: RigidTransform | None = None
        self.status = DispatchStatus()
        self.placed_on_goal = False

    # -- state ----------------------------------------------------------------------------
    def set_graph(self, pose_graph: PoseGraph) -> None:
        self._graph = pose_graph

    def X_WC(self) -> np.ndarray:
        return self._kin.X_WC(self.q).GetAsMatrix4()

    def X_WT(self) -> RigidTransform:
        return self._kin.X_WT(self.q)

    def object_pose(self) -> RigidTransform:
        """The target object's pose in W (in the hand while held)."""
        return self.X_WT().multiply(self.X_TO) if self.X_TO is not None else self.X_WO

    def base(self) -> tuple[float, float, float]:
        qi = self._qi
        return (float(self.q[qi["base_x_joint"]]), float(self.q[qi["base_y_joint"]]),
                float(self.q[qi["base_yaw_joint"]]))

    # -- actions --------------------------------------------------------------------------
    def _finish(self, seq: int, text: str, key: tuple, result: ActionResult, **changes) -> DispatchStatus:
        self.status = self.status.finished(seq, text, key, result, **changes)
        return self.status

    def apply(self, action: AgentAction, ego_depth: np.ndarray) -> DispatchStatus:
        """Runs `action` (seq = the status's seq + 1) from the current state; `ego_depth` is
        the head camera's depth in this state. Returns (and keeps) the new status."""
        p = action.parsed
        text = describe(p)
        key = p.key() if p is not None else ("invalid", "none")
        refused = precondition(p, holding=self.status.holding, has_frame=lambda k: self._graph.frame(k) is not None)
        if refused is not None:
            return self._finish(action.seq, text, key, refused)
        if p.action == "search_scene_frame":
            return self._finish(action.seq, text, key, ActionResult(Outcome.RETRIEVED_FRAME, frame=p.frame))
        if p.action == "nav_to_point":
            return self._navigate(action.seq, text, key, p.box, ego_depth)
        if p.action == "pick":
            return self._pick(action.seq, text, key, p.box, ego_depth)
        return self._place(action.seq, text, key, p.box, ego_depth)

    def _navigate(self, seq, text, key, box, ego_depth) -> DispatchStatus:
        status = self.status
        frame = self._graph.frame(status.reference_frame) if status.reference_frame else None
        if frame is not None:
            X_WC, depth = frame.X_WC, frame.depth
        else:
            X_WC, depth = self.X_WC(), ego_depth
        point = box_centre_point(self._K, X_WC, depth, box)
        if point is None:
            return self._finish(seq, text, key,
                                ActionResult(Outcome.NAV_NO_DEPTH, frame=frame.index if frame is not None else 0))
        x, y, yaw = self.base()
        end = self._planner.goal_point((x, y), point, max_goal_distance=self._nav.max_goal_distance)
        if end is None:
            return self._finish(seq, text, key, ActionResult(Outcome.NAV_NO_SPOT))
        d = np.asarray(point[:2]) - end
        facing = np.linalg.norm(d) > 0.05
        final_yaw = wrap_angle(math.atan2(d[1], d[0])) if facing else yaw
        qi = self._qi
        torso = float(self.q[qi["torso_lift_joint"]])
        head = head_look_at(end, final_yaw, torso, point) if facing else (0.0, self._nav.driving_tilt)
        self.q[qi["base_x_joint"]], self.q[qi["base_y_joint"]], self.q[qi["base_yaw_joint"]] = end[0], end[1], final_yaw
        self.q[qi["head_pan_joint"]], self.q[qi["head_tilt_joint"]] = head
        return self._finish(seq, text, key, ActionResult.nav_succeeded(end[0], end[1]))

    def _finger_gap(self) -> float:
        return min(float(self.q[self._qi[n]]) for n in FINGERS)

    def _set_arm(self, q8, fingers: float) -> None:
        for n, v in zip(ARM8, q8):
            self.q[self._qi[n]] = v
        for n in FINGERS:
            self.q[self._qi[n]] = fingers

    def _pick(self, seq, text, key, box, ego_depth) -> DispatchStatus:
        x, y, yaw = self.base()
        g = estimate_grasp(self._K, self.X_WC(), ego_depth, box, base_yaw=yaw, robot_xy=(x, y))
        if g is None:
            return self._finish(seq, text, key, ActionResult(Outcome.NOTHING_STANDS_OUT))
        grip = g.p_WG[2] - g.surface_z
        cmd = ArmCommand(seq=seq, kind="pick", p_W=g.p_WG, yaw=g.yaw, clear_z=g.clear_z, grip_above_bottom=grip)
        sol = solve_arm_command(self._kin, self._arm, cmd, self.q, finger_gap=self._finger_gap())
        if sol.failure is not None:
            return self._finish(seq, text, key, sol.failure)
        X_WT = RigidTransform(tool_rotation(sol.yaw), np.asarray(sol.target))
        X_TO = X_WT.inverse().multiply(self.X_WO)
        half_closing = self._half_along(X_TO, axis=1)
        half_across = self._half_along(X_TO, axis=2)
        p = X_TO.translation()  # tool frame: x down (approach), y closing, z across
        h = self._half[2]
        between = (abs(p[1]) <= half_closing + CLOSING_SLACK and abs(p[2]) <= half_across + PAD_HALF_WIDTH
                   and -h <= -p[0] <= h)  # the tool point between the object's bottom and top
        if not between:
            self._set_arm(CARRY, FINGER_OPEN)
            return self._finish(seq, text, key, ActionResult(Outcome.CLOSED_ON_NOTHING), grip_above_bottom=0.0)
        self.X_TO = RigidTransform(X_TO.rotation(), [p[0], 0.0, p[2]])  # centred between the fingers
        self._set_arm(CARRY, min(FINGER_OPEN, half_closing))
        return self._finish(seq, text, key, ActionResult(Outcome.PICKED), grip_above_bottom=grip)

    def _half_along(self, X_TO: RigidTransform, *, axis: int) -> float:
        """The object's half-extent along a tool axis (its box's support in that direction)."""
        R = X_TO.rotation().matrix()  # columns: object axes in T
        return float(sum(abs(R[axis, k]) * self._half[k] for k in range(3)))

    def _place(self, seq, text, key, box, ego_depth) -> DispatchStatus:
        status = self.status
        X_WC = self.X_WC()
        pt = estimate_place(self._K, X_WC, ego_depth, box)
        if pt is None:
            return self._finish(seq, text, key, ActionResult(Outcome.NO_DEPTH))
        x, y, _ = self.base()
        clear_z = obstacle_height(self._K, X_WC, ego_depth, pt, robot_xy=(x, y))
        cmd = ArmCommand(seq=seq, kind="place", p_W=pt, grip_above_bottom=status.grip_above_bottom, clear_z=clear_z)
        sol = solve_arm_command(self._kin, self._arm, cmd, self.q, finger_gap=self._finger_gap())
        if sol.failure is not None:
            return self._finish(seq, text, key, sol.failure)
        X_WO = RigidTransform(tool_rotation(sol.yaw), np.asarray(sol.target)).multiply(self.X_TO)
        # Released: the object settles with its bottom on the estimated surface.
        p = X_WO.translation()
        bottom_to_centre = self._half_along_world(X_WO)
        self.X_WO = RigidTransform(X_WO.rotation(), [p[0], p[1], pt[2] + bottom_to_centre])
        self.X_TO = None
        self._set_arm(CARRY, FINGER_OPEN)
        goal = self.episode.home.furniture_named(self.episode.goal_receptacle)
        self.placed_on_goal = bool(goal.on_surface(p) and abs(pt[2] - goal.height) <= 0.03)
        return self._finish(seq, text, key, ActionResult(Outcome.PLACED))

    def _half_along_world(self, X_WO: RigidTransform) -> float:
        R = X_WO.rotation().matrix()
        return float(sum(abs(R[2, k]) * self._half[k] for k in range(3)))
