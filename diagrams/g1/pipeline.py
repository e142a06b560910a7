"""The G1 tabletop's top-level Diagram "g1_tabletop": the station (diagrams/g1/station.py)
and everything that decides around it.

    station.perception_image ─► VlmClassifier ─► task_inference ─► RagSelector (─► ParameterPins)
                                (or a pinned label ─► RagSelector, or constant parameters)
                              ─► control_parameters (K, D per arm, gripper angle)
    station.robot_state, net_actuation ─► ExternalForceEstimator_{side} ─► F_ext
    HandMotionSource ─► X_WD ─► ContactReflex (holds an arm on unplanned contact; + gripper)
                     ─► CartesianImpedance_{side} (K, D from control_parameters, 50 Hz)
                     ─► X_WC ─► DifferentialInverseKinematicsController (both hands)
                     ─► JointTargets (+ gripper command, + gripper angle) ─► station.desired_state
    station (body poses, contact results, robot state) ─► Telemetry ─► VectorLogSink
    station.contact_results ─► ContactPeaks (plant step) ─► Telemetry (peak columns)

That is the position path (`control="position"`, the paper's). With `control="torque"` the
arms run on TorqueImpedance_{side} instead of CartesianImpedance, differential IK and the
arm joints' PD (diagrams/g1/torque_control.py); the rest is the same.

.. pydrake_system::

    name: g1_tabletop
    output_ports:
    - control_parameters
    - task_inference
    - telemetry
    - robot_state
    - body_poses
    - contact_results
    - query_object
    - head_camera_rgb
    - perception_image
    - perception_label_image

``task_inference`` exists when retrieval runs (a VLM or a pinned label); the camera ports
when the station has its camera. Results leave through these ports and the telemetry
logger (``G1Pipeline.logger``, LogVectorOutput's VectorLogSink).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsController,
    DifferentialInverseKinematicsSystem,
)
from pydrake.multibody.math import SpatialVelocity
from pydrake.planning import DofMask, JointLimits
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import (
    BusCreator,
    ConstantValueSource,
    ConstantVectorSource,
    LogVectorOutput,
    VectorLogSink,
)

from common.envelope import GRIPPER_CLOSED, GRIPPER_OPEN
from common.types import ARMS, ArmParameters, ControlParameters, TaskInference
from diagrams.g1.station import G1Station, actuator_order, build_g1_station
from diagrams.g1.torque_control import add_torque_arms
from models.g1.config import G1StationConfig, load_station_config
from models.g1.robot import ControlPlant, arm_joint_names, finger_joint_names
from models.g1.scene import resolve_frame_pose
from scenarios.g1.perturbation import OBSTACLE_NAME
from scenarios.g1.schema import Instance
from systems.g1.contact_peaks import ContactPeaks
from systems.g1.contact_reflex import ContactReflex, planned_contact_start
from systems.g1.finger_angles import FingerAngles
from systems.g1.force_estimator import ExternalForceEstimator
from systems.g1.hand_motion import ArmPlan, HandMotionSource
from systems.g1.impedance import CartesianImpedance
from systems.g1.joint_targets import JointTargets
from systems.g1.parameter_pins import ParameterPins
from systems.g1.telemetry import Telemetry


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

    # VLM backend spec ("embedded", "hf:DIR"), or None.
    vlm: str | None = None
    # A pinned task label (skips perception), or None.
    label: str | None = None
    # Constant parameters when neither vlm nor label is given (None: the station defaults).
    pinned: ControlParameters | None = None
    # Overrides applied to what retrieval selected, or None.
    pins: Callable[[ControlParameters], ControlParameters] | None = None
    # Allow a local model's own code (Molmo).
    trust_remote_code: bool = False


def default_control_parameters(cfg: G1StationConfig) -> ControlParameters:
    c = cfg.control
    arm = ArmParameters(K=tuple(c.default_K), D=tuple(c.default_D), gripper_angle=c.default_gripper_angle)
    return ControlParameters(left=arm, right=arm, note="station defaults (models/g1/g1_station.yaml)")


@dataclass(frozen=True, kw_only=True)
class G1Pipeline:
    """What build_g1_pipeline made."""

    # The top-level Diagram "g1_tabletop" (ports: see the module docstring).
    diagram: Diagram
    # The station inside `diagram` (its models: plant, objects, initial poses).
    station: G1Station
    # The telemetry logger in `diagram` (FindLog on the root context).
    logger: VectorLogSink
    # Names of the telemetry vector's entries (timeseries.csv columns after "time").
    telemetry_columns: tuple[str, ...]
    # How the arms are controlled: "position" or "torque".
    control: str = "position"


def motion_plans(instance: Instance, *, X_WT: RigidTransform, X_WO: dict, X_WH: dict) -> dict[str, ArmPlan]:
    """Per arm, the scenario's waypoints resolved against the sampled object poses."""
    plans = {}
    for side in ARMS:
        arm = instance.scenario.arm(side)
        times, poses = [0.0], [X_WH[f"{side}_hand"]]
        for w in arm.waypoints:
            X_WF = resolve_frame_pose(w.relative_to, table=X_WT, objects=X_WO, hands=X_WH)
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
    return plans


