"""G1 tabletop scenarios: typed dataclasses loaded from scenarios/g1/*.yaml.

A scenario describes a scene and a motion: which objects stand where, the initial posture,
where each hand should go and when each gripper closes or opens. It never names its task
to the controller: the `ground_truth` block is read only by `app.py render`, evaluation
and benchmarks, never wired into the Diagram. The task, the gains and the gripper angle
reach the controller through the camera image, the VLM and the databases (or `--label`).

Randomness (camera jitter, object placement, arm pose, lighting) is drawn from
`numpy.random.default_rng(seed)` in `sample_instance`; the same seed gives the same
instance. A `perturbation` block (scenarios/g1/perturbation.py; `app.py run --perturb`)
is a model error: `sample_instance` resolves it against the nominal instance (the plan's)
into `Instance.perturbation`, and only the station's world is changed by it.
"""

import copy
import functools
import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from common.errors import UserError
from common.paths import REPO
from common.validation import integer, load_typed, number, optional_number, shown, vector
from models.g1.config import G1StationConfig, default_posture, load_station_config
from scenarios.g1.perturbation import (
    OBSTACLE_NAME,
    AppliedPerturbation,
    Perturbation,
    check_perturbation,
    realize,
)

SCENARIO_DIR = REPO / "scenarios"



@dataclass(kw_only=True)
class SceneObject:
    # Instance name in the plant (unique in the scene), e.g. "egg". Required.
    name: str = ""
    # SDF file in models/objects/, e.g. "egg.sdf". Required.
    model: str = ""
    # Position of the object's model frame [m], in the frame named by `relative_to`.
    xyz: list[float] = field(default_factory=list)
    # Orientation roll, pitch, yaw [rad], in the frame named by `relative_to`.
    rpy: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # "table" (table top centre, z up), "world", or "left_hand"/"right_hand" (the hand
    # frame at the initial posture: the object starts between the fingers).
    relative_to: str = "table"
    # True: welded in place (fixtures: boards, mats, plates). False: a free body.
    fixed: bool = False
    # True: randomization may shift this object on the table (free objects on the table).
    jitter: bool = True



@dataclass(kw_only=True)
class Waypoint:
    # Time [s] at which the hand should reach this pose. Required.
    t: float = float("nan")
    # Position of the hand point H [m], in the frame named by `relative_to`. Required.
    xyz: list[float] = field(default_factory=list)
    # Hand orientation roll, pitch, yaw [rad] in world (see turn_with_frame).
    rpy: list[float] = field(default_factory=lambda: [0.0, 0.6, 0.0])
    # "world", "table", or the name of a scene object (its initial pose, position only):
    # then the waypoint moves with the object when placement is randomized.
    relative_to: str = "table"
    # If true, the hand's yaw also turns with the frame's yaw (R = Rz(yaw_F) R(rpy)), and
    # `xyz` with it: e.g. to close the fingers across a yawed box's faces rather than
    # across its diagonal.
    turn_with_frame: bool = False



@dataclass(kw_only=True)
class ArmMotion:
    # Hand waypoints, in time order; empty: the arm holds its initial posture.
    waypoints: list[Waypoint] = field(default_factory=list)
    # Times [s] at which the gripper closes (to the retrieved angle) or opens; a time
    # before 0 means "closed at start" (objects that start in the hand).
    close_at: list[float] = field(default_factory=list)
    open_at: list[float] = field(default_factory=list)



@dataclass(kw_only=True)
class Randomization:
    # Head-camera position jitter, uniform in +-this per axis [m].
    camera_xyz: float = 0.01
    # Head-camera orientation jitter, uniform in +-this per roll/pitch/yaw [rad].
    camera_rpy: float = 0.03
    # Free-object placement jitter on the table, uniform in +-this in x and y [m].
    object_xy: float = 0.02
    # Free-object yaw jitter, uniform in +-this [rad].
    object_yaw: float = 0.3
    # Initial arm joint jitter, uniform in +-this per joint [rad] (arm pose variation).
    arm_joints: float = 0.05
    # Light intensity multiplier range [min, max].
    light_intensity: list[float] = field(default_factory=lambda: [0.7, 1.3])
    # Light direction jitter, uniform in +-this per axis of the unit direction.
    light_direction: float = 0.3



