"""The Fetch station's settings file, models/fetch/fetch_station.yaml: loaded as a typed
FetchStationConfig with Drake's own config structs, the values a scenario starts from,
and a bad file ends in one line naming the file and the field."""
import pytest
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.sensors import CameraConfig

from common.errors import UserError
from models.fetch.config import STATION_CONFIG, load_station_config
from scenarios.fetch.schema import FetchScenario


def test_the_station_file_loads_into_drakes_config_structs():
    cfg = load_station_config()
    assert isinstance(cfg.plant, MultibodyPlantConfig) and isinstance(cfg.camera, CameraConfig)
    assert cfg.plant.time_step == 1 / 150 and cfg.plant.discrete_contact_approximation == "sap"
    assert (cfg.camera.width, cfg.camera.height) == (640, 480)


def test_a_scenario_starts_from_the_station_file_and_owns_its_copy():
    cfg = load_station_config()
    a, b = FetchScenario(), FetchScenario()
    for name in ("plant", "control_period", "camera", "gains"):
        assert repr(getattr(a, name)) == repr(getattr(cfg, name)), name
    a.camera.width = 64
    assert b.camera.width == 640 and load_station_config().camera.width == 640


@pytest.mark.parametrize("old, new, field", [
    ("base_kp: 2.0e+4", 'base_kp: "2.0e+4"', "gains.base_kp"),
    ("control_period: 0.01", "control_period: 0.0", "control_period"),
    ("  width: 640", "  width: 4", "camera.width"),
    ("  finger_kd: 40.0", "  finger_kd: 40.0\n  palm_kp: 1.0", "gains.palm_kp"),
])
def test_a_bad_station_file_names_the_file_and_the_field(tmp_path, old, new, field):
    text = STATION_CONFIG.read_text()
    assert old in text
    path = tmp_path / "fetch_station.yaml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(UserError) as e:
        load_station_config(path)
    message = str(e.value)
    assert "fetch_station.yaml" in message and field in message and "\n" not in message
