"""Fetch home scenarios: typed dataclasses loaded with yaml_load_typed from
scenarios/fetch/*.yaml (or a user's file by path), with one-line errors naming the file.

(No `from __future__ import annotations` here: pydrake's yaml_load_typed needs the
scenario dataclasses' field types as real types, not strings.)
"""

from dataclasses import dataclass, field
from pathlib import Path

from pydrake.common.schema import Transform
from pydrake.common.yaml import yaml_load_typed
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.sensors import CameraConfig

from common.errors import UserError
from common.paths import REPO

SCENARIO_DIR = REPO / "scenarios" / "fetch"



# ----------------------------------------------------------------------------------------------
# The head camera's mounting frame (scoped name in the plant: Parser scope "fetch", model
# "fetch"): the MJCF's optical frame (+z forward, +x right, +y down).
HEAD_CAMERA_FRAME = "fetch::fetch::head_camera_rgb_optical_frame"


def default_head_camera() -> CameraConfig:
    """Drake's CameraConfig for the head RGB-D camera (applied with ApplyCameraConfig):
    640 x 480, vertical field of view 50 deg (the MJCF's head_camera_rgb fovy), clipping
    0.05 .. 15 m, depth range 0.05 .. 10 m, the station's VTK renderer "vtk". The images
    reach the systems through ports; nothing is published over LCM."""
    return CameraConfig(
        name="head_camera", width=640, height=480, focal=CameraConfig.FovDegrees(y=50.0),
        clipping_near=0.05, clipping_far=15.0, z_near=0.05, z_far=10.0,
        X_PB=Transform(base_frame=HEAD_CAMERA_FRAME), renderer_name="vtk", rgb=True, depth=True, label=True)


def default_plant_config() -> MultibodyPlantConfig:
    """Discrete plant (SAP) at 5 ms with hydroelastic contact and point-contact fallback."""
    return MultibodyPlantConfig(time_step=0.005, discrete_contact_approximation="sap",
                                contact_model="hydroelastic_with_fallback")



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
    # 900000.. are the test split, 800000.. validation, 0.. training (scenarios/fetch/homes.py).
    seed: int = 900000
    # Number of objects in the home (target included); -1 draws 4..7 from the seed.
    num_objects: int = -1
    # "generated": a seeded home (scenarios/fetch/homes.make_episode); "single_table": the
    # one-room skill-test scene (a table and a shelf, one mug), for fast smoke runs.
    layout: str = "generated"
    # The world plant (Drake's MultibodyPlantConfig, applied with AddMultibodyPlant):
    # discrete time step [s], SAP, hydroelastic contact with point-contact fallback.
    plant: MultibodyPlantConfig = field(default_factory=default_plant_config)
    # Sample period of the controllers' commands to the plant (desired state, gravity
    # feed-forward) [s].
    control_period: float = 0.01
    # Head RGB-D camera (Drake's CameraConfig, applied with ApplyCameraConfig); the scene
    # frames are rendered with it too. YAML: e.g. `camera: {width: 320, height: 240}`.
    camera: CameraConfig = field(default_factory=default_head_camera)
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
    if scenario.plant.time_step <= 0 or scenario.plant.time_step > 0.01:
        raise UserError(f"{path}: plant.time_step {scenario.plant.time_step} outside (0, 0.01] s")
    if len(scenario.gains.arm_kp) != 7 or len(scenario.gains.arm_kd) != 7:
        raise UserError(f"{path}: gains.arm_kp and gains.arm_kd need 7 entries")
    return scenario


def list_scenarios() -> list[str]:
    """Names `fetch/NAME` of every scenarios/fetch/NAME.yaml."""
    return [f"fetch/{p.stem}" for p in sorted(SCENARIO_DIR.glob("*.yaml"))]


def scenario_path(name: str) -> Path:
    stem = name.split("/", 1)[1] if name.startswith("fetch/") else name
    path = SCENARIO_DIR / f"{stem}.yaml"
    if not path.exists():
        known = ", ".join(list_scenarios()) or "none"
        raise UserError(f"unknown scenario fetch/{stem} (no {path.relative_to(REPO)}); known: {known}")
    return path
