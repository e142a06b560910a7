"""Builds the G1 tabletop station Diagram for one randomized scenario instance.

    plant state ─► render_poses ─► render_scene_graph ─► RgbdSensorDiscrete (head, d435_link)
                                                    ─► RgbdSensor (on demand) ─► VlmClassifier
    control_parameters (ConstantValueSource: pinned gains; RagSelector with retrieval)
    plant (joint state, net actuation) ─► ExternalForceEstimator_{side} ─► F_ext
    HandMotionSource ─► X_WD ─► CartesianImpedance_{side} (K, D from control_parameters, 50 Hz)
                     ─► X_WC ─► DifferentialInverseKinematicsController (both hands)
                     ─► JointTargets (+ gripper command, + gripper angle) ─► plant PD actuators
    GravityCompensation (robot model only) ─► plant actuation (feed-forward)
    plant ─► Telemetry ─► VectorLogSink (timeseries.csv)

The model is models/g1/generated/g1_station.urdf (made by models/g1/build_g1.py from
example-robot-data's G1); objects are models/objects/*.sdf; settings are
models/g1/g1_station.yaml.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import Value
from pydrake.geometry import (
    ClippingRange,
    CollisionFilterDeclaration,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    MakeRenderEngineVtk,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    RenderCameraCore,
    RenderEngineVtkParams,
    Role,
    SceneGraph,
)
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsController,
    DifferentialInverseKinematicsSystem,
)
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.meshcat import ContactVisualizer, ContactVisualizerParams
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.planning import (
    DofMask,
    JointLimits,
)
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    BusCreator,
    ConstantValueSource,
    ConstantVectorSource,
    LogVectorOutput,
)
from pydrake.systems.rendering import MultibodyPositionToGeometryPose
from pydrake.systems.sensors import RgbdSensor, RgbdSensorDiscrete

from common.errors import UserError
from common.types import ARMS, ArmParameters, ControlParameters, TaskInference
from models.g1.config import load_station_config
from models.g1.robot import (
    ControlPlant,
    add_g1,
    arm_joint_names,
    check_same_ordering,
    finger_joint_names,
    instance_position_index,
    make_control_plant,
)
from models.g1.scene import (
    CLEAR_COLOR,
    add_scene,
    camera_info,
    camera_pose_in_body,
    make_lights,
    resolve_frame_pose,
)
from scenarios.g1.schema import Instance
from systems.g1.finger_angles import FingerAngles
from systems.g1.force_estimator import ExternalForceEstimator
from systems.g1.gravity_compensation import GravityCompensation
from systems.g1.hand_motion import ArmPlan, HandMotionSource
from systems.g1.impedance import CartesianImpedance
from systems.g1.joint_targets import JointTargets
from systems.g1.parameter_pins import ParameterPins
from systems.g1.telemetry import Telemetry

log = logging.getLogger(__name__)




def make_diff_ik(control: ControlPlant, cfg: dict):
    """Differential IK for both hands at once (Drake's multi-frame controller)."""
    plant = control.plant
    c = cfg["control"]
    active = np.zeros(plant.num_positions(), dtype=bool)
    for side in ARMS:
        for name in arm_joint_names(side):
            active[plant.GetJointByName(name).position_start()] = True
    active_dof = DofMask(active.tolist())
    frames = [plant.GetFrameByName(f"{side}_hand", control.g1).scoped_name().to_string() for side in ARMS]
    masks = {f: np.ones(6) for f in frames}
    Dik = DifferentialInverseKinematicsSystem
    recipe = Dik.Recipe()
    recipe.AddIngredient(Dik.LeastSquaresCost(Dik.LeastSquaresCost.Config(
        cartesian_qp_weight=1.0, cartesian_axis_masks=masks)))
    recipe.AddIngredient(Dik.JointCenteringCost(Dik.JointCenteringCost.Config(
        posture_gain=c["posture_gain"], cartesian_axis_masks=masks)))
    recipe.AddIngredient(Dik.JointVelocityLimitConstraint(
        Dik.JointVelocityLimitConstraint.Config(), JointLimits(plant, active_dof)))
    limit = SpatialVelocity(w=np.full(3, c["max_hand_rate"]), v=np.full(3, c["max_hand_speed"]))
    system = Dik(recipe=recipe, task_frame=plant.world_frame().scoped_name().to_string(),
                 collision_checker=control.checker, active_dof=active_dof,
                 time_step=c["diff_ik_period"], K_VX=1.0, Vd_TG_limit=limit)
    controller = DifferentialInverseKinematicsController(
        differential_inverse_kinematics=system, planar_rotation_dof_indices=[])
    controller.set_name("diff_ik")
    active_indices = np.flatnonzero(active)
    return controller, frames, active_indices



def default_control_parameters(cfg: dict) -> ControlParameters:
    c = cfg["control"]
    arm = ArmParameters(K=tuple(c["default_K"]), D=tuple(c["default_D"]), gripper_angle=c["default_gripper_angle"])
    return ControlParameters(left=arm, right=arm, note="station defaults (models/g1/g1_station.yaml)")



@dataclass
class G1Station:
    diagram: object
    plant: object
    scene_graph: object
    g1: object
    control: ControlPlant
    instance: Instance
    logger: object
    telemetry: Telemetry
    camera: object  # RgbdSensorDiscrete
    hand_motion: HandMotionSource
    object_bodies: dict
    X_WO: dict  # object name -> initial pose in world
    initial_hand_poses: dict
    free_objects: list
    params_port: object  # the output port carrying ControlParameters
    perception: dict     # "vlm", "rag_selector" systems when present
    meshcat_visualizer: object = None
    render_world: RenderWorld | None = None  # what the cameras see (None without camera)
    extra: dict = field(default_factory=dict)

    def initialize_context(self, root_context) -> None:
        """Puts the plant at the instance's initial posture and object poses, and seeds
        differential IK's integrator with the same posture."""
        plant_context = self.plant.GetMyMutableContextFromRoot(root_context)
        self.plant.SetPositions(plant_context, self.g1, self.control.q0)
        for name in self.free_objects:
            self.plant.SetFreeBodyPose(plant_context, self.object_bodies[name], self.X_WO[name])
        ik = self.diagram.GetSubsystemByName("diff_ik")
        ik.set_initial_position(ik.GetMyMutableContextFromRoot(root_context), self.control.q0)



@dataclass(frozen=True, kw_only=True)
class ParameterSource:
    """Where the task, the gains and the gripper angle come from.

    * ``vlm`` ("embedded" or "hf:DIR"): the head camera image → VlmClassifier → RagSelector
      (the paper's pipeline);
    * ``label``: a pinned task label (``--label``) → RagSelector;
    * neither: ``pinned`` parameters, constant (``--gains``/``--gripper-angle`` on the
      station defaults).
    ``pins`` (a function ControlParameters → ControlParameters) overrides fields of what
    retrieval selected, e.g. fixed gains for a baseline with the retrieved gripper angle.
    """

    vlm: str | None = None
    label: str | None = None
    pinned: ControlParameters | None = None
    pins: object = None
    trust_remote_code: bool = False



def add_parameter_source(builder, source: ParameterSource, cfg: dict, sensor):
    """Adds the systems that produce ControlParameters; returns (output port, systems)."""
    systems = {}
    if source.vlm is None and source.label is None:
        params = builder.AddNamedSystem("control_parameters", ConstantValueSource(
            Value(source.pinned or default_control_parameters(cfg))))
        return params.get_output_port(), systems
    from rag.retrieval import default_retriever
    from systems.g1.rag_selector import RagSelector
    if source.vlm is not None:
        from systems.g1.vlm_classifier import make_vlm_classifier
        if sensor is None:
            raise UserError("--vlm needs the head camera")
        vlm = builder.AddSystem(make_vlm_classifier(source.vlm, trust_remote_code=source.trust_remote_code))
        builder.Connect(sensor.color_image_output_port(), vlm.get_color_image_input_port())
        task_port = vlm.get_task_inference_output_port()
        systems["vlm"] = vlm
    else:
        pinned = builder.AddNamedSystem("pinned_label", ConstantValueSource(Value(TaskInference(
            label=source.label, confidence=1.0, source="pinned"))))
        task_port = pinned.get_output_port()
    # Labels the perception model is not confident about give retrieval's safe fallback.
    selector = builder.AddSystem(RagSelector(retriever=default_retriever(),
                                             min_label_confidence=cfg["perception"]["min_label_confidence"]))
    builder.Connect(task_port, selector.get_task_inference_input_port())
    systems["rag_selector"] = selector
    out = selector.get_control_parameters_output_port()
    if source.pins is not None:
        pins = builder.AddNamedSystem("parameter_pins", ParameterPins(
            pins=source.pins, model_value=default_control_parameters(cfg)))
        builder.Connect(out, pins.get_input_port())
        out = pins.get_output_port()
    return out, systems



def build_g1_station(instance: Instance, *, meshcat=None, control_parameters: ControlParameters | None = None,
                     source: ParameterSource | None = None, camera: bool = True,
                     cfg: dict | None = None) -> G1Station:
    """`control_parameters` is shorthand for ParameterSource(pinned=control_parameters)."""
    cfg = cfg or load_station_config()
    if source is None:
        source = ParameterSource(pinned=control_parameters)
    scenario = instance.scenario
    builder = DiagramBuilder()
    pc = cfg["plant"]
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(
        time_step=pc["time_step"], contact_model=pc["contact_model"],
        discrete_contact_approximation=pc["discrete_contact_approximation"]), builder)
    g1 = add_g1(plant, cfg, actuators=True)

    control = make_control_plant(cfg, instance.initial_posture)
    hands0 = {f"{side}_hand": control.hand_pose(side) for side in ARMS}

    X_WT, object_bodies, X_WO = add_scene(plant, instance, cfg, hands0)

    plant.Finalize()
    plant.SetDefaultPositions(g1, control.q0)
    robot_bodies = [plant.get_body(i) for i in plant.GetBodyIndices(g1)]
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(plant.CollectRegisteredGeometries(robot_bodies)))

    # Motion: waypoints resolved against the sampled object poses.
    plans = {}
    for side in ARMS:
        arm = scenario.arm(side)
        times, poses = [0.0], [hands0[f"{side}_hand"]]
        for w in arm.waypoints:
            X_WF = resolve_frame_pose(w.relative_to, table=X_WT, objects=X_WO, hands=hands0)
            R = RotationMatrix(RollPitchYaw(w.rpy))
            if w.turn_with_frame:
                full = X_WO.get(w.relative_to, X_WF)
                Rz = RotationMatrix.MakeZRotation(RollPitchYaw(full.rotation()).yaw_angle())
                X_WF = RigidTransform(Rz, X_WF.translation())
                R = Rz.multiply(R)
            X = RigidTransform(R, X_WF.multiply(np.asarray(w.xyz, dtype=float)))
            if w.t <= 0.0:
                times, poses = [0.0], [X]
            else:
                times.append(w.t)
                poses.append(X)
        plans[side] = ArmPlan(times=tuple(times), poses=tuple(poses),
                              close_at=tuple(arm.close_at), open_at=tuple(arm.open_at))
    hand_motion = builder.AddNamedSystem("hand_motion", HandMotionSource(
        plans=plans, gripper_ramp=cfg["control"]["gripper_ramp"]))

    sensor, perception_sensor, render_world = None, None, None
    if camera or source.vlm:
        render_world = add_render_world(builder, plant, cfg, instance, hands0)
        sensor, make_sensor = add_head_camera(builder, render_world, cfg, instance)
        if source.vlm:
            perception_sensor = add_perception_camera(builder, render_world, make_sensor)
    params_port, perception = add_parameter_source(builder, source, cfg, perception_sensor)

    # Compliance: per arm, an external-force estimate from the joint controllers' torques
    # drives the virtual mass-spring-damper between desired and compliant hand pose.
    compliant, impedance, estimators = {}, {}, {}
    ic = cfg["impedance"]
    for side in ARMS:
        hand = control.plant.GetFrameByName(f"{side}_hand", control.g1)
        velocity_indices = [control.plant.GetJointByName(n).velocity_start() for n in arm_joint_names(side)]
        est = builder.AddSystem(ExternalForceEstimator(
            plant=control.plant, hand_frame=hand, velocity_indices=velocity_indices,
            observer_gain=ic["observer_gain"], name=f"force_estimator_{side}"))
        builder.Connect(plant.get_state_output_port(g1), est.get_state_input_port())
        builder.Connect(plant.get_net_actuation_output_port(g1), est.get_actuation_input_port())
        imp = builder.AddSystem(CartesianImpedance(
            arm=side, virtual_mass=ic["virtual_mass"], period=ic["period"], k_scale=ic["k_si_per_unit"],
            d_scale=ic["d_si_per_unit"], X_WC_initial=hands0[f"{side}_hand"], name=f"impedance_{side}"))
        builder.Connect(params_port, imp.get_control_parameters_input_port())
        builder.Connect(hand_motion.get_pose_output_port(side), imp.get_X_WD_input_port())
        builder.Connect(est.get_F_ext_output_port(), imp.get_F_ext_input_port())
        compliant[side] = imp.get_X_WC_output_port()
        impedance[side], estimators[side] = imp, est

    ik, frames, active_indices = make_diff_ik(control, cfg)
    builder.AddSystem(ik)
    bus = builder.AddNamedSystem("hand_pose_bus", BusCreator())
    for side, frame in zip(ARMS, frames):
        port = bus.DeclareAbstractInputPort(frame, Value(RigidTransform()))
        builder.Connect(compliant[side], port)
    builder.Connect(bus.get_output_port(), ik.GetInputPort("desired_poses"))
    builder.Connect(plant.get_state_output_port(g1), ik.GetInputPort("estimated_state"))
    nominal = builder.AddNamedSystem("nominal_posture", ConstantVectorSource(control.q0))
    builder.Connect(nominal.get_output_port(), ik.GetInputPort("nominal_posture"))

    finger_idx = {side: [control.plant.GetJointByName(n).position_start() for n in finger_joint_names(side)]
                  for side in ARMS}
    check_same_ordering(plant, g1, control)
    actuator_order = [instance_position_index(plant, g1, plant.get_joint_actuator(a).joint())
                      for a in plant.GetJointActuatorIndices(g1)]
    targets = builder.AddNamedSystem("joint_targets", JointTargets(
        hold_positions=control.q0, active_indices=active_indices, finger_indices=finger_idx,
        actuator_order=actuator_order, open_angle=cfg["gripper"]["finger_lower"],
        period=cfg["control"]["diff_ik_period"],
        position_limits=(control.plant.GetPositionLowerLimits(), control.plant.GetPositionUpperLimits())))
    builder.Connect(ik.GetOutputPort("commanded_position"), targets.GetInputPort("arm_position"))
    builder.Connect(ik.GetOutputPort("commanded_velocity"), targets.GetInputPort("arm_velocity"))
    builder.Connect(hand_motion.get_gripper_output_port(), targets.GetInputPort("gripper_command"))
    builder.Connect(params_port, targets.GetInputPort("control_parameters"))
    builder.Connect(targets.GetOutputPort("desired_state"), plant.get_desired_state_input_port(g1))
    gravity = builder.AddNamedSystem("gravity_compensation", GravityCompensation(
        control_plant=control.plant, actuator_order=actuator_order, period=cfg["control"]["diff_ik_period"]))
    builder.Connect(plant.get_state_output_port(g1), gravity.GetInputPort("robot_state"))
    builder.Connect(gravity.GetOutputPort("actuation"), plant.get_actuation_input_port(g1))


    # Telemetry: measured finger angle = finger a of each hand.
    finger_q = builder.AddNamedSystem("finger_angles", FingerAngles(plant=plant, g1=g1))
    builder.Connect(plant.get_state_output_port(g1), finger_q.get_input_port())
    hand_bodies = {side: [plant.GetBodyByName(n, g1) for n in (
        f"{side}_gripper_palm", f"{side}_finger_a", f"{side}_finger_b")] for side in ARMS}
    hand_frames = {}
    for side in ARMS:
        frame = plant.GetFrameByName(f"{side}_hand", g1)
        hand_frames[side] = (frame.body(), frame.GetFixedPoseInBodyFrame())
    telemetry = builder.AddNamedSystem("telemetry", Telemetry(
        plant=plant, hand_bodies=hand_bodies, hand_frames=hand_frames, objects=object_bodies))
    builder.Connect(plant.get_body_poses_output_port(), telemetry.GetInputPort("body_poses"))
    builder.Connect(plant.get_contact_results_output_port(), telemetry.GetInputPort("contact_results"))
    for side in ARMS:
        builder.Connect(hand_motion.get_pose_output_port(side), telemetry.GetInputPort(f"X_WD_{side}"))
        builder.Connect(compliant[side], telemetry.GetInputPort(f"X_WC_{side}"))
        builder.Connect(impedance[side].get_virtual_force_output_port(), telemetry.GetInputPort(f"F_virtual_{side}"))
        builder.Connect(estimators[side].get_F_ext_output_port(), telemetry.GetInputPort(f"F_est_{side}"))
    builder.Connect(finger_q.get_output_port(), telemetry.GetInputPort("gripper_state"))
    logger = LogVectorOutput(telemetry.get_output_port(), builder, publish_period=cfg["control"]["diff_ik_period"] * 2)
    logger.set_name("telemetry_log")

    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, MeshcatVisualizerParams(
            publish_period=1 / 30, role=Role.kIllustration))
        ContactVisualizer.AddToBuilder(builder, plant, meshcat, ContactVisualizerParams(
            publish_period=1 / 30, newtons_per_meter=40.0, radius=0.002))

    diagram = builder.Build()
    diagram.set_name("g1_tabletop")
    return G1Station(diagram=diagram, plant=plant, scene_graph=scene_graph, g1=g1, control=control,
                     instance=instance, logger=logger, telemetry=telemetry, camera=sensor,
                     hand_motion=hand_motion, object_bodies=object_bodies, X_WO=X_WO,
                     initial_hand_poses=hands0,
                     free_objects=[o.name for o in scenario.objects if not o.fixed],
                     params_port=params_port, perception=perception, meshcat_visualizer=visualizer,
                     render_world=render_world)



