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
grasps (see systems/fetch_arm.py). Self-collisions of the robot are filtered.

(No `from __future__ import annotations` here: pydrake's yaml_load_typed needs the
scenario dataclasses' field types as real types, not strings.)
"""

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_load_typed
from pydrake.geometry import (Box, CollisionFilterDeclaration, Cylinder, GeometrySet, HalfSpace,
                              MakeRenderEngineVtk, ProximityProperties, RenderEngineVtkParams,
                              Sphere, AddCompliantHydroelasticProperties,
                              AddContactMaterial, AddRigidHydroelasticProperties)
from pydrake.geometry import ClippingRange, ColorRenderCamera, DepthRange, DepthRenderCamera, RenderCameraCore
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import (AddMultibodyPlant, CoulombFriction, MultibodyPlantConfig)
from pydrake.multibody.tree import PdControllerGains, SpatialInertia, UnitInertia
from pydrake.multibody.inverse_kinematics import (DifferentialInverseKinematicsIntegrator,
                                                  DifferentialInverseKinematicsParameters)
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ZeroOrderHold
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from common.errors import UserError
from systems.fetch_arm import ArmParams, FetchArm
from systems.fetch_command import FetchCommandMux
from systems.fetch_geometry import Intrinsics
from systems.fetch_homes import WALL_HEIGHT, Episode, Furniture, Home, OccupancyGrid, PlacedObject
from systems.fetch_navigation import FetchNavigation, GridPlanner, NavParams
from systems.fetch_robot import (ARM8, CAMERA_BODY, CARRY, FetchGravityCompensation,
                                 FetchKinematics, add_fetch, make_control_plant)

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_DIR = ROOT / "scenarios" / "fetch"


# ----------------------------------------------------------------------------------------------
@dataclass(kw_only=True)
class CameraConfig:
    # Image size [px] of the head RGB-D camera (and of the scene frames).
    width: int = 640
    height: int = 480
    # Vertical field of view [deg]; the MJCF's head_camera_rgb has fovy = 50.
    fov_y_deg: float = 50.0
    # Clipping and depth range [m].
    near: float = 0.05
    far: float = 15.0
    depth_max: float = 10.0


@dataclass(kw_only=True)
class FetchGains:
    # PD gains of the plant's actuators (PdControllerGains), per group.
    # Base x / y prismatic joints [N/m, N s/m].
    base_kp: float = 2.0e4
    base_kd: float = 4.0e3
    # Base yaw [N m/rad, N m s/rad].
    yaw_kp: float = 4.0e3
    yaw_kd: float = 1.0e3
    # Torso lift [N/m, N s/m].
    torso_kp: float = 2.0e4
    torso_kd: float = 2.0e3
    # Arm joints shoulder_pan .. wrist_roll [N m/rad, N m s/rad].
    arm_kp: list[float] = field(default_factory=lambda: [600.0, 600.0, 400.0, 400.0, 200.0, 200.0, 100.0])
    arm_kd: list[float] = field(default_factory=lambda: [60.0, 60.0, 40.0, 40.0, 20.0, 20.0, 10.0])
    # Head pan / tilt.
    head_kp: float = 40.0
    head_kd: float = 4.0
    # Fingers [N/m, N s/m]; the closing force saturates at the URDF effort limit (60 N).
    finger_kp: float = 2000.0
    finger_kd: float = 40.0


@dataclass(kw_only=True)
class FetchScenario:
    # Free text shown by `app.py list`.
    description: str = ""
    # Episode seed: the home, objects, task and start pose are generated from it. Seeds
    # 900000.. are the test split, 800000.. validation, 0.. training (systems/fetch_homes.py).
    seed: int = 900000
    # Number of objects in the home (target included); -1 draws 4..7 from the seed.
    num_objects: int = -1
    # "generated": a seeded home (systems/fetch_homes.make_episode); "single_table": the
    # one-room skill-test scene (a table and a shelf, one mug), for fast smoke runs.
    layout: str = "generated"
    # Plant discrete time step [s] (SAP).
    time_step: float = 0.005
    # Sample period of the controllers' commands to the plant (desired state, gravity
    # feed-forward) [s].
    control_period: float = 0.01
    # Head camera.
    camera: CameraConfig = field(default_factory=CameraConfig)
    # PD gains of every actuated joint.
    gains: FetchGains = field(default_factory=FetchGains)
    # Agent: "expert" (scripted, reads ground truth) or "replay" (replies from `replies`).
    agent: str = "expert"
    # Replies for the "replay" agent, one per decision (used by tests and demos).
    replies: list[str] = field(default_factory=list)
    # Decision budget: the episode stops after this many agent replies.
    max_steps: int = 20
    # Simulated-time budget [s].
    max_sim_time: float = 400.0
    # Agent decision check period [s] (the agent only acts when the dispatcher is idle).
    decision_period: float = 0.05
    # Dead loop: the same action with the same arguments this many times in a row ...
    dead_loop_repeats: int = 3
    # ... or this many decisions without reaching a new stage.
    dead_loop_no_progress: int = 10
    # Stop the episode when a dead loop is detected.
    stop_on_dead_loop: bool = True
    # Lenient success radius around the goal receptacle [m] (OWMM-Agent's released value).
    lenient_radius: float = 1.7
    # Meshcat publish period when recording [s].
    publish_period: float = 0.1
    # Base cruise speed [m/s] and yaw rate [rad/s].
    nav_speed: float = 0.6
    nav_yaw_rate: float = 1.2


def load_scenario(path: str | Path, *, overrides: dict | None = None) -> FetchScenario:
    """Loads a scenario YAML (then applies overrides {field: value}); errors name the file."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: no such scenario file")
    try:
        scenario = yaml_load_typed(schema=FetchScenario, filename=str(path))
    except RuntimeError as e:
        raise UserError(f"{path}: {e}") from None
    for key, value in (overrides or {}).items():
        if not hasattr(scenario, key):
            raise UserError(f"{path}: unknown field {key!r}")
        setattr(scenario, key, type(getattr(scenario, key))(value))
    if scenario.layout not in ("generated", "single_table"):
        raise UserError(f"{path}: layout must be 'generated' or 'single_table', got {scenario.layout!r}")
    if scenario.agent not in ("expert", "replay"):
        raise UserError(f"{path}: agent must be 'expert' or 'replay', got {scenario.agent!r}")
    if scenario.time_step <= 0 or scenario.time_step > 0.01:
        raise UserError(f"{path}: time_step {scenario.time_step} outside (0, 0.01] s")
    if len(scenario.gains.arm_kp) != 7 or len(scenario.gains.arm_kd) != 7:
        raise UserError(f"{path}: gains.arm_kp and gains.arm_kd need 7 entries")
    return scenario


