"""The G1 station's settings, models/g1/g1_station.yaml, as typed dataclasses (the one
reader of the file): the robot build, the PD actuators, the gripper, the plant (Drake's
MultibodyPlantConfig), the head camera (Drake's CameraConfig), control, impedance,
perception and the default posture.

Loaded with common/validation.load_typed (UTF-8, types without coercion, every field
given, then pydrake's yaml_load_typed), then checked by `check_values` (finite, positive
gains and periods, sizes, the safety envelope for the default gains). A bad file ends in one line naming the file
and the field (``models/g1/g1_station.yaml: control.diff_ik_period: ...``).

(No `from __future__ import annotations` here: yaml_load_typed needs the real types in
the annotations.)
"""
from dataclasses import dataclass, field
from pathlib import Path

from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.sensors import CameraConfig

from common.errors import UserError
from common.paths import REPO
from common.validation import boolean, integer, load_station_typed, number, string, vector

STATION_CONFIG = REPO / "models" / "g1" / "g1_station.yaml"

# Every field of the dataclasses below must be given in the file (a missing one is an
# error); the defaults only make the classes constructible, as yaml_load_typed needs.


@dataclass(kw_only=True)
class PdGains:
    """Gains of the plant's PD actuators (PdControllerGains) for joints with a name prefix."""

    # Joint name prefix; the first entry whose prefix matches a joint wins.
    prefix: str = ""
    # Proportional gain [N m/rad].
    kp: float = 0.0
    # Derivative gain [N m s/rad].
    kd: float = 0.0


@dataclass(kw_only=True)
class GripperConfig:
    """The 1-DoF two-finger gripper that replaces each rubber hand (models/g1/build_g1.py)."""

    # Palm box size [m], centred at (palm_size[0]/2, 0, 0) in the gripper frame G.
    palm_size: list[float] = field(default_factory=list)
    # Palm mass [kg].
    palm_mass: float = 0.0
    # Finger hinge position along G's x axis [m].
    hinge_x: float = 0.0
    # Finger hinge offset along G's y axis (one finger at +, one at -) [m].
    hinge_y: float = 0.0
    # Finger box: length along x, thickness, height [m].
    finger_size: list[float] = field(default_factory=list)
    # Mass of one finger [kg].
    finger_mass: float = 0.0
    # Finger joint lower limit [rad]: fully open (common/envelope.py GRIPPER_OPEN).
    finger_lower: float = 0.0
    # Finger joint upper limit [rad]: past fingertip contact (GRIPPER_CLOSED).
    finger_upper: float = 0.0
    # Finger actuator effort limit [N m].
    finger_effort: float = 0.0
    # Coulomb friction of palm and finger pads.
    finger_friction: float = 0.0
    # Hydroelastic modulus of the rubber finger pads [Pa].
    pad_modulus: float = 0.0
    # Hand (tool) point H along G's x axis, between the fingers [m].
    tcp_x: float = 0.0


@dataclass(kw_only=True)
class ControlConfig:
    """Joint-space control: differential IK, the gripper ramp and the station defaults."""

    # Differential IK (and joint target, gravity feed-forward) period [s].
    diff_ik_period: float = 0.0
    # Linear ramp time of the finger target on open/close [s].
    gripper_ramp: float = 0.0
    # Clamp of differential IK's Cartesian hand speed [m/s].
    max_hand_speed: float = 0.0
    # Clamp of differential IK's hand angular rate [rad/s].
    max_hand_rate: float = 0.0
    # Differential IK's null-space pull toward the initial posture.
    posture_gain: float = 0.0
    # Stiffness of both arms without retrieval (paper scale, x y z).
    default_K: list[float] = field(default_factory=list)
    # Damping of both arms without retrieval (paper scale, x y z).
    default_D: list[float] = field(default_factory=list)
    # Gripper closing angle of both arms without retrieval [rad].
    default_gripper_angle: float = 0.0