OUTCOME_KINDS = ("contact_kept", "force_band", "max_force", "peak_force_band", "placed", "lifted")



@dataclass(kw_only=True)
class OutcomeCheck:
    # What to check, measured from the plant (scenarios/g1/outcomes.py):
    #   contact_kept     the arm's gripper is in contact (> 0.2 N) for >= `fraction` of the
    #                    window, and (if `max` is set) its peak normal force stays <= max;
    #   force_band       the normal force on the arm's gripper is in [min, max] for
    #                    >= `fraction` of the window (pressing);
    #   max_force        the object's peak single-contact force stays <= max (crush threshold);
    #   peak_force_band  the object's peak contact force lies in [min, max] (poking);
    #   placed           at the end the object is within `radius` of the fixture `zone`
    #                    (xy) and tilted at most `max_tilt_deg` from its start;
    #   lifted           the object rises >= `height` and stays up, moving <= `max_slip`,
    #                    for `hold` seconds.
    kind: str = ""
    # The scene object checked (all kinds but contact_kept and force_band).
    object: str = ""
    # The arm whose gripper force is checked (contact_kept, force_band).
    arm: str = "right"
    # [t0, t1] in seconds; empty: the whole run.
    window: list[float] = field(default_factory=list)
    # Force bounds [N] (NaN: unused).
    min: float = float("nan")
    max: float = float("nan")
    # Fraction of the window's samples that must satisfy the check.
    fraction: float = 0.9
    # placed: the fixture whose position is the zone's centre, and the radius [m].
    zone: str = ""
    radius: float = 0.05
    # placed: largest tilt change [deg].
    max_tilt_deg: float = 20.0
    # lifted: minimum rise [m], hold time [s], largest motion while held [m].
    height: float = 0.10
    hold: float = 2.0
    max_slip: float = 0.01



@dataclass(kw_only=True)
class GroundTruth:
    # The task this scene shows (for evaluation only; never given to the controller).
    task_label: str = ""
    # The impedance database entry right for this scene (databases/impedance.json).
    impedance_id: str = ""
    # The gripper database entry right for this scene (databases/gripper.json).
    gripper_id: str = ""



@dataclass(kw_only=True)
class Scenario:
    # Short description for humans (shown by `app.py list -v`).
    description: str = ""
    # Objects on the table (the table itself is always there).
    objects: list[SceneObject] = field(default_factory=list)
    # Initial joint angles by joint name [rad], over the station's default_posture
    # (models/g1/g1_station.yaml); finger joints here set the starting finger angle
    # (for objects that start between the fingers).
    initial_posture: dict[str, float] = field(default_factory=dict)
    # Hand motions.
    left: ArmMotion = field(default_factory=ArmMotion)
    right: ArmMotion = field(default_factory=ArmMotion)
    # Simulated duration [s].
    duration: float = 4.0
    # Seed of the randomization.
    seed: int = 0
    # Randomization ranges (all zero: the nominal scene).
    randomization: Randomization = field(default_factory=Randomization)
    # What this scene is (evaluation only).
    ground_truth: GroundTruth = field(default_factory=GroundTruth)
    # What success means for this scene, measured from the plant (evaluation only).
    outcomes: list[OutcomeCheck] = field(default_factory=list)
    # Model errors the controller does not know about (scenarios/g1/perturbation.py):
    # the plan is resolved against the unperturbed instance, the world is then changed.
    # `app.py run --perturb` sets these fields over the file's.
    perturbation: Perturbation = field(default_factory=Perturbation)

    def arm(self, side: str) -> ArmMotion:
        return {"left": self.left, "right": self.right}[side]