@dataclass
class RenderWorld:
    """The render-only copy of the station the cameras look at (see add_render_world)."""

    plant: object        # MultibodyPlant, not part of the diagram (never simulated)
    scene_graph: object  # SceneGraph "render_scene_graph", holds the VTK renderer
    g1: object



def add_render_world(builder, plant, cfg: dict, instance: Instance, hands0: dict) -> RenderWorld:
    """A second SceneGraph, for the cameras only, posed from the simulation plant's state.

    SceneGraph updates the poses in every render engine it holds whenever any geometry
    query is made, so a renderer in the simulation's SceneGraph costs a VTK pose update of
    every visual at every contact query (~1 ms per physics step with the G1's meshes), even
    though the camera renders at 1 Hz. Here the same models (add_g1, add_scene: same
    order, so the same state layout) are registered in a render-only plant whose geometry
    poses come from `MultibodyPositionToGeometryPose` on the simulation plant's state; that
    chain is evaluated only when a camera renders."""
    render_plant = MultibodyPlant(0.0)
    render_sg = builder.AddNamedSystem("render_scene_graph", SceneGraph())
    render_plant.RegisterAsSourceForSceneGraph(render_sg)
    g1 = add_g1(render_plant, cfg, actuators=False)
    add_scene(render_plant, instance, cfg, hands0)
    render_plant.Finalize()
    if render_plant.GetPositionNames() != plant.GetPositionNames():
        raise RuntimeError("the render plant's positions differ from the simulation plant's")
    to_pose = builder.AddNamedSystem("render_poses", MultibodyPositionToGeometryPose(
        render_plant, input_multibody_state=True))
    builder.Connect(plant.get_state_output_port(), to_pose.get_input_port())
    builder.Connect(to_pose.get_output_port(), render_sg.get_source_pose_port(render_plant.get_source_id()))
    return RenderWorld(plant=render_plant, scene_graph=render_sg, g1=g1)



