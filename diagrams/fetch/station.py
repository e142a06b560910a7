"""The Fetch home station: one Diagram with the plant (Fetch + generated home + objects),
the head RGB-D camera, the skills, the action dispatcher, the agent and the episode monitor.

    RgbdSensor (head) + scene frames + history + instruction ─► OwmmAgent ─► AgentAction
      ─► ActionDispatcher ─► FetchNavigation (base, head) | FetchArm (+ diff IK integrator)
      ─► FetchCommandMux ─► plant PD actuators (desired state); FetchGravityCompensation ─► actuation
      ─► outcome text ─► DispatchStatus.history ─► OwmmAgent;  EpisodeMonitor watches it all.

Physics: discrete MultibodyPlant (SAP, `time_step`), hydroelastic contact with point-contact
fallback. The base is dynamic, on PD actuators of its x / y / yaw joints (not kinematic).
Furniture and walls are welded boxes (one body per piece, so the label image tells them
apart); objects are free bodies with compliant-hydroelastic primitives; grasps are contact
grasps (see systems/fetch/arm.py). Self-collisions of the robot are filtered.

(No `from __future__ import annotations` here: pydrake's yaml_load_typed needs the
scenario dataclasses' field types as real types, not strings.)
"""

import math

import numpy as np
from pydrake.geometry import (
    ClippingRange,
    CollisionFilterDeclaration,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    GeometrySet,
    MakeRenderEngineVtk,
    RenderCameraCore,
    RenderEngineVtkParams,
)
from pydrake.math import RigidTransform
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsIntegrator,
    DifferentialInverseKinematicsParameters,
)
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import PdControllerGains
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ZeroOrderHold
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from diagrams.fetch.home import add_home, add_objects, object_initial_pose
from models.fetch.robot import (
    ARM8,
    CAMERA_BODY,
    CARRY,
    FetchKinematics,
    add_fetch,
    make_control_plant,
)
from scenarios.fetch.homes import Episode, OccupancyGrid
from scenarios.fetch.schema import FetchGains, FetchScenario
from skills.fetch.arm import ArmParams
from skills.fetch.geometry import Intrinsics
from skills.fetch.navigation import GridPlanner, NavParams
from systems.fetch.arm import FetchArm
from systems.fetch.command_mux import FetchCommandMux
from systems.fetch.gravity_compensation import FetchGravityCompensation
from systems.fetch.navigation import FetchNavigation