# ----------------------------------------------------------------------------------------------
FURNITURE_FRICTION = CoulombFriction(0.8, 0.8)
OBJECT_FRICTION = CoulombFriction(1.0, 1.0)


def _rigid_props(friction=FURNITURE_FRICTION) -> ProximityProperties:
    props = ProximityProperties()
    AddContactMaterial(dissipation=5.0, friction=friction, properties=props)
    AddRigidHydroelasticProperties(resolution_hint=0.1, properties=props)
    return props


def _furniture_parts(f: Furniture) -> list[tuple[tuple[float, float, float], tuple[float, float, float], tuple]]:
    """Boxes (centre in F, size, rgb) that make a piece of furniture."""
    d, w, h = f.depth, f.width, f.height
    c = f.color
    dark = tuple(0.7 * v for v in c)
    top = 0.04
    if f.kind in ("kitchen table", "dining table", "coffee table", "desk"):
        legs = [((sx * (d / 2 - 0.05), sy * (w / 2 - 0.05), (h - top) / 2), (0.05, 0.05, h - top), dark)
                for sx in (-1, 1) for sy in (-1, 1)]
        return [((0, 0, h - top / 2), (d, w, top), c)] + legs
    if f.kind == "sofa":
        back = 0.22
        return [((0, 0, h / 2), (d, w, h), c),
                ((-d / 2 + back / 2, 0, 0.85 / 2 + h / 2), (back, w, 0.85 - h), dark),
                ((0, w / 2 - 0.08, h + 0.1), (d, 0.16, 0.2), dark),
                ((0, -w / 2 + 0.08, h + 0.1), (d, 0.16, 0.2), dark)]
    if f.kind == "bed":
        return [((0, 0, h / 2), (d, w, h), c),
                ((0, w / 2 - 0.04, 0.45), (d, 0.08, 0.9), (0.45, 0.3, 0.2))]
    if f.kind == "shelf":
        return [((0, 0, h / 2), (d, w, h), c)] + [
            ((d / 2 - 0.005, 0, z), (0.012, w * 0.95, 0.02), dark) for z in (0.28, 0.56)]
    return [((0, 0, h - top / 2), (d, w, top), dark), ((0, 0, (h - top) / 2), (d * 0.98, w * 0.98, h - top), c)]


