"""Kinematic expert episodes: the Fetch's decisions without simulating physics.

For one episode seed: the home, the station's render world (FetchRenderWorld: the same
models, renderer and head camera as FetchStation, without the physics plant) and the eight
scene frames (sample_frame_specs, frame_positions, the station's camera: the real
pipeline's frames) are built once; then, decision by decision, the robot and the target
object are posed kinematically (skills/fetch/kinematic.py), the head RGB-D + label image is
rendered, the scripted expert (skills/fetch/expert.py) gets the PrivilegedObservation it
gets in the physics episode and gives its gold reply, and the action's end state is
applied with the dispatcher's and the skills' geometry. The episode ends at a place, a
dead loop (the monitor's rules: the same action `dead_loop_repeats` times in a row, or
`dead_loop_no_progress` decisions without a new stage) or the scenario's `max_steps`.

Cost cuts, none of which changes what the agent sees: the render world has no physics
plant; the random scene frames get only their RGB (nobody reads their depth or labels:
the expert searches only the receptacles' frames; one is rendered on demand if ever
needed); a view is rendered again only when the robot or the object moved (not after a
search or a failed action that moved nothing); navigation plans no path (only the goal
spot, GridPlanner.goal_point); the robot's kinematics (control plant) are reused across
episodes.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from diagrams.fetch.station import FetchRenderWorld
from models.fetch.robot import FetchKinematics, make_control_plant
from scenarios.fetch.homes import Episode, OccupancyGrid, choose_place_spot
from scenarios.fetch.schema import FetchScenario
from skills.fetch.expert import ExpertPolicy
from skills.fetch.kinematic import KinematicFetch, start_positions
from skills.fetch.navigation import GridPlanner, NavParams
from skills.fetch.policies import PrivilegedObservation
from skills.fetch.pose_graph import (
    PoseGraph,
    SceneFrame,
    frame_positions,
    sample_frame_specs,
)
from skills.fetch.stages import (
    STAGE_RADIUS,
    no_progress,
    rect_distance,
    repeated_action,
)
from skills.fetch.types import AgentAction, DispatchStatus
from vlm.fetch.observation import FrameView, Observation
from vlm.fetch.owmm_schema import parse_reply


@dataclass(frozen=True, kw_only=True, eq=False)
class Decision:
    """One decision point: what the agent saw and the expert's gold reply."""

    step: int
    rgb: np.ndarray
    depth: np.ndarray
    outcomes: tuple[str, ...]
    summaries: tuple[str, ...]
    history: str
    reply: str
    parsed: object
    # The image the reply's box refers to: 0 the head view, k scene frame k, -1 no box.
    box_image: int
    # The dispatcher's status after the action.
    status_after: DispatchStatus


@dataclass(frozen=True, kw_only=True, eq=False)
class KinematicResult:
    episode: Episode
    pose_graph: PoseGraph
    decisions: tuple[Decision, ...]
    # True when the expert placed the object on the goal receptacle's surface.
    completed: bool
    # "placed", "placed off the goal", "dead loop: ...", "decision budget spent".
    reason: str
    # The head camera's intrinsics, and how many images of each kind were rendered.
    intrinsics: object = None
    renders: dict = field(default_factory=dict)