def list_scenarios() -> list[str]:
    """Names `g1/NAME` of every scenario file, sorted."""
    return sorted(f"g1/{p.stem}" for p in (SCENARIO_DIR / "g1").glob("*.yaml"))



def scenario_path(name: str) -> Path:
    known = list_scenarios()
    if name not in known:
        raise UserError(f"unknown scenario {name!r}; known: {', '.join(known)}")
    return SCENARIO_DIR / f"{name}.yaml"



def load_scenario(name: str) -> Scenario:
    """Loads `g1/NAME`; a malformed file raises UserError naming the file and the field."""
    return load_scenario_file(scenario_path(name))



def load_scenario_file(path: Path) -> Scenario:
    """Loads a scenario YAML file; errors name the file and the field. The file must be
    UTF-8; every field has its type (no coercion: `seed: "3"`, `xyz: "123"` are errors);
    numbers are finite and in range (`validate`); every waypoint of the nominal instance is
    within its arm's reach (`check_reach`)."""
    path = Path(path)
    where = shown(path)
    scenario = load_typed(path, Scenario, file=str(where))
    validate(scenario, path)
    # Where it came from, for errors found later (sample_instance); not a field.
    scenario._source = str(where)
    check_reach(scenario, file=str(where))
    return scenario



# Bounds of the plain numbers of a scenario (validate / check_values). Generous: they
# catch typos and absurd values (an object 50 m away, a 1e9 s run), not taste.
# Largest duration and time of any waypoint or gripper event [s].
MAX_TIME = 3600.0
# Largest |coordinate| of an object or waypoint position relative to its frame [m].
MAX_OFFSET = 5.0
# Largest |angle| of an rpy entry or a posture joint [rad].
MAX_ANGLE = 2 * math.pi
# Seeds are in [0, MAX_SEED] (what numpy and Drake's RandomGenerator both take).
MAX_SEED = 2**32 - 1
# Randomization: field -> largest value (all >= 0). light_direction below 1 keeps the light
# pointing down (its z stays < 0); light_intensity is [min, max] inside [0, MAX_LIGHT].
RANDOMIZATION_MAX = {"camera_xyz": 0.1, "camera_rpy": 0.5, "object_xy": 0.2, "object_yaw": math.pi,
                     "arm_joints": 0.5}
MAX_LIGHT = 10.0
# Outcome checks: largest force bound [N].
MAX_FORCE = 1.0e4