def initial_finger_angles(instance: Instance) -> dict[str, float]:
    """Arm -> the angle its fingers start at (finger a of the instance's initial posture),
    inside the gripper envelope; arms whose posture does not set it are left out (open)."""
    out = {}
    for side in ARMS:
        joint = finger_joint_names(side)[0]
        if joint in instance.initial_posture:
            out[side] = float(np.clip(instance.initial_posture[joint], GRIPPER_OPEN, GRIPPER_CLOSED))
    return out


def make_diff_ik(control: ControlPlant, cfg: G1StationConfig):
    """Differential IK for both hands at once (Drake's multi-frame controller). Returns
    (controller, the hand frames' scoped names, the active position indices)."""
    plant = control.plant
    c = cfg.control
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
        posture_gain=c.posture_gain, cartesian_axis_masks=masks)))
    recipe.AddIngredient(Dik.JointVelocityLimitConstraint(
        Dik.JointVelocityLimitConstraint.Config(), JointLimits(plant, active_dof)))
    limit = SpatialVelocity(w=np.full(3, c.max_hand_rate), v=np.full(3, c.max_hand_speed))
    system = Dik(recipe=recipe, task_frame=plant.world_frame().scoped_name().to_string(),
                 collision_checker=control.checker, active_dof=active_dof,
                 time_step=c.diff_ik_period, K_VX=1.0, Vd_TG_limit=limit)
    controller = DifferentialInverseKinematicsController(
        differential_inverse_kinematics=system, planar_rotation_dof_indices=[])
    controller.set_name("diff_ik")
    return controller, frames, np.flatnonzero(active)


def joint_deflection(control: ControlPlant, plant, g1) -> dict[str, tuple[list[int], list[float]]]:
    """Per arm: its joints' robot position indices (in arm_joint_names order, the force
    estimator's tau_ext order) and their PD kp from the simulated plant's actuators."""
    kp = {plant.get_joint_actuator(a).joint().name(): plant.get_joint_actuator(a).get_controller_gains().p
          for a in plant.GetJointActuatorIndices(g1)}
    return {side: ([control.plant.GetJointByName(n).position_start() for n in arm_joint_names(side)],
                   [kp[n] for n in arm_joint_names(side)]) for side in ARMS}