class KinematicRenderer:
    """The render world of one episode and the cameras' images of a robot / object state."""

    def __init__(self, *, episode: Episode, scenario: FetchScenario, kinematics: FetchKinematics):
        self.world = FetchRenderWorld(episode=episode, scenario=scenario)
        self.kin = kinematics
        self.context = self.world.diagram.CreateDefaultContext()
        plant = self.world.plant
        self._plant_context = plant.CreateDefaultContext()
        self._input = self.world.diagram.GetInputPort("world_state")
        self._ports = {k: self.world.diagram.GetOutputPort(f"head_camera_{k}_image")
                       for k in ("color", "depth", "label")}
        self._target = self.world.object_bodies[episode.target]
        # The target's initial pose (the plant's default) and the robot at the start.
        self.X_WO0 = plant.GetFreeBodyPose(self._plant_context, self._target)
        self.q0 = start_positions(kinematics, episode.start_pose)
        self._x = None
        self.counts = {"color": 0, "depth": 0, "label": 0}

    def world_state(self, q_robot, X_WO) -> np.ndarray:
        plant, pc = self.world.plant, self._plant_context
        plant.SetPositions(pc, self.world.fetch, np.asarray(q_robot, dtype=float))
        plant.SetFreeBodyPose(pc, self._target, X_WO)
        return plant.GetPositionsAndVelocities(pc).copy()

    def render(self, x: np.ndarray, kinds=("color", "depth", "label")) -> dict:
        if self._x is None or not np.array_equal(self._x, x):
            self._input.FixValue(self.context, x)
            self._x = x.copy()
        out = {}
        for k in kinds:
            self.counts[k] += 1
            data = np.asarray(self._ports[k].Eval(self.context).data)
            out[k] = data[:, :, :3].copy() if k == "color" else data[:, :, 0].copy()
        if "label" in out:
            out["label"] = out["label"].astype(np.int32)
        for a in out.values():
            a.setflags(write=False)
        return out

    def scene_frames(self, specs, *, full=frozenset({"start_receptacle", "goal_receptacle"})) -> PoseGraph:
        """The pose graph as render_pose_graph makes it; depth and labels only for the frames
        whose kind is in `full` (None for the others)."""
        frames = []
        for k, spec in enumerate(specs, start=1):
            q = frame_positions(spec, self.q0, self.kin.q_index)
            kinds = ("color", "depth", "label") if spec.kind in full else ("color",)
            im = self.render(self.world_state(q, self.X_WO0), kinds)
            frames.append(_scene_frame(k, spec, self.kin.X_WC(q).GetAsMatrix4(), im))
        return PoseGraph(frames=tuple(frames))

    def complete_frame(self, graph: PoseGraph, k: int) -> PoseGraph:
        """`graph` with frame k's depth and labels rendered (if they were left out)."""
        f = graph.frame(k)
        if f is None or f.depth is not None:
            return graph
        q = frame_positions(f.spec, self.q0, self.kin.q_index)
        im = self.render(self.world_state(q, self.X_WO0))
        frames = list(graph.frames)
        frames[k - 1] = _scene_frame(k, f.spec, f.X_WC, im)
        return PoseGraph(frames=tuple(frames))


def _frozen(a):
    if a is not None:
        a.setflags(write=False)
    return a


def _scene_frame(k, spec, X_WC, im) -> SceneFrame:
    return SceneFrame(index=k, spec=spec, X_WC=_frozen(np.array(X_WC)), rgb=_frozen(im["color"]),
                      depth=_frozen(im.get("depth")), label=_frozen(im.get("label")))


_KINEMATICS: list[FetchKinematics] = []


def shared_kinematics() -> FetchKinematics:
    """One FetchKinematics (control plant) per process, reused across episodes."""
    if not _KINEMATICS:
        _KINEMATICS.append(FetchKinematics(plant=make_control_plant()))
    return _KINEMATICS[0]


def _box_image(parsed, status: DispatchStatus) -> int:
    if parsed is None or not parsed.ok or parsed.action == "search_scene_frame":
        return -1
    if parsed.action == "nav_to_point" and status.reference_frame:
        return int(status.reference_frame)
    return 0