def check_values(s: Scenario, *, file: str) -> None:
    """Finite numbers, ranges and vector lengths of a typed scenario, one line naming the
    field. (Types were checked on the raw file; this also checks a Scenario built in code.)"""
    integer(s.seed, file=file, field="seed", lo=0, hi=MAX_SEED)
    number(s.duration, file=file, field="duration", lo=0.0, hi=MAX_TIME, lo_open=True, unit="s")
    for i, o in enumerate(s.objects):
        vector(o.xyz, 3, file=file, field=f"objects[{i}].xyz", lo=-MAX_OFFSET, hi=MAX_OFFSET, unit="m")
        vector(o.rpy, 3, file=file, field=f"objects[{i}].rpy", lo=-MAX_ANGLE, hi=MAX_ANGLE, unit="rad")
    for joint, angle in s.initial_posture.items():
        number(angle, file=file, field=f"initial_posture.{joint}", lo=-MAX_ANGLE, hi=MAX_ANGLE, unit="rad")
    for side in ("left", "right"):
        arm = s.arm(side)
        for i, w in enumerate(arm.waypoints):
            f = f"{side}.waypoints[{i}]"
            if isinstance(w.t, float) and math.isnan(w.t):
                raise UserError(f"{file}: {f}.t: every waypoint needs a time t")
            number(w.t, file=file, field=f"{f}.t", lo=-MAX_TIME, hi=MAX_TIME, unit="s")
            vector(w.xyz, 3, file=file, field=f"{f}.xyz", lo=-MAX_OFFSET, hi=MAX_OFFSET, unit="m")
            vector(w.rpy, 3, file=file, field=f"{f}.rpy", lo=-MAX_ANGLE, hi=MAX_ANGLE, unit="rad")
        for key in ("close_at", "open_at"):
            vector(getattr(arm, key), None, file=file, field=f"{side}.{key}", lo=-MAX_TIME, hi=MAX_TIME, unit="s")
    r = s.randomization
    for key, upper in RANDOMIZATION_MAX.items():
        number(getattr(r, key), file=file, field=f"randomization.{key}", lo=0.0, hi=upper)
    number(r.light_direction, file=file, field="randomization.light_direction", lo=0.0, hi=1.0, hi_open=True)
    lo, hi = vector(r.light_intensity, 2, file=file, field="randomization.light_intensity", lo=0.0, hi=MAX_LIGHT)
    if lo > hi:
        raise UserError(f"{file}: randomization.light_intensity: needs [min, max] with min <= max, got [{lo}, {hi}]")
    for i, c in enumerate(s.outcomes):
        f = f"outcomes[{i}]"
        for key in ("min", "max"):
            optional_number(getattr(c, key), file=file, field=f"{f}.{key}", lo=0.0, hi=MAX_FORCE, unit="N")
        number(c.fraction, file=file, field=f"{f}.fraction", lo=0.0, hi=1.0)
        number(c.radius, file=file, field=f"{f}.radius", lo=0.0, hi=MAX_OFFSET, lo_open=True, unit="m")
        number(c.max_tilt_deg, file=file, field=f"{f}.max_tilt_deg", lo=0.0, hi=180.0, unit="deg")
        number(c.height, file=file, field=f"{f}.height", lo=0.0, hi=MAX_OFFSET, unit="m")
        number(c.hold, file=file, field=f"{f}.hold", lo=0.0, hi=MAX_TIME, unit="s")
        number(c.max_slip, file=file, field=f"{f}.max_slip", lo=0.0, hi=MAX_OFFSET, unit="m")
        if c.window:
            vector(c.window, 2, file=file, field=f"{f}.window", lo=-MAX_TIME, hi=MAX_TIME, unit="s")
    check_perturbation(s.perturbation, file=file)



@dataclass(frozen=True)
class _ArmKinematics:
    plant: object
    context: object
    # side -> (the shoulder pitch joint, the sum of the link lengths shoulder -> hand point H).
    reach: dict



@functools.lru_cache(maxsize=4)
def _kinematics(pelvis_height: float) -> _ArmKinematics:
    """The G1 alone (models/g1/robot.py's add_g1, no actuators) for forward kinematics, and
    each arm's reach: the sum of the distances between successive joint origins from the
    shoulder pitch joint to the hand point H (`{side}_hand`, between the fingers). Each
    distance is fixed in its link, so the sum does not depend on the posture: no hand point
    can be farther than that from the shoulder (0.547 m for the station's G1)."""
    from pydrake.multibody.plant import MultibodyPlant

    from models.g1.robot import add_g1, arm_joint_names

    plant = MultibodyPlant(0.0)
    add_g1(plant, G1StationConfig(pelvis_height=pelvis_height), actuators=False)  # reads only pelvis_height
    plant.Finalize()
    context = plant.CreateDefaultContext()
    reach = {}
    for side in ("left", "right"):
        names = arm_joint_names(side)
        points = [plant.GetJointByName(n).frame_on_child().CalcPoseInWorld(context).translation() for n in names]
        points.append(plant.GetFrameByName(f"{side}_hand").CalcPoseInWorld(context).translation())
        length = float(sum(np.linalg.norm(b - a) for a, b in itertools.pairwise(points)))
        reach[side] = (plant.GetJointByName(names[0]), length)
    return _ArmKinematics(plant=plant, context=context, reach=reach)



def arm_reach(side: str, cfg: G1StationConfig | None = None) -> float:
    """The largest distance [m] from the `side` shoulder (pitch joint) to its hand point."""
    cfg = cfg if cfg is not None else load_station_config()
    return _kinematics(float(cfg.pelvis_height)).reach[side][1]