# ----------------------------------------------------------------------------------------------
class FetchStation:
    """Builds and holds the diagram for one episode.

    Members after construction: `diagram`, `plant`, `scene_graph`, `fetch` (model instance),
    `camera` (RgbdSensor), `intrinsics`, `grid` (OccupancyGrid), `planner`, `kinematics`,
    `furniture_bodies`, `object_bodies`, and the named systems `navigation`, `arm`, `diff_ik`,
    `mux`, `gravity`, and (when an agent is given) `agent`, `dispatcher`, `monitor`.

    `agent_factory(station) -> LeafSystem` and `dispatcher_factory` / `monitor_factory` add
    the decision layer; without them the skills' command inputs are exported as diagram
    inputs `nav_command` and `arm_command` (skill tests drive them directly).
    """

    def __init__(self, *, episode: Episode, scenario: FetchScenario, meshcat=None,
                 decision_layer=None):
        self.episode = episode
        self.scenario = scenario
        builder = DiagramBuilder()
        config = MultibodyPlantConfig(time_step=scenario.time_step, discrete_contact_approximation="sap",
                                      contact_model="hydroelastic_with_fallback")
        plant, scene_graph = AddMultibodyPlant(config, builder)
        self.plant, self.scene_graph = plant, scene_graph
        self.fetch = add_fetch(plant)
        self.furniture_bodies = add_home(plant, episode.home)
        self.object_bodies = add_objects(plant, episode.objects, hydroelastic={episode.target})
        self._set_gains(scenario.gains)
        plant.Finalize()
        for o in episode.objects:
            f = episode.home.furniture_named(o.receptacle)
            plant.SetDefaultFloatingBaseBodyPose(self.object_bodies[o.body], object_initial_pose(o, f.height))
        self._set_default_robot(episode.start_pose)
        self._filter_self_collisions()

        # Head RGB-D camera on the optical frame of the MJCF (+z forward, +x right, +y down).
        scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
        cam = scenario.camera
        info = CameraInfo(cam.width, cam.height, math.radians(cam.fov_y_deg))
        core = RenderCameraCore("vtk", info, ClippingRange(cam.near, cam.far), RigidTransform())
        camera_body = plant.GetBodyByName(CAMERA_BODY, self.fetch)
        self.camera = builder.AddNamedSystem("head_camera", RgbdSensor(
            plant.GetBodyFrameIdOrThrow(camera_body.index()), RigidTransform(),
            ColorRenderCamera(core, False), DepthRenderCamera(core, DepthRange(cam.near, cam.depth_max))))
        builder.Connect(scene_graph.get_query_output_port(), self.camera.GetInputPort("geometry_query"))
        self.intrinsics = Intrinsics.from_fov_y(cam.width, cam.height, math.radians(cam.fov_y_deg))

        # Control stack.
        self.control_plant = make_control_plant()
        self.kinematics = FetchKinematics(plant=self.control_plant)
        self.grid = OccupancyGrid(home=episode.home)
        nav_params = NavParams(speed=scenario.nav_speed, yaw_rate=scenario.nav_yaw_rate)
        self.planner = GridPlanner(grid=self.grid, res=nav_params.plan_res,
                                   wall_clearance=nav_params.wall_clearance, wall_penalty=nav_params.wall_penalty,
                                   goal_wall_clearance=nav_params.goal_wall_clearance,
                                   goal_slack=nav_params.goal_slack)
        robot_state = plant.get_state_output_port(self.fetch)
        self.navigation = builder.AddNamedSystem("navigation", FetchNavigation(
            planner=self.planner, params=nav_params, initial_pose=episode.start_pose,
            robot_q_index=self.kinematics.q_index))
        arm_params = ArmParams()
        self.arm = builder.AddNamedSystem("arm", FetchArm(kinematics=FetchKinematics(plant=self.control_plant),
                                                          params=arm_params))
        self.diff_ik = builder.AddNamedSystem("diff_ik", self._make_diff_ik(arm_params.period))
        self.mux = builder.AddNamedSystem("command_mux", FetchCommandMux())
        self.gravity = builder.AddNamedSystem("gravity_compensation",
                                              FetchGravityCompensation(plant=self.control_plant))
        builder.Connect(robot_state, self.navigation.GetInputPort("robot_state"))
        builder.Connect(robot_state, self.arm.GetInputPort("robot_state"))
        builder.Connect(robot_state, self.diff_ik.GetInputPort("robot_state"))
        builder.Connect(robot_state, self.gravity.GetInputPort("robot_state"))
        builder.Connect(self.arm.GetOutputPort("X_WE_desired"), self.diff_ik.GetInputPort("X_AE_desired"))
        builder.Connect(self.arm.GetOutputPort("use_robot_state"), self.diff_ik.GetInputPort("use_robot_state"))
        builder.Connect(self.diff_ik.GetOutputPort("joint_positions"), self.arm.GetInputPort("ik_positions"))
        builder.Connect(self.navigation.GetOutputPort("base_desired"), self.mux.GetInputPort("base_desired"))
        builder.Connect(self.navigation.GetOutputPort("head_desired"), self.mux.GetInputPort("head_desired"))
        builder.Connect(self.arm.GetOutputPort("arm_desired"), self.mux.GetInputPort("arm_desired"))
        builder.Connect(self.arm.GetOutputPort("gripper_desired"), self.mux.GetInputPort("gripper_desired"))
        # The controllers' outputs are sampled at `control_period` (zero-order holds), so the
        # Python systems run at that rate rather than at every plant step.
        hold_q = builder.AddNamedSystem("desired_state_hold", ZeroOrderHold(scenario.control_period, 30))
        hold_u = builder.AddNamedSystem("gravity_hold", ZeroOrderHold(scenario.control_period, 15))
        builder.Connect(self.mux.GetOutputPort("desired_state"), hold_q.get_input_port())
        builder.Connect(hold_q.get_output_port(), plant.get_desired_state_input_port(self.fetch))
        builder.Connect(self.gravity.GetOutputPort("actuation"), hold_u.get_input_port())
        builder.Connect(hold_u.get_output_port(), plant.get_actuation_input_port(self.fetch))

        self.agent = self.dispatcher = self.monitor = None
        if decision_layer is not None:
            decision_layer(self, builder)
        else:
            builder.ExportInput(self.navigation.GetInputPort("command"), "nav_command")
            builder.ExportInput(self.arm.GetInputPort("command"), "arm_command")

        self.meshcat = meshcat
        self.visualizer = None
        if meshcat is not None:
            from pydrake.geometry import (
                MeshcatVisualizer,
                MeshcatVisualizerParams,
                Role,
            )

            params = MeshcatVisualizerParams(publish_period=scenario.publish_period, role=Role.kIllustration)
            self.visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)
        self.diagram = builder.Build()
        self.diagram.set_name("fetch_home")

    # -- construction helpers -------------------------------------------------------------
    def _set_gains(self, g: FetchGains):
        plant = self.plant
        kp = {"base_x_joint": g.base_kp, "base_y_joint": g.base_kp, "base_yaw_joint": g.yaw_kp,
              "torso_lift_joint": g.torso_kp, "head_pan_joint": g.head_kp, "head_tilt_joint": g.head_kp,
              "r_gripper_finger_joint": g.finger_kp, "l_gripper_finger_joint": g.finger_kp}
        kd = {"base_x_joint": g.base_kd, "base_y_joint": g.base_kd, "base_yaw_joint": g.yaw_kd,
              "torso_lift_joint": g.torso_kd, "head_pan_joint": g.head_kd, "head_tilt_joint": g.head_kd,
              "r_gripper_finger_joint": g.finger_kd, "l_gripper_finger_joint": g.finger_kd}
        for n, p_, d_ in zip(ARM8[1:], g.arm_kp, g.arm_kd):
            kp[n], kd[n] = p_, d_
        # (GetJointActuatorIndices(instance) is empty before Finalize; filter by instance.)
        for a in plant.GetJointActuatorIndices():
            act = plant.get_mutable_joint_actuator(a)
            if act.model_instance() != self.fetch:
                continue
            n = act.joint().name()
            act.set_controller_gains(PdControllerGains(p=kp[n], d=kd[n]))

    def _set_default_robot(self, pose):
        plant = self.plant
        q = dict(zip(("base_x_joint", "base_y_joint", "base_yaw_joint"), pose))
        q.update(dict(zip(ARM8, CARRY)))
        q.update({"head_tilt_joint": 0.45, "r_gripper_finger_joint": 0.05, "l_gripper_finger_joint": 0.05})
        for n, v in q.items():
            j = plant.GetJointByName(n, self.fetch)
            if j.type_name() == "prismatic":
                j.set_default_translation(v)
            else:
                j.set_default_angle(v)

    def _filter_self_collisions(self):
        plant = self.plant
        ids = []
        for b in plant.GetBodyIndices(self.fetch):
            ids += plant.GetCollisionGeometriesForBody(plant.get_body(b))
        self.scene_graph.collision_filter_manager().Apply(
            CollisionFilterDeclaration().ExcludeWithin(GeometrySet(ids)))

    def _make_diff_ik(self, period: float):
        cp = self.control_plant
        n = cp.num_positions()
        params = DifferentialInverseKinematicsParameters(n, cp.num_velocities())
        params.set_time_step(period)
        lo = np.zeros(n)
        hi = np.zeros(n)
        for name in ARM8[1:]:
            k = self.kinematics.q_index[name]
            lo[k], hi[k] = -1.5, 1.5
        params.set_joint_velocity_limits((lo, hi))
        params.set_joint_position_limits((cp.GetPositionLowerLimits(), cp.GetPositionUpperLimits()))
        params.set_end_effector_translational_velocity_limits([-0.3] * 3, [0.3] * 3)
        params.set_end_effector_angular_speed_limit(1.0)
        return DifferentialInverseKinematicsIntegrator(
            cp, cp.world_frame(), cp.GetFrameByName("grip_frame"), period, params)

    # -- queries -------------------------------------------------------------------------
    def robot_q(self, root_context) -> np.ndarray:
        pc = self.plant.GetMyContextFromRoot(root_context)
        return self.plant.GetPositions(pc, self.fetch)

    def object_pose(self, root_context, body: str) -> RigidTransform:
        pc = self.plant.GetMyContextFromRoot(root_context)
        return self.plant.EvalBodyPoseInWorld(pc, self.object_bodies[body])