def run_kinematic_episode(*, episode: Episode, scenario: FetchScenario,
                          kinematics: FetchKinematics | None = None) -> KinematicResult:
    """The expert's decisions in `episode`, kinematically (see the module docstring)."""
    kin = kinematics if kinematics is not None else shared_kinematics()
    renderer = KinematicRenderer(episode=episode, scenario=scenario, kinematics=kin)
    world = renderer.world
    grid = OccupancyGrid(home=episode.home)
    nav = NavParams(nav_speed=scenario.nav_speed, nav_yaw_rate=scenario.nav_yaw_rate)
    planner = GridPlanner(grid=grid, res=nav.plan_res, wall_clearance=nav.wall_clearance,
                          wall_penalty=nav.wall_penalty, goal_wall_clearance=nav.goal_wall_clearance,
                          goal_slack=nav.goal_slack)
    place_spot = choose_place_spot(episode, grid)
    graph = renderer.scene_frames(sample_frame_specs(episode, grid, place_spot))
    expert = ExpertPolicy(episode=episode, plant=world.plant, object_bodies=world.object_bodies,
                          furniture_bodies=world.furniture_bodies, intrinsics=world.intrinsics,
                          place_spot=place_spot, fetch_instance=world.fetch)
    robot = KinematicFetch(episode=episode, kinematics=kin, intrinsics=world.intrinsics, planner=planner,
                           pose_graph=graph, nav_params=nav, X_WO=renderer.X_WO0)
    goal = episode.home.furniture_named(episode.goal_receptacle)
    summaries: tuple[str, ...] = ()
    decisions = []
    stages = (False, False, False, False)
    last_progress = 0
    reason = "decision budget spent"
    view = last_x = None
    frame_views = tuple(FrameView(index=f.index, rgb=f.rgb) for f in graph.frames)
    for step in range(1, scenario.max_steps + 1):
        status = robot.status
        if status.reference_frame and graph.frame(status.reference_frame) is not None \
                and graph.frame(status.reference_frame).depth is None:
            graph = renderer.complete_frame(graph, status.reference_frame)
            robot.set_graph(graph)
            frame_views = tuple(FrameView(index=f.index, rgb=f.rgb) for f in graph.frames)
        x = renderer.world_state(robot.q, robot.object_pose())
        if view is None or not np.array_equal(x, last_x):  # the robot or the object moved
            view, last_x = renderer.render(x), x
        # (make_observation's read-only copies, made once: the frames' and the view's arrays
        # are already read-only and never change.)
        obs = Observation(step=step, instruction=episode.instruction, frames=frame_views, rgb=view["color"],
                          depth=view["depth"], outcomes=status.history, summaries=summaries)
        full = PrivilegedObservation(observation=obs, time=float(step), label=view["label"], X_WC=robot.X_WC(),
                                     robot_q=robot.q.copy(), world_state=x, pose_graph=graph, status=status)
        try:
            reply = expert.decide_privileged(full)
        except Exception as e:  # noqa: BLE001 - as OwmmAgent: a broken policy is an invalid reply
            reply = f"<policy error: {type(e).__name__}: {e}>"
        parsed = parse_reply(reply)
        action = AgentAction(seq=step, reply=str(reply), parsed=parsed, time=float(step))
        after = robot.apply(action, view["depth"])
        decisions.append(Decision(step=step, rgb=view["color"], depth=view["depth"], outcomes=status.history,
                                  summaries=summaries, history=obs.history_text(), reply=str(reply), parsed=parsed,
                                  box_image=_box_image(parsed, status), status_after=after))
        summaries = summaries + (parsed.summarization if parsed.ok else "",)
        if after.placed:
            reason = "placed" if robot.placed_on_goal else "placed off the goal"
            break
        # The episode monitor's stages and dead-loop rules.
        p_obj = robot.object_pose().translation()
        bx, by, _ = robot.base()
        held = robot.X_TO is not None
        new = (stages[0] or np.hypot(p_obj[0] - bx, p_obj[1] - by) <= STAGE_RADIUS, stages[1] or held,
               stages[2] or (held and rect_distance(goal, (bx, by)) <= STAGE_RADIUS), False)
        if new != stages:
            stages, last_progress = new, step
        dead = (repeated_action(after.keys, scenario.dead_loop_repeats)
                or no_progress(step, last_progress, scenario.dead_loop_no_progress))
        if dead:
            reason = f"dead loop: {dead}"
            break
    return KinematicResult(episode=episode, pose_graph=graph, decisions=tuple(decisions),
                           completed=reason == "placed", reason=reason, intrinsics=world.intrinsics,
                           renders=dict(renderer.counts))