def waypoint_positions(scenario: Scenario, *, object_offsets: dict, posture: dict,
                       cfg: G1StationConfig) -> dict:
    """side -> (p_WS shoulder position, [p_WH of each waypoint]) for the instance given by
    `object_offsets` and `posture`, resolved as diagrams/g1/pipeline.py: motion_plans
    resolves them (table, objects at their sampled poses, hands at the initial posture)."""
    from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

    from models.g1.scene import resolve_frame_pose

    kin = _kinematics(float(cfg.pelvis_height))
    plant, context = kin.plant, kin.context
    q = np.zeros(plant.num_positions())
    for joint, angle in posture.items():
        if plant.HasJointNamed(joint):
            q[plant.GetJointByName(joint).position_start()] = angle
    plant.SetPositions(context, q)
    hands = {f"{side}_hand": plant.GetFrameByName(f"{side}_hand").CalcPoseInWorld(context)
             for side in ("left", "right")}
    X_WT = RigidTransform(cfg.table_xyz)
    X_WO = {}
    for o in scenario.objects:
        dxyz, drpy = object_offsets.get(o.name, ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        X_FO = RigidTransform(RollPitchYaw(np.add(o.rpy, drpy)), np.add(o.xyz, dxyz))
        X_WO[o.name] = resolve_frame_pose(o.relative_to, table=X_WT, objects={}, hands=hands).multiply(X_FO)
    result = {}
    for side in ("left", "right"):
        shoulder = kin.reach[side][0].frame_on_child().CalcPoseInWorld(context).translation()
        points = []
        for w in scenario.arm(side).waypoints:
            X_WF = resolve_frame_pose(w.relative_to, table=X_WT, objects=X_WO, hands=hands)
            if w.turn_with_frame:
                full = X_WO.get(w.relative_to, X_WF)
                Rz = RotationMatrix.MakeZRotation(RollPitchYaw(full.rotation()).yaw_angle())
                X_WF = RigidTransform(Rz, X_WF.translation())
            points.append(X_WF.multiply(np.asarray(w.xyz, dtype=float)))
        result[side] = (shoulder, points)
    return result



def check_reach(scenario: Scenario, *, file: str, object_offsets: dict | None = None,
                posture: dict | None = None, cfg: G1StationConfig | None = None, seed: int | None = None) -> None:
    """Every waypoint within its arm's reach (`arm_reach`) from its shoulder, for the
    nominal instance (default) or the given one; else one line naming the file, the arm,
    the waypoint and the distance. Also: the initial posture's joints exist on the G1 and,
    for the nominal instance, lie inside their limits."""
    cfg = cfg if cfg is not None else load_station_config()
    kin = _kinematics(float(cfg.pelvis_height))
    nominal = posture is None
    if nominal:
        posture = {**default_posture(cfg), **scenario.initial_posture}
        for joint in scenario.initial_posture:
            if not kin.plant.HasJointNamed(joint):
                raise UserError(f"{file}: initial_posture.{joint}: no joint of that name on the G1")
        for joint, angle in posture.items():
            if kin.plant.HasJointNamed(joint):
                j = kin.plant.GetJointByName(joint)
                lo, hi = j.position_lower_limits()[0], j.position_upper_limits()[0]
                if not lo <= angle <= hi:
                    raise UserError(f"{file}: initial_posture.{joint}: {angle:.3f} outside the joint limits "
                                    f"[{lo:.3f}, {hi:.3f}] rad")
    resolved = waypoint_positions(scenario, object_offsets=object_offsets or {}, posture=posture, cfg=cfg)
    which = "nominal instance" if seed is None else f"instance of seed {seed}"
    for side, (shoulder, points) in resolved.items():
        reach = kin.reach[side][1]
        for i, p in enumerate(points):
            d = float(np.linalg.norm(p - shoulder))
            if not d <= reach:
                raise UserError(
                    f"{file}: {side}.waypoints[{i}]: {d:.3f} m from the {side} shoulder in the {which}, "
                    f"beyond the {side} arm's reach of {reach:.3f} m")



def validate(s: Scenario, path: Path) -> None:
    where = shown(path)
    check_values(s, file=str(where))
    names = [o.name for o in s.objects]
    if len(set(names)) != len(names):
        raise UserError(f"{where}: objects: duplicate object name in {names}")
    if OBSTACLE_NAME in names:
        raise UserError(f"{where}: objects: the name {OBSTACLE_NAME!r} is reserved for perturbation.obstacle")
    frames = {"world", "table", "left_hand", "right_hand"}
    for i, o in enumerate(s.objects):
        if not o.name or not o.model:
            raise UserError(f"{where}: objects[{i}]: needs both name and model")
        if not (REPO / "models" / "objects" / o.model).is_file():
            raise UserError(f"{where}: objects[{i}].model: no file models/objects/{o.model}")
        if len(o.xyz) != 3 or len(o.rpy) != 3:
            raise UserError(f"{where}: objects[{i}] ({o.name}): xyz and rpy need 3 numbers")
        if o.relative_to not in frames:
            raise UserError(f"{where}: objects[{i}].relative_to: {o.relative_to!r} not in {sorted(frames)}")
    if not np.isfinite(s.duration) or s.duration <= 0:
        raise UserError(f"{where}: duration: must be > 0, got {s.duration}")
    for side in ("left", "right"):
        arm = s.arm(side)
        times = [w.t for w in arm.waypoints]
        if not all(np.isfinite(times)):
            raise UserError(f"{where}: {side}.waypoints: every waypoint needs a time t")
        if times != sorted(times) or len(set(times)) != len(times):
            raise UserError(f"{where}: {side}.waypoints: times must increase strictly, got {times}")
        for i, w in enumerate(arm.waypoints):
            if len(w.xyz) != 3 or len(w.rpy) != 3:
                raise UserError(f"{where}: {side}.waypoints[{i}]: xyz and rpy need 3 numbers")
            if w.relative_to not in frames - {"left_hand", "right_hand"} and w.relative_to not in names:
                raise UserError(f"{where}: {side}.waypoints[{i}].relative_to: {w.relative_to!r} "
                                "is not a frame or object")
    for i, c in enumerate(s.outcomes):
        if c.kind not in OUTCOME_KINDS:
            raise UserError(f"{where}: outcomes[{i}].kind: {c.kind!r} not in {list(OUTCOME_KINDS)}")
        if c.kind in ("contact_kept", "force_band"):
            if c.arm not in ("left", "right"):
                raise UserError(f"{where}: outcomes[{i}].arm: {c.arm!r} is not left or right")
        elif c.object not in names:
            raise UserError(f"{where}: outcomes[{i}].object: {c.object!r} is not a scene object")
        if c.kind == "placed" and c.zone not in names:
            raise UserError(f"{where}: outcomes[{i}].zone: {c.zone!r} is not a scene object")
        if c.kind in ("force_band", "peak_force_band") and not (c.min <= c.max):
            raise UserError(f"{where}: outcomes[{i}]: needs min <= max, got [{c.min}, {c.max}]")
        if c.kind == "max_force" and not c.max > 0:
            raise UserError(f"{where}: outcomes[{i}].max: needs a positive force, got {c.max}")
        if c.window and (len(c.window) != 2 or c.window[0] > c.window[1]):
            raise UserError(f"{where}: outcomes[{i}].window: needs [t0, t1] with t0 <= t1, got {c.window}")



@dataclass(frozen=True, kw_only=True)
class Instance:
    """One randomized draw of a scenario: everything the diagram builder needs."""

    scenario: Scenario
    seed: int
    # Object name -> (xyz, rpy) offsets added to the nominal placement on the table.
    object_offsets: dict
    # Joint name -> initial angle [rad], jitter included.
    initial_posture: dict
    # Camera pose perturbation: (dxyz, drpy).
    camera_offset: tuple
    # Light intensity multiplier and direction (unit 3-vector, world frame, pointing down).
    light_intensity: float
    light_direction: tuple
    # The scenario's perturbation for this instance (None: the world is the plan's).
    # `object_offsets` stay the plan's; the station applies this to the world it builds.
    perturbation: AppliedPerturbation | None = None



def sample_instance(scenario: Scenario, seed: int | None = None, *, nominal: bool = False,
                    cfg: G1StationConfig | None = None) -> Instance:
    """Draws the randomized instance for `seed` (default: the scenario's seed).
    `nominal=True` applies no randomization at all. `cfg` is the station configuration
    whose default_posture the scenario's initial_posture overrides (default: the file)."""
    seed = scenario.seed if seed is None else int(seed)
    source = getattr(scenario, "_source", "scenario")
    if not 0 <= seed <= MAX_SEED:
        raise UserError(f"{source}: seed: {seed} outside [0, {MAX_SEED}]")
    r = scenario.randomization if not nominal else Randomization(
        camera_xyz=0, camera_rpy=0, object_xy=0, object_yaw=0, arm_joints=0,
        light_intensity=[1.0, 1.0], light_direction=0)
    rng = np.random.default_rng(seed)
    offsets = {}
    for o in scenario.objects:
        dxy = rng.uniform(-r.object_xy, r.object_xy, 2)
        dyaw = rng.uniform(-r.object_yaw, r.object_yaw)
        if o.fixed or not o.jitter or o.relative_to in ("left_hand", "right_hand"):
            dxy, dyaw = np.zeros(2), 0.0
        offsets[o.name] = ((float(dxy[0]), float(dxy[1]), 0.0), (0.0, 0.0, float(dyaw)))
    posture = {**default_posture(cfg), **scenario.initial_posture}
    for joint in sorted(posture):
        jitter = 0.0 if "finger" in joint else rng.uniform(-r.arm_joints, r.arm_joints)
        posture[joint] = float(posture[joint] + jitter)
    cam = (tuple(rng.uniform(-r.camera_xyz, r.camera_xyz, 3)), tuple(rng.uniform(-r.camera_rpy, r.camera_rpy, 3)))
    intensity = float(rng.uniform(*r.light_intensity))
    d = np.array([0.3, 0.2, -1.0]) + rng.uniform(-r.light_direction, r.light_direction, 3)
    d /= np.linalg.norm(d)
    check_reach(scenario, file=source, object_offsets=offsets, posture=posture, cfg=cfg,
                seed=None if nominal else seed)
    applied = None
    p = scenario.perturbation
    if p.any():
        check_perturbation(p, file=source)
        station = cfg if cfg is not None else load_station_config()
        points = {}
        if p.obstacle:
            points = {side: pts for side, (_, pts) in waypoint_positions(
                scenario, object_offsets=offsets, posture=posture, cfg=station).items()}
        active = [side for side in ("right", "left") if scenario.arm(side).waypoints]
        applied = realize(p, seed=seed, objects=scenario.objects, arm_points=points, active=active,
                          table_top_z=float(station.table_xyz[2]))
    return Instance(scenario=scenario, seed=seed, object_offsets=offsets, initial_posture=posture,
                    camera_offset=cam, light_intensity=intensity, light_direction=tuple(d),
                    perturbation=applied)



def with_perturbation(scenario: Scenario, options: list[str] | None) -> Scenario:
    """A copy of `scenario` with `--perturb` options (scenarios/g1/perturbation.py:
    parse_perturb_options) applied over its perturbation block; unchanged without options."""
    from scenarios.g1.perturbation import parse_perturb_options

    if not options:
        return scenario
    s = copy.deepcopy(scenario)
    s.perturbation = parse_perturb_options(options, scenario.perturbation)
    return s



def with_overrides(scenario: Scenario, **fields) -> Scenario:
    """A copy of `scenario` with top-level fields replaced (e.g. duration)."""
    s = copy.deepcopy(scenario)
    for k, v in fields.items():
        if v is not None:
            setattr(s, k, v)
    return s