def add_home(plant, home: Home) -> dict[str, object]:
    """Floor, walls and furniture (welded bodies); returns {furniture name: body}."""
    world = plant.world_body()
    props = _rigid_props()
    plant.RegisterCollisionGeometry(world, RigidTransform(), HalfSpace(), "floor", props)
    x0, y0, x1, y1 = home.bounds
    plant.RegisterVisualGeometry(world, RigidTransform([(x0 + x1) / 2, (y0 + y1) / 2, -0.01]),
                                 Box(x1 - x0 + 2, y1 - y0 + 2, 0.02), "ground_visual", [0.35, 0.35, 0.33, 1])
    instance = plant.AddModelInstance("home")
    for r in home.rooms:
        rx0, ry0, rx1, ry1 = r.bounds
        plant.RegisterVisualGeometry(world, RigidTransform([(rx0 + rx1) / 2, (ry0 + ry1) / 2, 0.0005]),
                                     Box(rx1 - rx0, ry1 - ry0, 0.001), f"floor_{r.name}", [*r.floor_color, 1])
    walls = plant.AddRigidBody("walls", instance, SpatialInertia.Zero())
    plant.WeldFrames(plant.world_frame(), walls.body_frame())
    for k, (cx, cy, sx, sy) in enumerate(home.walls):
        X = RigidTransform([cx, cy, WALL_HEIGHT / 2])
        plant.RegisterCollisionGeometry(walls, X, Box(sx, sy, WALL_HEIGHT), f"wall_{k}", props)
        plant.RegisterVisualGeometry(walls, X, Box(sx, sy, WALL_HEIGHT), f"wall_{k}", [0.92, 0.91, 0.88, 1])
    bodies = {}
    for f in home.furniture:
        body = plant.AddRigidBody(f.name, instance, SpatialInertia.Zero())
        plant.WeldFrames(plant.world_frame(), body.body_frame(),
                         RigidTransform(RollPitchYaw(0, 0, f.yaw), [f.x, f.y, 0.0]))
        for k, (p, size, rgb) in enumerate(_furniture_parts(f)):
            X = RigidTransform(list(p))
            plant.RegisterCollisionGeometry(body, X, Box(*size), f"{f.name}_{k}", props)
            plant.RegisterVisualGeometry(body, X, Box(*size), f"{f.name}_{k}", [*rgb, 1])
        bodies[f.name] = body
    return bodies


def object_shape(o: PlacedObject):
    if o.shape == "cylinder":
        return Cylinder(o.size[0], o.size[1])
    if o.shape == "box":
        return Box(*o.size)
    return Sphere(o.size[0])


