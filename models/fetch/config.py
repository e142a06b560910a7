"""The Fetch station's settings, models/fetch/fetch_station.yaml, as typed dataclasses (the
one reader of the file): the plant (Drake's MultibodyPlantConfig), the control period, the
head camera (Drake's CameraConfig) and the PD gains. A Fetch scenario
(scenarios/fetch/schema.py: FetchScenario) starts from these values.

Loaded as models/g1/config.py loads the G1 station's file: common/validation.py's checks
(UTF-8, types without coercion), pydrake's yaml_load_typed, then `check_values` (finite,
positive gains and periods, sizes). A bad file ends in one line naming the file and the
field (``models/fetch/fetch_station.yaml: gains.base_kp: ...``).

(No `from __future__ import annotations` here: yaml_load_typed needs the real types in
the annotations.)
"""
from dataclasses import dataclass, field
from pathlib import Path

from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.sensors import CameraConfig

from common.paths import REPO
from common.validation import integer, load_station_typed, number, vector

STATION_CONFIG = REPO / "models" / "fetch" / "fetch_station.yaml"

# A gain above this is a typo (the stiffest shipped gain is 2e4).
MAX_GAIN = 1.0e7

# Every field of the dataclasses below must be given in the file (a missing one is an
# error); the defaults only make the classes constructible, as yaml_load_typed needs.


@dataclass(kw_only=True)
class FetchGains:
    """PD gains of the plant's actuators (PdControllerGains), per group."""

    # Base x / y prismatic joints [N/m, N s/m].
    base_kp: float = 0.0
    base_kd: float = 0.0
    # Base yaw [N m/rad, N m s/rad].
    yaw_kp: float = 0.0
    yaw_kd: float = 0.0
    # Torso lift [N/m, N s/m].
    torso_kp: float = 0.0
    torso_kd: float = 0.0
    # Arm joints shoulder_pan .. wrist_roll [N m/rad, N m s/rad].
    arm_kp: list[float] = field(default_factory=list)
    arm_kd: list[float] = field(default_factory=list)
    # Head pan / tilt.
    head_kp: float = 0.0
    head_kd: float = 0.0
    # Fingers [N/m, N s/m]; the closing force saturates at the URDF effort limit (60 N).
    finger_kp: float = 0.0
    finger_kd: float = 0.0


@dataclass(kw_only=True)
class FetchStationConfig:
    """models/fetch/fetch_station.yaml."""

    # The world plant (Drake's config, applied by AddMultibodyPlant).
    plant: MultibodyPlantConfig = field(default_factory=MultibodyPlantConfig)
    # Sample period of the controllers' commands to the plant [s].
    control_period: float = 0.0
    # The head RGB-D camera (Drake's config, applied by ApplyCameraConfig).
    camera: CameraConfig = field(default_factory=CameraConfig)
    # PD gains of every actuated joint.
    gains: FetchGains = field(default_factory=FetchGains)


def load_station_config(path: Path = STATION_CONFIG) -> FetchStationConfig:
    """models/fetch/fetch_station.yaml (or `path`) as a FetchStationConfig; a bad file raises
    one UserError line naming the file and the field: the file is UTF-8, every field has its
    type (no coercion: `base_kp: "400"` is an error), and the numbers are finite and in range
    (`check_values`). Loaded once per file version
    (common/validation.py: load_station_typed); each call returns its own copy."""
    return load_station_typed(path, FetchStationConfig, check_values)


def check_values(cfg: FetchStationConfig, *, file: str) -> None:
    """Finiteness and ranges of a typed Fetch station config; one line naming the field."""
    dt = number(cfg.plant.time_step, file=file, field="plant.time_step", lo=0.0, hi=0.01, lo_open=True, unit="s")
    number(cfg.control_period, file=file, field="control_period", lo=dt, hi=1.0, unit="s")
    check_gains(cfg.gains, file=file)
    check_camera(cfg.camera, file=file)


def check_gains(g: FetchGains, *, file: str) -> None:
    """The PD gains' ranges (the station file's and a scenario's overrides)."""
    for key in ("base_kp", "base_kd", "yaw_kp", "yaw_kd", "torso_kp", "torso_kd", "head_kp", "head_kd",
                "finger_kp", "finger_kd"):
        number(getattr(g, key), file=file, field=f"gains.{key}", lo=0.0, hi=MAX_GAIN, lo_open=key.endswith("kp"))
    vector(g.arm_kp, 7, file=file, field="gains.arm_kp", lo=0.0, hi=MAX_GAIN, lo_open=True)
    vector(g.arm_kd, 7, file=file, field="gains.arm_kd", lo=0.0, hi=MAX_GAIN)


def check_camera(cam: CameraConfig, *, file: str) -> None:
    """The head camera's size, rate, clipping and focal ranges."""
    integer(cam.width, file=file, field="camera.width", lo=8, hi=8192)
    integer(cam.height, file=file, field="camera.height", lo=8, hi=8192)
    number(cam.fps, file=file, field="camera.fps", lo=0.0, hi=1000.0, lo_open=True, unit="Hz")
    near = number(cam.clipping_near, file=file, field="camera.clipping_near", lo=0.0, lo_open=True, unit="m")
    number(cam.clipping_far, file=file, field="camera.clipping_far", lo=near, hi=1e4, lo_open=True, unit="m")
    z_near = number(cam.z_near, file=file, field="camera.z_near", lo=0.0, lo_open=True, unit="m")
    number(cam.z_far, file=file, field="camera.z_far", lo=z_near, hi=1e4, lo_open=True, unit="m")
    focal = cam.focal
    for axis in ("x", "y"):
        value = getattr(focal, axis, None)
        if value is not None:
            upper = 179.0 if isinstance(focal, CameraConfig.FovDegrees) else 1e6
            number(value, file=file, field=f"camera.focal.{axis}", lo=0.0, hi=upper, lo_open=True)