@dataclass(kw_only=True)
class ImpedanceConfig:
    """Cartesian impedance law and external-force estimator (systems/g1/impedance.py,
    systems/g1/force_estimator.py)."""

    # Impedance update period [s].
    period: float = 0.0
    # Virtual mass per axis [kg].
    virtual_mass: float = 0.0
    # K_SI = k_si_per_unit * K (paper scale) [N/m per unit].
    k_si_per_unit: float = 0.0
    # D_SI = d_si_per_unit * D (paper scale) [N s/m per unit].
    d_si_per_unit: float = 0.0
    # Momentum observer gain of the external-force estimator [1/s].
    observer_gain: float = 0.0
    # Contact reflex (systems/g1/contact_reflex.py): force limit = K_min (SI) times this
    # deviation from the plan [m], at least reflex_min_force [N]; on a reflex the hand
    # retreats reflex_retreat [m] along the estimated force; a grasping arm expects
    # contact from reflex_grasp_lead [s] before its first close.
    # Compensate the joint PD's deflection under the estimated external torque
    # (systems/g1/joint_targets.py), so the hand sits at the impedance law's target.
    compensate_deflection: bool = False
    # Time constant of that compensation's low-pass [s].
    deflection_time_constant: float = 0.0
    reflex_max_deviation: float = 0.0
    reflex_min_force: float = 0.0
    reflex_retreat: float = 0.0
    reflex_grasp_lead: float = 0.0


@dataclass(kw_only=True)
class TorqueConfig:
    """The fixed gains of the torque-level Cartesian impedance (`--control torque`,
    systems/g1/torque_impedance.py); K, D per axis are the retrieved ones, scaled as
    `impedance`."""

    # Rotational stiffness of the hand [N m/rad].
    rotational_stiffness: float = 0.0
    # Rotational damping of the hand [N m s/rad].
    rotational_damping: float = 0.0
    # Null-space posture stiffness per arm joint [N m/rad].
    posture_stiffness: float = 0.0
    # Null-space posture damping per arm joint [N m s/rad].
    posture_damping: float = 0.0
    # Damping of the task-space inverse near singular poses.
    singular_damping: float = 0.0


@dataclass(kw_only=True)
class PerceptionConfig:
    """Perception -> retrieval."""

    # A label whose confidence is below this gives retrieval's safe fallback.
    min_label_confidence: float = 0.0


@dataclass(kw_only=True)
class G1StationConfig:
    """models/g1/g1_station.yaml."""

    # example-robot-data's G1 URDF that models/g1/build_g1.py starts from.
    source_urdf: str = ""
    # Meshes above this many triangles are decimated.
    max_mesh_faces: int = 0
    # Height of the pelvis, welded to the world facing +x [m].
    pelvis_height: float = 0.0
    # Joints whose name starts with one of these become fixed at 0 (legs locked).
    locked_joint_prefixes: list[str] = field(default_factory=list)
    # Links whose collision geometry is removed.
    no_collision_link_prefixes: list[str] = field(default_factory=list)
    # PD gains per actuated joint, by name prefix (first match wins).
    pd_gains: list[PdGains] = field(default_factory=list)
    # The two-finger gripper on each wrist.
    gripper: GripperConfig = field(default_factory=GripperConfig)
    # The simulated plant (Drake's config, applied by AddMultibodyPlant).
    plant: MultibodyPlantConfig = field(default_factory=MultibodyPlantConfig)
    # Joint-space control.
    control: ControlConfig = field(default_factory=ControlConfig)
    # Cartesian impedance and force estimation.
    impedance: ImpedanceConfig = field(default_factory=ImpedanceConfig)
    # Torque-level Cartesian impedance (--control torque).
    torque: TorqueConfig = field(default_factory=TorqueConfig)
    # Perception -> retrieval.
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    # The head RGB-D camera (Drake's config; see diagrams/g1/station.py for how it is applied).
    camera: CameraConfig = field(default_factory=CameraConfig)
    # The table's top-centre in world [m].
    table_xyz: list[float] = field(default_factory=list)
    # Initial joint angles by joint name [rad]; a scenario's initial_posture overrides them.
    default_posture: dict[str, float] = field(default_factory=dict)