def add_parameter_source(builder, source: ParameterSource, cfg: G1StationConfig, image_port,
                         initial_angles: dict[str, float] | None = None):
    """Adds the systems that produce ControlParameters; returns (control_parameters port,
    task_inference port or None). `initial_angles` (arm -> the finger angle it starts at)
    is what RagSelector holds each gripper at until the first label arrives."""
    if source.vlm is None and source.label is None:
        params = builder.AddNamedSystem("control_parameters", ConstantValueSource(
            Value(source.pinned or default_control_parameters(cfg))))
        return params.get_output_port(), None
    from rag.retrieval import default_retriever
    from systems.g1.rag_selector import LABEL_CHECK_PERIOD_S, RagSelector
    check_period = LABEL_CHECK_PERIOD_S
    if source.vlm is not None:
        from systems.g1.vlm_classifier import make_vlm_classifier
        vlm = builder.AddSystem(make_vlm_classifier(source.vlm, trust_remote_code=source.trust_remote_code))
        builder.Connect(image_port, vlm.get_color_image_input_port())
        task_port = vlm.get_task_inference_output_port()
        labels = tuple(vlm.classifier.tree.labels.values())  # the tree's leaves: a closed set
        # Check for a new label as often as the classifier may produce its first one.
        check_period = vlm.retry_period
    else:
        pinned = builder.AddNamedSystem("pinned_label", ConstantValueSource(Value(TaskInference(
            label=source.label, confidence=1.0, source="pinned"))))
        task_port = pinned.get_output_port()
        labels = (source.label,)
    # Labels the perception model is not confident about give retrieval's safe fallback.
    # The labels it can produce are embedded once, when the selector is built. Until the
    # first label: the pending parameters (grippers held at their initial angles).
    retriever = default_retriever()
    selector = builder.AddSystem(RagSelector(
        retriever=retriever, labels=labels, min_label_confidence=cfg.perception.min_label_confidence,
        label_check_period=check_period, pending=retriever.pending_parameters(gripper_angles=initial_angles)))
    builder.Connect(task_port, selector.get_task_inference_input_port())
    out = selector.get_control_parameters_output_port()
    if source.pins is not None:
        pins = builder.AddNamedSystem("parameter_pins", ParameterPins(
            pins=source.pins, model_value=default_control_parameters(cfg)))
        builder.Connect(out, pins.get_input_port())
        out = pins.get_output_port()
    return out, task_port