def add_objects(plant, objects, *, hydroelastic: set[str] = frozenset()) -> dict[str, object]:
    """Free bodies for the pickable objects; returns {body name: body}.

    Objects named in `hydroelastic` get compliant-hydroelastic contact (the task's target:
    a contact patch against the fingers); the others use point contact, which costs about
    a fifth as much per resting object."""
    instance = plant.AddModelInstance("objects")
    bodies = {}
    for o in objects:
        shape = object_shape(o)
        if o.shape == "cylinder":
            G = UnitInertia.SolidCylinder(o.size[0], o.size[1], [0, 0, 1])
        elif o.shape == "box":
            G = UnitInertia.SolidBox(*o.size)
        else:
            G = UnitInertia.SolidSphere(o.size[0])
        body = plant.AddRigidBody(o.body, instance, SpatialInertia(o.mass, np.zeros(3), G))
        props = ProximityProperties()
        AddContactMaterial(dissipation=5.0, friction=OBJECT_FRICTION, properties=props)
        if o.body in hydroelastic:
            AddCompliantHydroelasticProperties(resolution_hint=0.02, hydroelastic_modulus=2e6, properties=props)
        plant.RegisterCollisionGeometry(body, RigidTransform(), shape, o.body, props)
        plant.RegisterVisualGeometry(body, RigidTransform(), shape, o.body, [*o.rgb, 1])
        bodies[o.body] = body
    return bodies


def object_initial_pose(o: PlacedObject, surface_z: float) -> RigidTransform:
    return RigidTransform(RollPitchYaw(0, 0, o.yaw), [o.x, o.y, surface_z + o.height / 2 + 0.001])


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
            from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role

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
    from systems.fetch_agent import OwmmAgent
    from systems.fetch_dispatcher import ActionDispatcher
    from systems.fetch_homes import choose_place_spot
    from systems.fetch_monitor import EpisodeMonitor
    from systems.fetch_pose_graph import PoseGraph

    sc, plant = station.scenario, station.plant
    station.pose_graph = PoseGraph()
    station.place_spot = choose_place_spot(station.episode, station.grid)
    n_world = plant.num_multibody_states()
    if policy == "expert":
        from systems.fetch_expert import ExpertPolicy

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


def make_policy(scenario: FetchScenario):
    if scenario.agent == "expert":
        return "expert"
    from systems.fetch_agent import ReplayPolicy

    return ReplayPolicy(scenario.replies)


