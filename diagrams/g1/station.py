"""The G1 tabletop station: the Diagram "g1_station" that plays the hardware, as in Drake's
examples/hardware_sim and the manipulation course's MakeHardwareStation.

    desired_state ─► plant PD actuators (G1)         ◄─ GravityCompensation (robot model)
                     MultibodyPlant + SceneGraph: G1, table, floor, the instance's objects
    plant state ─► render_poses ─► render_scene_graph ─► head_camera (RgbdSensorDiscrete)
                                                      ─► head_camera_on_demand (RgbdSensor)

.. pydrake_system::

    name: g1_station
    input_ports:
    - desired_state
    - arm_torque
    output_ports:
    - robot_state
    - net_actuation
    - body_poses
    - contact_results
    - query_object
    - head_camera_rgb
    - head_camera_depth
    - perception_image
    - perception_label_image

``desired_state``: [q_d, v_d] of the G1's actuators (actuator order), the plant's PD
actuators' desired-state input. ``arm_torque`` exists in torque mode
(``arm_control="torque"``): the arms' joints then have no PD gains (pure effort input,
same effort limits) and take these torques ([left arm, right arm], each in
models/g1/robot.py: arm_joint_names order; gravity compensation included by its
source), while the waist and the fingers stay PD-controlled on ``desired_state`` (their
arm entries are ignored). ``robot_state``: [q, v] of the G1 (its own ordering);
``net_actuation``: the G1 actuators' net torques. ``body_poses``, ``contact_results``,
``query_object``: the plant's and the simulation SceneGraph's. The camera ports exist
when the station has its camera (``camera=True``): ``head_camera_rgb`` / ``_depth`` is the
streaming camera (sampled at camera.fps, held; blank until its first sample);
``perception_image`` / ``perception_label_image`` render the same view when evaluated
(perception classifies in its initialization event, before the first sample exists).
With a Meshcat, the station also draws itself there (illustration geometry and contact
forces), as MakeHardwareStation does.

The model is models/g1/generated/g1_station.urdf (made by models/g1/build_g1.py from
example-robot-data's G1); objects are models/objects/*.sdf; settings are
models/g1/g1_station.yaml (models/g1/config.py: G1StationConfig). Initial conditions are
the plant's defaults (robot posture: SetDefaultPositions; free objects: their default
floating-base poses), so a fresh context starts at the instance's state.

An instance's perturbation (scenarios/g1/perturbation.py) changes the world built here and
nothing else: the table (and what stands on it) at the perturbed height, the shifted
objects moved, the foam obstacle welded in place; `G1Station.X_WO` is the world's truth,
`X_WO_plan` and `X_WT_plan` are the unperturbed poses the pipeline's plan is resolved
against.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import (
    CollisionFilterDeclaration,
    MakeRenderEngineVtk,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    RenderEngineVtkParams,
    Role,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.meshcat import ContactVisualizer, ContactVisualizerParams
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex, RigidBody
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Adder, MatrixGain
from pydrake.systems.sensors import RgbdSensor, RgbdSensorDiscrete

from common.errors import UserError
from common.types import ARMS
from models.g1.config import G1StationConfig
from models.g1.robot import (
    ControlPlant,
    add_g1,
    arm_joint_names,
    check_same_ordering,
    instance_position_index,
    make_control_plant,
)
from models import render_world
from models.render_world import RenderWorld
from models.g1.scene import (
    OBJECTS,
    add_scene,
    camera_pose_in_body,
    clear_color,
    make_lights,
    resolve_frame_pose,
)
from scenarios.g1.perturbation import OBSTACLE_NAME
from scenarios.g1.schema import Instance
from systems.g1.gravity_compensation import GravityCompensation

# Where a recording opens [m, world frame]: in front of the robot and to its right, above the
# table, looking at the hands' workspace, so the robot, the table and the objects fill the view.
MESHCAT_CAMERA = (1.3, -0.95, 1.4)
MESHCAT_TARGET = (0.35, 0.0, 0.85)
# Meshcat drawing rate [s]; the runner records at the same rate.
MESHCAT_PUBLISH_PERIOD = 1 / 30


@dataclass(frozen=True, kw_only=True)
class G1Station:
    """What build_g1_station made: the Diagram and the models the pipeline builds on."""

    # The station Diagram "g1_station" (ports: see the module docstring).
    diagram: Diagram
    # The simulation plant inside `diagram`.
    plant: MultibodyPlant
    # The G1 in `plant`.
    g1: ModelInstanceIndex
    # The robot alone (differential IK, force estimators, gravity feed-forward).
    control: ControlPlant
    # The instance's objects by scenario name (bodies of `plant`).
    objects: dict[str, RigidBody]
    # The objects' initial poses in world (the plant's defaults for free objects).
    X_WO: dict[str, RigidTransform]
    # The hands' initial poses in world, "left_hand" / "right_hand" (at the initial posture).
    X_WH: dict[str, RigidTransform]
    # The poses the plan assumes: the objects' and the table top's without the instance's
    # perturbation (equal to X_WO and the configured table without one).
    X_WO_plan: dict[str, RigidTransform] = dataclasses.field(default_factory=dict)
    X_WT_plan: RigidTransform = dataclasses.field(default_factory=RigidTransform)
    # The perturbation's foam obstacle (a body of `plant` welded to the world), or None.
    obstacle: RigidBody | None = None
    # "position" (arm joints PD-controlled on desired_state) or "torque" (arm joints on
    # the arm_torque input).
    arm_control: str = "position"


def world_of(instance: Instance, cfg: G1StationConfig) -> tuple[Instance, G1StationConfig]:
    """The instance and station configuration of the world to build: with the instance's
    perturbation applied (table height, shifted objects), else the given ones."""
    p = instance.perturbation
    if p is None or not (p.height or p.shift):
        return instance, cfg
    offsets = {name: (tuple(np.add(dxyz, p.object_shift(name))), drpy)
               for name, (dxyz, drpy) in instance.object_offsets.items()}
    world_cfg = dataclasses.replace(cfg, table_xyz=list(np.add(cfg.table_xyz, [0.0, 0.0, p.height])))
    return dataclasses.replace(instance, object_offsets=offsets), world_cfg


def plan_object_poses(instance: Instance, cfg: G1StationConfig, X_WH: dict) -> dict[str, RigidTransform]:
    """The objects' poses in world as the plan assumes them: the unperturbed instance,
    resolved as models/g1/scene.py: add_scene places them."""
    X_WT = RigidTransform(cfg.table_xyz)
    out = {}
    for o in instance.scenario.objects:
        dxyz, drpy = instance.object_offsets[o.name]
        X_FO = RigidTransform(RollPitchYaw(np.add(o.rpy, drpy)), np.add(o.xyz, dxyz))
        out[o.name] = resolve_frame_pose(o.relative_to, table=X_WT, objects={}, hands=X_WH).multiply(X_FO)
    return out


def add_obstacle(plant, instance: Instance) -> RigidBody | None:
    """Welds the perturbation's foam obstacle (models/objects/foam_obstacle[_tall].sdf) to the
    world on the (perturbed) table top; returns its body, or None without one."""
    p = instance.perturbation
    xyz = p.obstacle_world_xyz() if p is not None else None
    if xyz is None:
        return None
    mi = Parser(plant).AddModels(str(OBJECTS / p.obstacle_model))[0]
    plant.RenameModelInstance(mi, OBSTACLE_NAME)
    body = plant.GetBodyByName(OBSTACLE_NAME, mi)
    plant.WeldFrames(plant.world_frame(), body.body_frame(),
                     RigidTransform(RollPitchYaw(0.0, 0.0, p.obstacle_yaw), xyz))
    return body


def actuator_order(plant: MultibodyPlant, g1: ModelInstanceIndex) -> list[int]:
    """actuator_order[k] is the G1 position index (its own ordering) driven by actuator k."""
    return [instance_position_index(plant, g1, plant.get_joint_actuator(a).joint())
            for a in plant.GetJointActuatorIndices(g1)]


ARM_CONTROL_MODES = ("position", "torque")


def build_g1_station(instance: Instance, *, cfg: G1StationConfig, meshcat=None,
                     camera: bool = True, arm_control: str = "position") -> G1Station:
    """The station Diagram for one randomized scenario instance (see the module docstring).
    `arm_control` "torque" gives the arms' joints a pure effort input (``arm_torque``)."""
    if arm_control not in ARM_CONTROL_MODES:
        raise UserError(f"arm control must be one of {', '.join(ARM_CONTROL_MODES)}, got {arm_control!r}")
    torque_joints = frozenset(n for side in ARMS for n in arm_joint_names(side)) if arm_control == "torque" \
        else frozenset()
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(cfg.plant, builder)
    g1 = add_g1(plant, cfg, actuators=True, effort_joints=torque_joints)
    control = make_control_plant(cfg, instance.initial_posture)
    X_WH = {f"{side}_hand": control.hand_pose(side) for side in ARMS}
    world_instance, world_cfg = world_of(instance, cfg)
    _, objects, X_WO = add_scene(plant, world_instance, world_cfg, X_WH)
    obstacle = add_obstacle(plant, instance)
    plant.Finalize()
    plant.SetDefaultPositions(g1, control.q0)
    robot_bodies = [plant.get_body(i) for i in plant.GetBodyIndices(g1)]
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(plant.CollectRegisteredGeometries(robot_bodies)))
    check_same_ordering(plant, g1, control)

    # The robot's low-level driver: the plant's PD actuators track `desired_state`, with
    # the robot model's gravity torques as feed-forward.
    actuated = [plant.get_joint_actuator(a).joint().name() for a in plant.GetJointActuatorIndices(g1)]
    gravity = builder.AddNamedSystem("gravity_compensation", GravityCompensation(
        control_plant=control.plant, actuator_order=actuator_order(plant, g1),
        period=cfg.control.diff_ik_period, exclude=[n in torque_joints for n in actuated]))
    builder.Connect(plant.get_state_output_port(g1), gravity.GetInputPort("robot_state"))
    if arm_control == "torque":
        builder.ExportInput(add_arm_torque_input(builder, gravity.GetOutputPort("actuation"),
                                                 plant.get_actuation_input_port(g1), actuated), "arm_torque")
    else:
        builder.Connect(gravity.GetOutputPort("actuation"), plant.get_actuation_input_port(g1))

    builder.ExportInput(plant.get_desired_state_input_port(g1), "desired_state")
    builder.ExportOutput(plant.get_state_output_port(g1), "robot_state")
    builder.ExportOutput(plant.get_net_actuation_output_port(g1), "net_actuation")
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")

    if camera:
        world, render_g1 = add_render_world(builder, plant, cfg, instance, X_WH)
        add_head_cameras(builder, world, render_g1, cfg, instance)

    if meshcat is not None:
        meshcat.SetCameraPose(np.array(MESHCAT_CAMERA), np.array(MESHCAT_TARGET))
        MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, MeshcatVisualizerParams(
            publish_period=MESHCAT_PUBLISH_PERIOD, role=Role.kIllustration))
        ContactVisualizer.AddToBuilder(builder, plant, meshcat, ContactVisualizerParams(
            publish_period=MESHCAT_PUBLISH_PERIOD, newtons_per_meter=40.0, radius=0.002))

    diagram = builder.Build()
    diagram.set_name("g1_station")
    return G1Station(diagram=diagram, plant=plant, g1=g1, control=control, objects=objects,
                     X_WO=X_WO, X_WH=X_WH, X_WO_plan=plan_object_poses(instance, cfg, X_WH),
                     X_WT_plan=RigidTransform(cfg.table_xyz), obstacle=obstacle, arm_control=arm_control)