# ----------------------------------------------------------------------------------------------
def add_decision_layer(station: FetchStation, builder, *, policy, on_decision=None):
    """Adds the pose graph holder, OwmmAgent (with `policy`), ActionDispatcher and
    EpisodeMonitor to a station under construction, wired by port name."""
    from scenarios.fetch.homes import choose_place_spot
    from skills.fetch.pose_graph import PoseGraph
    from systems.fetch.agent import OwmmAgent
    from systems.fetch.dispatcher import ActionDispatcher
    from systems.fetch.monitor import EpisodeMonitor

    sc, plant = station.scenario, station.plant
    station.pose_graph = PoseGraph()
    station.place_spot = choose_place_spot(station.episode, station.grid)
    n_world = plant.num_multibody_states()
    if policy == "expert":
        from skills.fetch.expert import ExpertPolicy

        policy = ExpertPolicy(episode=station.episode, plant=plant, object_bodies=station.object_bodies,
                              furniture_bodies=station.furniture_bodies, intrinsics=station.intrinsics,
                              place_spot=station.place_spot, fetch_instance=station.fetch)
    station.policy = policy
    kin = FetchKinematics(plant=station.control_plant)
    station.agent = builder.AddNamedSystem("agent", OwmmAgent(
        policy=policy, instruction=station.episode.instruction, pose_graph=station.pose_graph, kinematics=kin,
        max_steps=sc.max_steps, world_state_size=n_world, period=sc.decision_period, on_decision=on_decision))
    station.dispatcher = builder.AddNamedSystem("dispatcher", ActionDispatcher(
        pose_graph=station.pose_graph, kinematics=FetchKinematics(plant=station.control_plant),
        intrinsics=station.intrinsics))
    station.monitor = builder.AddNamedSystem("monitor", EpisodeMonitor(
        episode=station.episode, plant=plant, target_body=station.object_bodies[station.episode.target],
        kinematics=FetchKinematics(plant=station.control_plant), fetch_instance=station.fetch,
        max_steps=sc.max_steps, max_time=sc.max_sim_time, repeats=sc.dead_loop_repeats,
        no_progress=sc.dead_loop_no_progress, stop_on_dead_loop=sc.stop_on_dead_loop,
        lenient_radius=sc.lenient_radius, world_state_size=n_world, period=sc.decision_period))
    robot_state = plant.get_state_output_port(station.fetch)
    world_state = plant.get_state_output_port()
    cam, agent, disp, mon = station.camera, station.agent, station.dispatcher, station.monitor
    builder.Connect(cam.GetOutputPort("color_image"), agent.GetInputPort("color_image"))
    builder.Connect(cam.GetOutputPort("depth_image_32f"), agent.GetInputPort("depth_image"))
    builder.Connect(cam.GetOutputPort("label_image"), agent.GetInputPort("label_image"))
    builder.Connect(robot_state, agent.GetInputPort("robot_state"))
    builder.Connect(world_state, agent.GetInputPort("world_state"))
    builder.Connect(disp.GetOutputPort("status"), agent.GetInputPort("status"))
    builder.Connect(agent.GetOutputPort("action"), disp.GetInputPort("action"))
    builder.Connect(cam.GetOutputPort("depth_image_32f"), disp.GetInputPort("depth_image"))
    builder.Connect(robot_state, disp.GetInputPort("robot_state"))
    builder.Connect(station.navigation.GetOutputPort("state"), disp.GetInputPort("nav_state"))
    builder.Connect(station.arm.GetOutputPort("state"), disp.GetInputPort("arm_state"))
    builder.Connect(disp.GetOutputPort("nav_command"), station.navigation.GetInputPort("command"))
    builder.Connect(disp.GetOutputPort("arm_command"), station.arm.GetInputPort("command"))
    builder.Connect(world_state, mon.GetInputPort("world_state"))
    builder.Connect(disp.GetOutputPort("status"), mon.GetInputPort("status"))
    builder.Connect(agent.GetOutputPort("action"), mon.GetInputPort("action"))