def run_episode(*, episode: Episode, scenario: FetchScenario, policy=None, out_dir: Path | None = None,
                record: bool = False, log=None, on_decision=None) -> dict:
    """Builds the station, renders the pose graph, simulates until the monitor ends the
    episode, and returns the summary. With `out_dir`: writes summary.json, steps.jsonl,
    frames/, ego/ and (with `record`) recording.html, also when the run fails part-way."""
    import json
    import time as _time

    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import EventStatus

    from systems.fetch_pose_graph import render_pose_graph, sample_frame_specs

    out_dir = Path(out_dir) if out_dir is not None else None
    steps_log: list[dict] = []
    if out_dir is not None:
        (out_dir / "ego").mkdir(parents=True, exist_ok=True)
        (out_dir / "frames").mkdir(parents=True, exist_ok=True)
        (out_dir / "steps.jsonl").write_text("")

    extra_hook = on_decision

    def on_decision(obs, action):
        if extra_hook is not None:
            extra_hook(obs, action)
        p = action.parsed
        entry = {"step": action.seq, "time": round(action.time, 3), "reply": action.reply,
                 "valid": bool(p is not None and p.ok),
                 "history_before": list(obs.status.history[-3:]),
                 "base": [round(float(v), 3) for v in obs.robot_q[:3]]}
        if p is not None and not p.ok:
            entry["error"] = p.message
        steps_log.append(entry)
        if out_dir is not None:
            from PIL import Image

            Image.fromarray(obs.rgb).save(out_dir / "ego" / f"step_{action.seq:02d}.png")
            with open(out_dir / "steps.jsonl", "a") as fh:
                fh.write(json.dumps(entry) + "\n")

    meshcat = None
    if record and out_dir is not None:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
    policy = policy if policy is not None else make_policy(scenario)
    t_build = _time.time()
    station = FetchStation(episode=episode, scenario=scenario, meshcat=meshcat,
                           decision_layer=lambda st, b: add_decision_layer(st, b, policy=policy,
                                                                           on_decision=on_decision))
    specs = sample_frame_specs(episode, station.grid, station.place_spot)
    render_pose_graph(station, specs, station.pose_graph)
    if out_dir is not None:
        from PIL import Image

        for f in station.pose_graph.frames:
            Image.fromarray(f.rgb).save(out_dir / "frames" / f"frame_{f.index}.png")
        (out_dir / "frames" / "frames.json").write_text(json.dumps(
            [{"index": f.index, "kind": f.spec.kind, "base": f.spec.base, "head": f.spec.head,
              "X_WC": np.round(f.X_WC, 6).tolist()} for f in station.pose_graph.frames], indent=1))
    build_time = _time.time() - t_build
    simulator = Simulator(station.diagram)
    context = simulator.get_mutable_context()
    mon_ctx = station.monitor.GetMyContextFromRoot(context)

    def monitor(root_context):
        flags = station.monitor.GetOutputPort("flags").Eval(mon_ctx)
        return EventStatus.ReachedTermination(station.monitor, flags.done_reason) if flags.done \
            else EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    if station.visualizer is not None:
        station.visualizer.StartRecording(False)
    error = ""
    t0 = _time.time()
    c0 = _time.process_time()
    try:
        simulator.Initialize()
        simulator.AdvanceTo(scenario.max_sim_time + 1.0)
    except BaseException as e:  # write what we have (also on Ctrl-C), then re-raise
        error = f"{type(e).__name__}: {e}"
        raise
    finally:
        wall = _time.time() - t0
        cpu = _time.process_time() - c0
        sim_time = context.get_time()
        flags = station.monitor.GetOutputPort("flags").Eval(mon_ctx)
        status = station.dispatcher.GetOutputPort("status").Eval(station.dispatcher.GetMyContextFromRoot(context))
        last_action = station.agent.GetOutputPort("action").Eval(station.agent.GetMyContextFromRoot(context))
        summary = {
            "seed": episode.seed, "instruction": episode.instruction,
            "target": episode.target_object.name, "start_receptacle": episode.start_receptacle,
            "goal_receptacle": episode.goal_receptacle,
            "success_strict": flags.success_strict, "success_lenient": flags.success_lenient,
            "stages": {"at_object": flags.at_object, "holding": flags.holding, "at_goal": flags.at_goal,
                       "placed": flags.placed},
            "dead_loop": flags.dead_loop, "dead_loop_reason": flags.dead_loop_reason,
            # Decisions whose outcome is in the history (a reply made in the very tick the
            # episode ended is not counted; `decisions` counts every reply).
            "steps": status.seq, "decisions": last_action.seq, "done_reason": flags.done_reason or ("error" if error else "time limit"),
            "sim_time": round(sim_time, 3), "wall_time": round(wall, 3), "build_time": round(build_time, 3),
            "real_time_factor": round(sim_time / wall, 3) if wall > 0 else None,
            # CPU time of this process during the simulation (all threads): the machine-load
            # independent speed; real_time_factor_cpu = sim_time / cpu_time.
            "cpu_time": round(cpu, 3),
            "real_time_factor_cpu": round(sim_time / cpu, 3) if cpu > 0 else None,
            "object_final": [round(v, 4) for _, v in flags.extra],
            "history": list(status.history), "error": error,
        }
        if out_dir is not None:
            (out_dir / "summary.json").write_text(json.dumps(summary, indent=1))
            if station.visualizer is not None:
                station.visualizer.StopRecording()
                station.visualizer.PublishRecording()
                (out_dir / "recording.html").write_text(meshcat.StaticHtml())
        if log is not None:
            log(summary)
    return summary