def add_arm_torque_input(builder, gravity_port, actuation_port, actuated: list[str]):
    """Torque mode: arm torques ([left arm, right arm] joints, each in arm_joint_names
    order) scattered into actuator order (a MatrixGain) and added to the gravity
    feed-forward of the other joints (an Adder) at the plant's actuation input. Returns
    the arm torques' input port (the station exports it as ``arm_torque``)."""
    names = [n for side in ARMS for n in arm_joint_names(side)]
    scatter = np.zeros((len(actuated), len(names)))
    for j, name in enumerate(names):
        scatter[actuated.index(name), j] = 1.0
    gain = builder.AddNamedSystem("arm_torque_to_actuators", MatrixGain(scatter))
    total = builder.AddNamedSystem("actuation_sum", Adder(2, len(actuated)))
    builder.Connect(gain.get_output_port(), total.get_input_port(0))
    builder.Connect(gravity_port, total.get_input_port(1))
    builder.Connect(total.get_output_port(), actuation_port)
    return gain.get_input_port()


def add_render_world(builder, plant, cfg: G1StationConfig, instance: Instance,
                     X_WH: dict) -> tuple[RenderWorld, ModelInstanceIndex]:
    """The cameras' render-only world (models/render_world.py), posed from the simulation
    plant's state: the same models (add_g1, add_scene, add_obstacle: same order, so the same
    state layout and body indices) in a plant that is never simulated, so contact queries
    in the simulation SceneGraph update no render poses (~1 ms per physics step with the
    G1's meshes) and the render chain is evaluated only when a camera renders. Returns the
    world and the G1 in its plant."""
    world_instance, world_cfg = world_of(instance, cfg)

    def add_models(render_plant, _scene_graph):
        g1 = add_g1(render_plant, cfg, actuators=False)
        add_scene(render_plant, world_instance, world_cfg, X_WH)
        add_obstacle(render_plant, instance)
        return g1

    world, g1 = render_world.add_render_world(builder, add_models)
    render_world.connect_to_plant(builder, world, plant)
    return world, g1