def add_head_camera(builder, world: RenderWorld, cfg: dict, instance: Instance):
    c = cfg["camera"]
    renderer = "vtk"
    if not world.scene_graph.HasRenderer(renderer):
        world.scene_graph.AddRenderer(renderer, MakeRenderEngineVtk(RenderEngineVtkParams(
            lights=make_lights(instance.light_intensity, instance.light_direction),
            default_clear_color=CLEAR_COLOR)))
    info = camera_info(cfg)
    core = RenderCameraCore(renderer, info, ClippingRange(c["near"], c["far"]), RigidTransform())
    body = world.plant.GetBodyByName("d435_link", world.g1)

    def make_sensor():
        return RgbdSensor(parent_id=world.plant.GetBodyFrameIdOrThrow(body.index()),
                          X_PB=camera_pose_in_body(instance),
                          color_camera=ColorRenderCamera(core, False),
                          depth_camera=DepthRenderCamera(core, DepthRange(c["depth_min"], c["depth_max"])))

    discrete = builder.AddNamedSystem("head_camera", RgbdSensorDiscrete(
        sensor=make_sensor(), period=1.0 / c["rate_hz"], render_label_image=False))
    builder.Connect(world.scene_graph.get_query_output_port(), discrete.query_object_input_port())
    return discrete, make_sensor



def add_perception_camera(builder, world: RenderWorld, make_sensor):
    """The same head camera, rendering only when evaluated: perception classifies in its
    initialization event, before the streaming camera's first sample exists (the discrete
    sensor's output is a blank image until then)."""
    sensor = builder.AddNamedSystem("head_camera_on_demand", make_sensor())
    builder.Connect(world.scene_graph.get_query_output_port(), sensor.query_object_input_port())
    return sensor
