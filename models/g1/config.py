"""The G1 station's settings, models/g1/g1_station.yaml (plant, actuators, camera,
control, impedance, gripper, perception, default posture): the one reader of the file.
"""


import yaml

from common.errors import UserError
from common.paths import REPO

STATION_CONFIG = REPO / "models" / "g1" / "g1_station.yaml"



def load_station_config() -> dict:
    """models/g1/g1_station.yaml (the one reader of it; the station reads it through load_station_config)."""
    try:
        cfg = yaml.safe_load(STATION_CONFIG.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise UserError(f"{STATION_CONFIG.relative_to(REPO)}: {str(e).splitlines()[0]}") from e
    if not isinstance(cfg, dict):
        raise UserError(f"{STATION_CONFIG.relative_to(REPO)}: expected a mapping at the top level")
    return cfg



def default_posture(cfg: dict | None = None) -> dict:
    """The station's starting posture (models/g1/g1_station.yaml: default_posture)."""
    cfg = cfg if cfg is not None else load_station_config()
    if "default_posture" not in cfg:
        raise UserError(f"{STATION_CONFIG.relative_to(REPO)}: default_posture: missing")
    return dict(cfg["default_posture"])