def add_head_cameras(builder, world: RenderWorld, g1: ModelInstanceIndex, cfg: G1StationConfig,
                     instance: Instance) -> None:
    """The head camera (models/g1/g1_station.yaml: camera, Drake's CameraConfig) twice: the
    streaming RgbdSensorDiscrete and an on-demand RgbdSensor, both in the render world.

    The intrinsics, clipping, depth range and renderer name are the CameraConfig's own
    (CameraConfig.MakeCameras); the rate is its fps. Drake's ApplyCameraConfig is not used:
    it finds the plant and SceneGraph among the builder's systems (the cameras look at the
    render-only SceneGraph, whose plant is not a system), makes the renderer from the
    config alone (here each instance has its own key light), takes the mounting pose from
    the config (here each instance jitters the viewpoint), adds an undelayed RgbdSensor
    that renders whenever evaluated or an RgbdSensorAsync (the streaming camera here is a
    sampled RgbdSensorDiscrete) and publishes the images on LCM."""
    c = cfg.camera
    if not world.scene_graph.HasRenderer(c.renderer_name):
        world.scene_graph.AddRenderer(c.renderer_name, MakeRenderEngineVtk(RenderEngineVtkParams(
            lights=make_lights(instance.light_intensity, instance.light_direction),
            default_clear_color=clear_color(c))))
    color, depth = c.MakeCameras()
    if not c.X_PB.base_frame:
        raise UserError("models/g1/g1_station.yaml: camera.X_PB.base_frame: name the camera's mounting body")
    frame = world.plant.GetFrameByName(c.X_PB.base_frame, g1)
    if not frame.is_body_frame():
        raise UserError(f"models/g1/g1_station.yaml: camera.X_PB.base_frame: {c.X_PB.base_frame} is not a body")
    X_PB = camera_pose_in_body(instance)
    X_PB_config = c.X_PB.GetDeterministicValue()
    if not X_PB_config.IsExactlyIdentity():
        X_PB = X_PB_config.multiply(X_PB)
    parent_id = world.plant.GetBodyFrameIdOrThrow(frame.body().index())

    def make_sensor():
        return RgbdSensor(parent_id=parent_id, X_PB=X_PB, color_camera=color, depth_camera=depth)

    streaming = builder.AddNamedSystem(c.name, RgbdSensorDiscrete(
        sensor=make_sensor(), period=1.0 / c.fps, render_label_image=c.label))
    builder.Connect(world.scene_graph.get_query_output_port(), streaming.query_object_input_port())
    builder.ExportOutput(streaming.color_image_output_port(), "head_camera_rgb")
    builder.ExportOutput(streaming.depth_image_32F_output_port(), "head_camera_depth")
    on_demand = builder.AddNamedSystem(f"{c.name}_on_demand", make_sensor())
    builder.Connect(world.scene_graph.get_query_output_port(), on_demand.query_object_input_port())
    builder.ExportOutput(on_demand.color_image_output_port(), "perception_image")
    builder.ExportOutput(on_demand.label_image_output_port(), "perception_label_image")