def load_station_config(path: Path = STATION_CONFIG) -> G1StationConfig:
    """models/g1/g1_station.yaml (or `path`) as a G1StationConfig; a bad file raises one
    UserError line naming the file and the field: the file is UTF-8, every field has its
    type (no coercion: `kp: "400"` is an error), and the numbers are finite and in range
    (`check_values`). Loaded once per file version
    (common/validation.py: load_station_typed); each call returns its own copy."""
    return load_station_typed(path, G1StationConfig, check_values)


def check_values(cfg: G1StationConfig, *, file: str) -> None:
    """Finiteness and ranges of a typed station config; one line naming the field."""
    from common.envelope import D_MAX, K_MAX, check_gain_vector, check_gripper_angle

    def num(value, field, **bounds):
        return number(value, file=file, field=field, **bounds)

    string(cfg.source_urdf, file=file, field="source_urdf", nonempty=True)
    integer(cfg.max_mesh_faces, file=file, field="max_mesh_faces", lo=4, hi=10_000_000)
    num(cfg.pelvis_height, "pelvis_height", lo=0.0, hi=3.0, lo_open=True, unit="m")
    if not cfg.pd_gains:
        raise UserError(f"{file}: pd_gains: needs at least one entry")
    for i, g in enumerate(cfg.pd_gains):
        string(g.prefix, file=file, field=f"pd_gains[{i}].prefix", nonempty=True)
        num(g.kp, f"pd_gains[{i}].kp", lo=0.0, hi=1e5, lo_open=True, unit="N m/rad")
        num(g.kd, f"pd_gains[{i}].kd", lo=0.0, hi=1e4, unit="N m s/rad")
    gr = cfg.gripper
    vector(gr.palm_size, 3, file=file, field="gripper.palm_size", lo=0.0, hi=1.0, lo_open=True)
    vector(gr.finger_size, 3, file=file, field="gripper.finger_size", lo=0.0, hi=1.0, lo_open=True)
    num(gr.palm_mass, "gripper.palm_mass", lo=0.0, hi=10.0, lo_open=True, unit="kg")
    num(gr.finger_mass, "gripper.finger_mass", lo=0.0, hi=10.0, lo_open=True, unit="kg")
    num(gr.hinge_x, "gripper.hinge_x", lo=-1.0, hi=1.0, unit="m")
    num(gr.hinge_y, "gripper.hinge_y", lo=0.0, hi=1.0, unit="m")
    lower = num(gr.finger_lower, "gripper.finger_lower", lo=-3.2, hi=3.2, unit="rad")
    upper = num(gr.finger_upper, "gripper.finger_upper", lo=-3.2, hi=3.2, unit="rad")
    if not lower < upper:
        raise UserError(f"{file}: gripper.finger_lower: must be below finger_upper, got [{lower}, {upper}]")
    num(gr.finger_effort, "gripper.finger_effort", lo=0.0, hi=1000.0, lo_open=True, unit="N m")
    num(gr.finger_friction, "gripper.finger_friction", lo=0.0, hi=10.0)
    num(gr.pad_modulus, "gripper.pad_modulus", lo=0.0, hi=1e12, lo_open=True, unit="Pa")
    num(gr.tcp_x, "gripper.tcp_x", lo=-1.0, hi=1.0, unit="m")
    num(cfg.plant.time_step, "plant.time_step", lo=0.0, hi=0.1, lo_open=True, unit="s")
    c = cfg.control
    num(c.diff_ik_period, "control.diff_ik_period", lo=0.0, hi=1.0, lo_open=True, unit="s")
    num(c.gripper_ramp, "control.gripper_ramp", lo=0.0, hi=10.0, unit="s")
    num(c.max_hand_speed, "control.max_hand_speed", lo=0.0, hi=10.0, lo_open=True, unit="m/s")
    num(c.max_hand_rate, "control.max_hand_rate", lo=0.0, hi=50.0, lo_open=True, unit="rad/s")
    num(c.posture_gain, "control.posture_gain", lo=0.0, hi=100.0)
    for name, value, upper_bound in (("default_K", c.default_K, K_MAX), ("default_D", c.default_D, D_MAX)):
        vector(value, 3, file=file, field=f"control.{name}")
        check_gain_vector(value, name=name[-1], upper=upper_bound, where=f"{file}: control.{name}")
    number(c.default_gripper_angle, file=file, field="control.default_gripper_angle")
    check_gripper_angle(c.default_gripper_angle, where=f"{file}: control.default_gripper_angle")
    im = cfg.impedance
    num(im.period, "impedance.period", lo=0.0, hi=1.0, lo_open=True, unit="s")
    num(im.virtual_mass, "impedance.virtual_mass", lo=0.0, hi=100.0, lo_open=True, unit="kg")
    num(im.k_si_per_unit, "impedance.k_si_per_unit", lo=0.0, hi=1e4, lo_open=True)
    num(im.d_si_per_unit, "impedance.d_si_per_unit", lo=0.0, hi=1e4, lo_open=True)
    num(im.observer_gain, "impedance.observer_gain", lo=0.0, hi=1e4, lo_open=True, unit="1/s")
    tq = cfg.torque
    num(tq.rotational_stiffness, "torque.rotational_stiffness", lo=0.0, hi=1e3, lo_open=True, unit="N m/rad")
    num(tq.rotational_damping, "torque.rotational_damping", lo=0.0, hi=1e2, unit="N m s/rad")
    num(tq.posture_stiffness, "torque.posture_stiffness", lo=0.0, hi=1e3, unit="N m/rad")
    num(tq.posture_damping, "torque.posture_damping", lo=0.0, hi=1e2, unit="N m s/rad")
    num(tq.singular_damping, "torque.singular_damping", lo=0.0, hi=1.0)
    boolean(im.compensate_deflection, file=file, field="impedance.compensate_deflection")
    num(im.deflection_time_constant, "impedance.deflection_time_constant", lo=0.0, hi=10.0, lo_open=True, unit="s")
    num(im.reflex_max_deviation, "impedance.reflex_max_deviation", lo=0.0, hi=1.0, lo_open=True, unit="m")
    num(im.reflex_min_force, "impedance.reflex_min_force", lo=0.0, hi=1e3, unit="N")
    num(im.reflex_retreat, "impedance.reflex_retreat", lo=0.0, hi=0.2, unit="m")
    num(im.reflex_grasp_lead, "impedance.reflex_grasp_lead", lo=0.0, hi=10.0, unit="s")
    num(cfg.perception.min_label_confidence, "perception.min_label_confidence", lo=0.0, hi=1.0)
    cam = cfg.camera
    integer(cam.width, file=file, field="camera.width", lo=8, hi=8192)
    integer(cam.height, file=file, field="camera.height", lo=8, hi=8192)
    num(cam.fps, "camera.fps", lo=0.0, hi=1000.0, lo_open=True, unit="Hz")
    near = num(cam.clipping_near, "camera.clipping_near", lo=0.0, lo_open=True, unit="m")
    num(cam.clipping_far, "camera.clipping_far", lo=near, hi=1e4, lo_open=True, unit="m")
    z_near = num(cam.z_near, "camera.z_near", lo=0.0, lo_open=True, unit="m")
    num(cam.z_far, "camera.z_far", lo=z_near, hi=1e4, lo_open=True, unit="m")
    vector(cfg.table_xyz, 3, file=file, field="table_xyz", lo=-10.0, hi=10.0, unit="m")
    for joint, angle in cfg.default_posture.items():
        num(angle, f"default_posture.{joint}", lo=-6.3, hi=6.3, unit="rad")


def default_posture(cfg: G1StationConfig | None = None) -> dict:
    """The station's starting posture (models/g1/g1_station.yaml: default_posture)."""
    cfg = cfg if cfg is not None else load_station_config()
    return dict(cfg.default_posture)