def build_g1_pipeline(instance: Instance, *, source: ParameterSource | None = None,
                      control_parameters: ControlParameters | None = None, meshcat=None,
                      camera: bool = True, cfg: G1StationConfig | None = None,
                      control: str = "position") -> G1Pipeline:
    """The top-level Diagram for one randomized scenario instance. `control_parameters` is
    shorthand for ParameterSource(pinned=control_parameters); `cfg` replaces
    models/g1/g1_station.yaml (e.g. a benchmark's variant). A VLM source always gets the
    camera. `control` "position" (default) runs the arms through impedance → differential
    IK → joint PD, "torque" through the torque-level Cartesian impedance
    (diagrams/g1/torque_control.py). Call initialize_context on the context before
    simulating."""
    cfg = cfg or load_station_config()
    arm_control = control  # (`control` names the control plant below)
    if source is None:
        source = ParameterSource(pinned=control_parameters)
    builder = DiagramBuilder()
    st = build_g1_station(instance, cfg=cfg, meshcat=meshcat, camera=camera or source.vlm is not None,
                          arm_control=arm_control)
    station = builder.AddSystem(st.diagram)
    control, X_WH = st.control, st.X_WH

    # The plan is resolved against the unperturbed instance (the world may differ: an
    # instance's perturbation is a model error the controller does not know about).
    plans = motion_plans(instance, X_WT=st.X_WT_plan, X_WO=st.X_WO_plan, X_WH=X_WH)
    hand_motion = builder.AddNamedSystem("hand_motion", HandMotionSource(
        plans=plans, gripper_ramp=cfg.control.gripper_ramp))

    image_port = station.GetOutputPort("perception_image") if station.HasOutputPort("perception_image") else None
    params_port, task_port = add_parameter_source(builder, source, cfg, image_port,
                                                  initial_angles=initial_finger_angles(instance))

    if arm_control == "torque":
        # Torque mode (diagrams/g1/torque_control.py): the arms' joints take the torque-level
        # Cartesian impedance's torques; the desired pose is the target the telemetry reports.
        virtual, estimated = add_torque_arms(builder, station=station, st=st, cfg=cfg,
                                             params_port=params_port, hand_motion=hand_motion)
        compliant = {side: hand_motion.get_pose_output_port(side) for side in ARMS}
    else:
        # Compliance: per arm, an external-force estimate from the joint controllers' torques
        # drives the virtual mass-spring-damper between desired and compliant hand pose.
        compliant, impedance, estimators = {}, {}, {}
        ic = cfg.impedance
        # Contact reflex: before an arm's planned contact, an estimated force above its limit
        # latches a hold (systems/g1/contact_reflex.py) between the plan and the impedance law.
        reflex = builder.AddSystem(ContactReflex(
            contact_start={side: planned_contact_start(
                plans[side].times, [X.translation()[2] for X in plans[side].poses], plans[side].close_at,
                grasp_lead=ic.reflex_grasp_lead) for side in ARMS},
            k_si_per_unit=ic.k_si_per_unit, max_deviation=ic.reflex_max_deviation, min_force=ic.reflex_min_force,
            retreat=ic.reflex_retreat, period=st.plant.time_step() or cfg.control.diff_ik_period))
        builder.Connect(params_port, reflex.GetInputPort("control_parameters"))
        builder.Connect(hand_motion.get_gripper_output_port(), reflex.GetInputPort("gripper_command"))
        for side in ARMS:
            hand = control.plant.GetFrameByName(f"{side}_hand", control.g1)
            velocity_indices = [control.plant.GetJointByName(n).velocity_start() for n in arm_joint_names(side)]
            est = builder.AddSystem(ExternalForceEstimator(
                plant=control.plant, hand_frame=hand, velocity_indices=velocity_indices,
                observer_gain=ic.observer_gain, name=f"force_estimator_{side}"))
            builder.Connect(station.GetOutputPort("robot_state"), est.get_state_input_port())
            builder.Connect(station.GetOutputPort("net_actuation"), est.get_actuation_input_port())
            imp = builder.AddSystem(CartesianImpedance(
                arm=side, virtual_mass=ic.virtual_mass, period=ic.period, k_scale=ic.k_si_per_unit,
                d_scale=ic.d_si_per_unit, X_WC_initial=X_WH[f"{side}_hand"], name=f"impedance_{side}"))
            builder.Connect(params_port, imp.get_control_parameters_input_port())
            builder.Connect(hand_motion.get_pose_output_port(side), reflex.GetInputPort(f"X_WD_{side}"))
            builder.Connect(reflex.GetOutputPort(f"X_WD_{side}"), imp.get_X_WD_input_port())
            builder.Connect(imp.get_X_WC_output_port(), reflex.GetInputPort(f"X_WC_{side}"))
            builder.Connect(est.get_F_ext_output_port(), reflex.GetInputPort(f"F_ext_{side}"))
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
        builder.Connect(station.GetOutputPort("robot_state"), ik.GetInputPort("estimated_state"))
        nominal = builder.AddNamedSystem("nominal_posture", ConstantVectorSource(control.q0))
        builder.Connect(nominal.get_output_port(), ik.GetInputPort("nominal_posture"))

        finger_idx = {side: [control.plant.GetJointByName(n).position_start() for n in finger_joint_names(side)]
                      for side in ARMS}
        targets = builder.AddNamedSystem("joint_targets", JointTargets(
            hold_positions=control.q0, active_indices=active_indices, finger_indices=finger_idx,
            actuator_order=actuator_order(st.plant, st.g1), open_angle=cfg.gripper.finger_lower,
            period=cfg.control.diff_ik_period,
            position_limits=(control.plant.GetPositionLowerLimits(), control.plant.GetPositionUpperLimits()),
            deflection=joint_deflection(control, st.plant, st.g1) if ic.compensate_deflection else None,
            deflection_time_constant=ic.deflection_time_constant))
        if ic.compensate_deflection:
            for side in ARMS:
                builder.Connect(estimators[side].get_tau_hand_output_port(), targets.GetInputPort(f"tau_ext_{side}"))
        builder.Connect(ik.GetOutputPort("commanded_position"), targets.GetInputPort("arm_position"))
        builder.Connect(ik.GetOutputPort("commanded_velocity"), targets.GetInputPort("arm_velocity"))
        builder.Connect(reflex.GetOutputPort("gripper_command"), targets.GetInputPort("gripper_command"))
        builder.Connect(params_port, targets.GetInputPort("control_parameters"))
        builder.Connect(targets.GetOutputPort("desired_state"), station.GetInputPort("desired_state"))

        virtual = {side: impedance[side].get_virtual_force_output_port() for side in ARMS}
        estimated = {side: estimators[side].get_F_ext_output_port() for side in ARMS}

    # Telemetry: measured finger angle = finger a of each hand.
    plant, g1 = st.plant, st.g1
    finger_q = builder.AddNamedSystem("finger_angles", FingerAngles(plant=plant, g1=g1))
    builder.Connect(station.GetOutputPort("robot_state"), finger_q.get_input_port())
    hand_bodies = {side: [plant.GetBodyByName(n, g1) for n in (
        f"{side}_gripper_palm", f"{side}_finger_a", f"{side}_finger_b")] for side in ARMS}
    hand_frames = {}
    for side in ARMS:
        frame = plant.GetFrameByName(f"{side}_hand", g1)
        hand_frames[side] = (frame.body(), frame.GetFixedPoseInBodyFrame())
    # Tracked objects: the scene's, and the perturbation's obstacle (its contact forces).
    tracked = dict(st.objects)
    if st.obstacle is not None:
        tracked[OBSTACLE_NAME] = st.obstacle
    telemetry = builder.AddNamedSystem("telemetry", Telemetry(
        plant=plant, hand_bodies=hand_bodies, hand_frames=hand_frames, objects=tracked))
    # Contact-force maxima at the plant's step between two telemetry samples.
    telemetry_period = cfg.control.diff_ik_period * 2
    peaks = builder.AddSystem(ContactPeaks(plant=plant, hand_bodies=hand_bodies, objects=tracked,
                                           period=plant.time_step() or telemetry_period, window=telemetry_period))
    builder.Connect(station.GetOutputPort("contact_results"), peaks.GetInputPort("contact_results"))
    builder.Connect(peaks.GetOutputPort("peaks"), telemetry.GetInputPort("contact_peaks"))
    builder.Connect(station.GetOutputPort("body_poses"), telemetry.GetInputPort("body_poses"))
    builder.Connect(station.GetOutputPort("contact_results"), telemetry.GetInputPort("contact_results"))
    for side in ARMS:
        builder.Connect(hand_motion.get_pose_output_port(side), telemetry.GetInputPort(f"X_WD_{side}"))
        builder.Connect(compliant[side], telemetry.GetInputPort(f"X_WC_{side}"))
        builder.Connect(virtual[side], telemetry.GetInputPort(f"F_virtual_{side}"))
        builder.Connect(estimated[side], telemetry.GetInputPort(f"F_est_{side}"))
    builder.Connect(finger_q.get_output_port(), telemetry.GetInputPort("gripper_state"))
    logger = LogVectorOutput(telemetry.get_output_port(), builder, publish_period=telemetry_period)
    logger.set_name("telemetry_log")

    builder.ExportOutput(params_port, "control_parameters")
    if task_port is not None:
        builder.ExportOutput(task_port, "task_inference")
    builder.ExportOutput(telemetry.get_output_port(), "telemetry")
    for name in ("robot_state", "body_poses", "contact_results", "query_object",
                 "head_camera_rgb", "perception_image", "perception_label_image"):
        if station.HasOutputPort(name):
            builder.ExportOutput(station.GetOutputPort(name), name)

    diagram = builder.Build()
    diagram.set_name("g1_tabletop")
    return G1Pipeline(diagram=diagram, station=st, logger=logger, telemetry_columns=tuple(telemetry.columns()),
                      control=arm_control)


def initialize_context(pipeline: G1Pipeline, root_context) -> None:
    """Seeds differential IK's integrator with the initial posture: the one initial
    condition Drake keeps only in a context (DifferentialInverseKinematicsController has
    no default for it; a fresh context holds NaN there). Everything else (robot posture,
    object poses, controller states) is already the systems' defaults. Torque mode has no
    differential IK and nothing to seed."""
    if pipeline.control == "torque":
        return
    ik = pipeline.diagram.GetSubsystemByName("diff_ik")
    ik.set_initial_position(ik.GetMyMutableContextFromRoot(root_context), pipeline.station.control.q0)
