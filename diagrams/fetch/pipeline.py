"""The Fetch home's top-level Diagram (name "fetch_home"): the station (diagrams/fetch/
station.py), the skills, and the decision layer, wired by port name.

    station ─► head RGB-D + fetch_state + world_state
      scene_frames (ConstantValueSource: the 8 frozen pose-graph frames) ─► OwmmAgent, ActionDispatcher
      OwmmAgent (policy) ─► action ─► ActionDispatcher ─► nav_command ─► FetchNavigation (base, head)
                                                      └─► arm_command ─► FetchArm (+ FetchToolIk)
      FetchNavigation + FetchArm ─► command_mux ─► station fetch_desired_state
      ActionDispatcher status (outcome text, history) ─► OwmmAgent;  EpisodeMonitor watches it all.

The scene frames are rendered with the station Diagram itself (a scratch context) before it
is composed here, frozen, and enter the diagram as data through the "scene_frames" source,
so the diagram's picture shows the path. Results leave through the exported ports:
`flags` (EpisodeMonitor), `status` (ActionDispatcher), `action` (OwmmAgent), and the
station's `fetch_state`, `body_poses` and head-camera images. Without a policy (skill tests)
the skills' command inputs are exported as `nav_command` / `arm_command` and their state
outputs as `nav_state` / `arm_state`.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.inverse_kinematics import DifferentialInverseKinematicsParameters
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource

from diagrams.fetch.station import FetchStation, build_fetch_station
from models.fetch.robot import ARM8, TOOL_FRAME, FetchKinematics, make_control_plant
from scenarios.fetch.homes import Episode, OccupancyGrid, choose_place_spot
from scenarios.fetch.schema import FetchScenario
from skills.fetch.arm import ArmParams
from skills.fetch.navigation import GridPlanner, NavParams
from skills.fetch.pose_graph import PoseGraph, render_pose_graph, sample_frame_specs
from systems.fetch.arm import FetchArm
from systems.fetch.command_mux import FetchCommandMux
from systems.fetch.navigation import FetchNavigation
from systems.fetch.tool_ik import FetchToolIk

# Joint speed limit of the arm joints in differential IK [rad/s], tool speed limits [m/s, rad/s].
DIFF_IK_JOINT_SPEED = 1.5
DIFF_IK_TOOL_SPEED = 0.3
DIFF_IK_TOOL_ANGULAR_SPEED = 1.0


@dataclass(frozen=True, kw_only=True)
class FetchPipeline:
    """The built top-level diagram and what was used to build it (for building tests and
    for writing the run directory; results are read from the diagram's output ports)."""

    # The top-level Diagram "fetch_home".
    diagram: Diagram
    # The station Diagram inside it (plant, camera, body indices, intrinsics).
    station: FetchStation
    # The occupancy grid of the home (navigation planning, frame sampling).
    grid: OccupancyGrid
    # Robot kinematics on the control plant (the scene frames' camera poses).
    kinematics: FetchKinematics
    # The frozen scene frames fed to the agent and dispatcher (None without a policy).
    scene_frames: PoseGraph | None = None
    # The goal receptacle's free place spot (x, y, z) (None without a policy).
    place_spot: tuple | None = None
    # The agent's policy (None without one).
    policy: object = None
    # MeshcatVisualizer when a Meshcat was given.
    visualizer: object = None


def overview_camera(bounds) -> tuple[np.ndarray, np.ndarray]:
    """(camera, target) in world [m] for a recording that opens on the whole home: above its
    centre, tilted a little (from -y) so walls read as walls, high enough that the home's
    larger side fills the view (Meshcat's default camera stands in one corner, facing a wall)."""
    x0, y0, x1, y1 = bounds
    cx, cy, span = 0.5 * (x0 + x1), 0.5 * (y0 + y1), max(x1 - x0, y1 - y0)
    return np.array([cx, cy - 0.35 * span, 0.75 * span]), np.array([cx, cy, 0.0])


def make_diff_ik(control_plant, kinematics: FetchKinematics, period: float):
    """Differential IK of the tool frame (FetchToolIk: the step of Drake's
    DifferentialInverseKinematicsIntegrator, solved only while the arm uses it); only the
    arm joints may move (torso, base, head and fingers have zero velocity limits)."""
    cp = control_plant
    n = cp.num_positions()
    params = DifferentialInverseKinematicsParameters(n, cp.num_velocities())
    params.set_time_step(period)
    lo = np.zeros(n)
    hi = np.zeros(n)
    for name in ARM8[1:]:
        k = kinematics.q_index[name]
        lo[k], hi[k] = -DIFF_IK_JOINT_SPEED, DIFF_IK_JOINT_SPEED
    params.set_joint_velocity_limits((lo, hi))
    params.set_joint_position_limits((cp.GetPositionLowerLimits(), cp.GetPositionUpperLimits()))
    params.set_end_effector_translational_velocity_limits([-DIFF_IK_TOOL_SPEED] * 3, [DIFF_IK_TOOL_SPEED] * 3)
    params.set_end_effector_angular_speed_limit(DIFF_IK_TOOL_ANGULAR_SPEED)
    return FetchToolIk(plant=cp, frame_E=cp.GetFrameByName(TOOL_FRAME), period=period, params=params)


def build_fetch_pipeline(*, episode: Episode, scenario: FetchScenario, policy=None, meshcat=None,
                         on_decision=None) -> FetchPipeline:
    """Builds the station, renders the scene frames with it, and composes the top-level
    Diagram "fetch_home". `policy`: "expert" (the scripted ExpertPolicy, built here from the
    ground truth), any object with `decide(observation) -> str`, or None (no decision layer;
    the skills' commands are diagram inputs). `on_decision(observation, action)` is the
    agent's recorder hook; `meshcat` adds a MeshcatVisualizer."""
    station = build_fetch_station(episode=episode, scenario=scenario)
    control_plant = make_control_plant()
    kinematics = FetchKinematics(plant=control_plant)
    grid = OccupancyGrid(home=episode.home)
    nav_params = NavParams(nav_speed=scenario.nav_speed, nav_yaw_rate=scenario.nav_yaw_rate)
    planner = GridPlanner(grid=grid, res=nav_params.plan_res, wall_clearance=nav_params.wall_clearance,
                          wall_penalty=nav_params.wall_penalty, goal_wall_clearance=nav_params.goal_wall_clearance,
                          goal_slack=nav_params.goal_slack)

    scene_frames = place_spot = None
    if policy is not None:
        place_spot = choose_place_spot(episode, grid)
        scene_frames = render_pose_graph(station, sample_frame_specs(episode, grid, place_spot),
                                         kinematics=kinematics)
        if isinstance(policy, str) and policy == "expert":
            from skills.fetch.expert import ExpertPolicy

            policy = ExpertPolicy(episode=episode, plant=station.plant, object_bodies=station.object_bodies,
                                  furniture_bodies=station.furniture_bodies, intrinsics=station.intrinsics,
                                  place_spot=place_spot, fetch_instance=station.fetch)

    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    fetch_state = station.diagram.GetOutputPort("fetch_state")
    navigation = builder.AddNamedSystem("navigation", FetchNavigation(
        planner=planner, params=nav_params, initial_pose=episode.start_pose, robot_q_index=kinematics.q_index,
        robot_state_size=station.fetch_state_size))
    arm_params = ArmParams()
    arm = builder.AddNamedSystem("arm", FetchArm(kinematics=FetchKinematics(plant=control_plant), params=arm_params))
    diff_ik = builder.AddNamedSystem("diff_ik", make_diff_ik(control_plant, kinematics, arm_params.period))
    mux = builder.AddSystem(FetchCommandMux())
    builder.Connect(fetch_state, navigation.get_robot_state_input_port())
    builder.Connect(fetch_state, arm.get_robot_state_input_port())
    builder.Connect(fetch_state, diff_ik.GetInputPort("robot_state"))
    builder.Connect(arm.get_X_WE_desired_output_port(), diff_ik.GetInputPort("X_WE_desired"))
    builder.Connect(arm.get_use_robot_state_output_port(), diff_ik.GetInputPort("use_robot_state"))
    builder.Connect(diff_ik.GetOutputPort("joint_positions"), arm.get_ik_positions_input_port())
    builder.Connect(navigation.get_base_desired_output_port(), mux.GetInputPort("base_desired"))
    builder.Connect(navigation.get_head_desired_output_port(), mux.GetInputPort("head_desired"))
    builder.Connect(arm.get_arm_desired_output_port(), mux.GetInputPort("arm_desired"))
    builder.Connect(arm.get_gripper_desired_output_port(), mux.GetInputPort("gripper_desired"))
    builder.Connect(mux.GetOutputPort("desired_state"), station.diagram.GetInputPort("fetch_desired_state"))

    if policy is not None:
        _add_decision_layer(builder, station, navigation, arm, control_plant, scenario, policy, scene_frames,
                            on_decision)
    else:
        builder.ExportInput(navigation.get_command_input_port(), "nav_command")
        builder.ExportInput(arm.get_command_input_port(), "arm_command")
        builder.ExportOutput(navigation.get_state_output_port(), "nav_state")
        builder.ExportOutput(arm.get_state_output_port(), "arm_state")
    for name in ("fetch_state", "body_poses", "head_camera_color_image", "head_camera_depth_image",
                 "head_camera_label_image"):
        builder.ExportOutput(station.diagram.GetOutputPort(name), name)

    visualizer = None
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role

        meshcat.SetCameraPose(*overview_camera(episode.home.bounds))
        params = MeshcatVisualizerParams(publish_period=scenario.publish_period, role=Role.kIllustration)
        visualizer = MeshcatVisualizer.AddToBuilder(builder, station.diagram.GetOutputPort("query_object"), meshcat,
                                                    params)
    diagram = builder.Build()
    diagram.set_name("fetch_home")
    return FetchPipeline(diagram=diagram, station=station, grid=grid, kinematics=kinematics,
                         scene_frames=scene_frames, place_spot=place_spot, policy=policy, visualizer=visualizer)


def _add_decision_layer(builder, station: FetchStation, navigation, arm, control_plant, scenario: FetchScenario,
                        policy, scene_frames: PoseGraph, on_decision):
    """OwmmAgent (with `policy`), ActionDispatcher, EpisodeMonitor and the "scene_frames"
    source, wired by port name; exports `action`, `status` and `flags`."""
    from systems.fetch.agent import OwmmAgent
    from systems.fetch.dispatcher import ActionDispatcher
    from systems.fetch.monitor import EpisodeMonitor

    episode, sc = station.episode, scenario
    frames = builder.AddNamedSystem("scene_frames", ConstantValueSource(AbstractValue.Make(scene_frames)))
    agent = builder.AddNamedSystem("agent", OwmmAgent(
        policy=policy, instruction=episode.instruction, kinematics=FetchKinematics(plant=control_plant),
        max_steps=sc.max_steps, world_state_size=station.world_state_size, period=sc.decision_period,
        on_decision=on_decision))
    dispatcher = builder.AddNamedSystem("dispatcher", ActionDispatcher(
        kinematics=FetchKinematics(plant=control_plant), intrinsics=station.intrinsics))
    monitor = builder.AddNamedSystem("monitor", EpisodeMonitor(
        episode=episode, plant=station.plant, target_body=station.object_bodies[episode.target],
        kinematics=FetchKinematics(plant=control_plant), fetch_instance=station.fetch,
        max_steps=sc.max_steps, max_time=sc.max_sim_time, repeats=sc.dead_loop_repeats,
        no_progress=sc.dead_loop_no_progress, stop_on_dead_loop=sc.stop_on_dead_loop,
        lenient_radius=sc.lenient_radius, world_state_size=station.world_state_size, period=sc.decision_period))
    fetch_state = station.diagram.GetOutputPort("fetch_state")
    world_state = station.diagram.GetOutputPort("world_state")
    depth = station.diagram.GetOutputPort("head_camera_depth_image")
    builder.Connect(station.diagram.GetOutputPort("head_camera_color_image"), agent.get_color_image_input_port())
    builder.Connect(depth, agent.get_depth_image_input_port())
    builder.Connect(station.diagram.GetOutputPort("head_camera_label_image"), agent.get_label_image_input_port())
    builder.Connect(fetch_state, agent.get_robot_state_input_port())
    builder.Connect(world_state, agent.get_world_state_input_port())
    builder.Connect(dispatcher.get_status_output_port(), agent.get_status_input_port())
    builder.Connect(frames.get_output_port(), agent.get_scene_frames_input_port())
    builder.Connect(agent.get_action_output_port(), dispatcher.get_action_input_port())
    builder.Connect(depth, dispatcher.get_depth_image_input_port())
    builder.Connect(fetch_state, dispatcher.get_robot_state_input_port())
    builder.Connect(navigation.get_state_output_port(), dispatcher.get_nav_state_input_port())
    builder.Connect(arm.get_state_output_port(), dispatcher.get_arm_state_input_port())
    builder.Connect(frames.get_output_port(), dispatcher.get_scene_frames_input_port())
    builder.Connect(dispatcher.get_nav_command_output_port(), navigation.get_command_input_port())
    builder.Connect(dispatcher.get_arm_command_output_port(), arm.get_command_input_port())
    builder.Connect(world_state, monitor.get_world_state_input_port())
    builder.Connect(dispatcher.get_status_output_port(), monitor.get_status_input_port())
    builder.Connect(agent.get_action_output_port(), monitor.get_action_input_port())
    builder.ExportOutput(monitor.get_flags_output_port(), "flags")
    builder.ExportOutput(dispatcher.get_status_output_port(), "status")
    builder.ExportOutput(agent.get_action_output_port(), "action")
