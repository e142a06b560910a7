"""G1 tabletop scenarios: typed dataclasses loaded from scenarios/g1/*.yaml.

A scenario describes a scene and a motion: which objects stand where, the initial posture,
where each hand should go and when each gripper closes or opens. It never names its task
to the controller: the `ground_truth` block is read only by `app.py render`, evaluation
and benchmarks, never wired into the Diagram. The task, the gains and the gripper angle
reach the controller through the camera image, the VLM and the databases (or `--label`).

Randomness (camera jitter, object placement, arm pose, lighting) is drawn from
`numpy.random.default_rng(seed)` in `sample_instance`; the same seed gives the same
instance.
"""

import copy
import dataclasses
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.yaml import yaml_load_typed

from common.errors import UserError
from common.paths import REPO
from models.g1.config import G1StationConfig, default_posture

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



def _shown(path: Path) -> Path:
    try:
        return path.resolve().relative_to(REPO)
    except ValueError:
        return path



def load_scenario_file(path: Path) -> Scenario:
    """Loads a scenario YAML file; errors name the file and the field."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise UserError(f"{_shown(path)}: {' '.join(str(e).split())}") from None
    bad = _first_bad_field(Scenario, raw, "")
    if bad is not None:
        raise UserError(f"{_shown(path)}: {bad}")
    try:
        scenario = yaml_load_typed(schema=Scenario, filename=str(path))
    except RuntimeError as e:
        # Drake's yaml errors are one line and name the field (e.g. "YAML node of type
        # Mapping (with size 3 and keys {...}) ... for field 'xyz'"); keep the first line.
        first = str(e).strip().splitlines()[0]
        raise UserError(f"{_shown(path)}: {first}") from None
    except Exception as e:  # yaml syntax errors come from the parser as other types
        first = " ".join(str(e).split())
        raise UserError(f"{_shown(path)}: {first}") from None
    validate(scenario, path)
    return scenario



def _first_bad_field(schema, raw, where: str) -> str | None:
    """Finds the field of `raw` that `schema` rejects, descending into nested
    dataclasses and lists of them, so errors name the field (yaml_load_typed's
    conversion errors do not). Returns "field.path: message" or None."""
    if not dataclasses.is_dataclass(schema) or not isinstance(raw, dict):
        return None
    fields = {f.name: f for f in dataclasses.fields(schema)}
    hints = typing.get_type_hints(schema)
    for key, value in raw.items():
        name = f"{where}.{key}" if where else str(key)
        if key not in fields:
            return f"{name}: unknown field (known: {', '.join(fields)})"
        kind = hints[key]
        try:
            yaml_load_typed(schema=schema, data=yaml.safe_dump({key: value}))
        except Exception as e:  # noqa: BLE001 - any conversion error is the user's
            inner = None
            if dataclasses.is_dataclass(kind):
                inner = _first_bad_field(kind, value, name)
            elif typing.get_origin(kind) is list and isinstance(value, list):
                (elem,) = typing.get_args(kind)
                for i, item in enumerate(value):
                    inner = _first_bad_field(elem, item, f"{name}[{i}]")
                    if inner:
                        break
                    if not dataclasses.is_dataclass(elem):
                        try:
                            yaml_load_typed(schema=schema, data=yaml.safe_dump({key: [item]}))
                        except Exception:  # noqa: BLE001
                            inner = f"{name}[{i}]: bad value {item!r}"
                            break
            return inner or f"{name}: {' '.join(str(e).split())}"
    return None



def validate(s: Scenario, path: Path) -> None:
    where = _shown(path)
    names = [o.name for o in s.objects]
    if len(set(names)) != len(names):
        raise UserError(f"{where}: objects: duplicate object name in {names}")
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
                raise UserError(f"{where}: {side}.waypoints[{i}].relative_to: {w.relative_to!r} is not a frame or object")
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



def sample_instance(scenario: Scenario, seed: int | None = None, *, nominal: bool = False,
                    cfg: G1StationConfig | None = None) -> Instance:
    """Draws the randomized instance for `seed` (default: the scenario's seed).
    `nominal=True` applies no randomization at all. `cfg` is the station configuration
    whose default_posture the scenario's initial_posture overrides (default: the file)."""
    seed = scenario.seed if seed is None else int(seed)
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
    return Instance(scenario=scenario, seed=seed, object_offsets=offsets, initial_posture=posture,
                    camera_offset=cam, light_intensity=intensity, light_direction=tuple(d))



def with_overrides(scenario: Scenario, **fields) -> Scenario:
    """A copy of `scenario` with top-level fields replaced (e.g. duration)."""
    s = copy.deepcopy(scenario)
    for k, v in fields.items():
        if v is not None:
            setattr(s, k, v)
    return s



