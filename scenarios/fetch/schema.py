"""Fetch home scenarios: typed dataclasses loaded with yaml_load_typed from
scenarios/fetch/*.yaml (or a user's file by path), with one-line errors naming the file.

(No `from __future__ import annotations` here: pydrake's yaml_load_typed needs the
scenario dataclasses' field types as real types, not strings.)
"""

from dataclasses import dataclass, field
from pathlib import Path

from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.sensors import CameraConfig

from common.errors import UserError
from common.paths import REPO
from common.validation import integer, load_typed, number, shown, string
from models.fetch.config import FetchGains, check_camera, check_gains, load_station_config

SCENARIO_DIR = REPO / "scenarios" / "fetch"



# ----------------------------------------------------------------------------------------------
AGENT_KINDS = ("expert", "replay", "embedded", "hf", "openai")
# Options each kind accepts after its target ("key=value", comma-separated).
AGENT_OPTIONS = {
    "expert": (), "replay": (),
    "embedded": ("threads",),
    "hf": ("template", "trust_remote_code", "max_new_tokens", "threads", "image_size"),
    "openai": ("model", "template", "timeout", "max_tokens", "api_key_env", "image_size",
               "attempts", "backoff", "max_backoff", "deadline", "jitter_seed"),
}
AGENT_SPEC_HELP = ("expert | replay | embedded[:WEIGHTS][,threads=N] | hf:DIR[,template=FILE][,trust_remote_code=1]"
                   "[,max_new_tokens=N][,threads=N][,image_size=PX] | openai:URL[,model=NAME][,template=FILE]"
                   "[,timeout=S][,max_tokens=N][,api_key_env=VAR][,image_size=PX][,attempts=N][,backoff=S]"
                   "[,max_backoff=S][,deadline=S][,jitter_seed=N]")


@dataclass(frozen=True)
class AgentSpec:
    """A parsed `agent` string: kind (one of AGENT_KINDS), target (weights file, model
    directory or server URL; "" when none) and options (key -> text)."""

    kind: str
    target: str = ""
    options: tuple[tuple[str, str], ...] = ()

    def option(self, key: str, default: str | None = None) -> str | None:
        return dict(self.options).get(key, default)


def parse_agent_spec(text: str, *, file: str = "--agent", field: str = "agent") -> AgentSpec:
    """`embedded`, `hf:DIR,template=FILE`, `openai:http://host:8000/v1,model=NAME`, ... ->
    AgentSpec; a one-line UserError naming the file and field otherwise. Options follow the
    target after commas (a target cannot contain a comma)."""
    text = str(text).strip()
    kind, sep, rest = text.partition(":")
    if kind not in AGENT_KINDS:
        raise UserError(f"{file}: {field}: unknown agent {text!r}; expected {AGENT_SPEC_HELP}")
    if kind in ("expert", "replay"):
        if sep:
            raise UserError(f"{file}: {field}: {kind} takes no target or options (got {text!r})")
        return AgentSpec(kind)
    parts = rest.split(",") if sep else [""]
    target, options = parts[0].strip(), []
    if kind in ("hf", "openai") and not target:
        what = "a model directory" if kind == "hf" else "a server URL"
        raise UserError(f"{file}: {field}: {kind}: needs {what} ({AGENT_SPEC_HELP})")
    if kind == "openai" and not target.startswith(("http://", "https://")):
        raise UserError(f"{file}: {field}: openai: the server URL must start with http:// or https:// "
                        f"(got {target!r})")
    for part in parts[1:]:
        key, eq, value = part.partition("=")
        key = key.strip()
        if not eq or not key:
            raise UserError(f"{file}: {field}: option {part!r} is not key=value")
        if key not in AGENT_OPTIONS[kind]:
            known = ", ".join(AGENT_OPTIONS[kind]) or "none"
            raise UserError(f"{file}: {field}: {kind} has no option {key!r} (known: {known})")
        if key in dict(options):
            raise UserError(f"{file}: {field}: option {key} given twice")
        options.append((key, value.strip()))
    return AgentSpec(kind, target, tuple(options))


def _station_default(name: str):
    """A field's default: the Fetch station's value (models/fetch/fetch_station.yaml)."""
    return field(default_factory=lambda: getattr(load_station_config(), name))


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
    # The station's settings, each starting from models/fetch/fetch_station.yaml
    # (models/fetch/config.py: FetchStationConfig) and overridable field by field here.
    # The world plant (Drake's MultibodyPlantConfig, applied with AddMultibodyPlant):
    # discrete time step [s], SAP, hydroelastic contact with point-contact fallback.
    plant: MultibodyPlantConfig = _station_default("plant")
    # Sample period of the controllers' commands to the plant (desired state, gravity
    # feed-forward) [s].
    control_period: float = _station_default("control_period")
    # Head RGB-D camera (Drake's CameraConfig, applied with ApplyCameraConfig); the scene
    # frames are rendered with it too. YAML: e.g. `camera: {width: 320, height: 240}`.
    camera: CameraConfig = _station_default("camera")
    # PD gains of every actuated joint.
    gains: FetchGains = _station_default("gains")
    # Agent (AGENT_SPEC_HELP): "embedded[:WEIGHTS]" (the network trained here, deciding from
    # the Observation; the default), "expert" (scripted, reads ground truth), "replay"
    # (replies from `replies`), "hf:DIR[,options]" (a local transformers checkpoint),
    # "openai:URL[,options]" (an OpenAI-compatible server).
    agent: str = "embedded"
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
    """Loads a scenario YAML (then applies overrides {field: value}); errors name the file
    and the field: the file must be UTF-8, every field has its type (no coercion:
    `seed: "3"` is an error), and the numbers are finite and in range (`check_values`),
    also after the overrides."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: no such scenario file")
    file = shown(path)
    scenario = load_typed(path, FetchScenario, file=file, overrides=overrides)
    check_values(scenario, file=file)
    return scenario


# Seeds are in [0, MAX_SEED] (numpy's default_rng and Drake's RandomGenerator take them).
MAX_SEED = 2**32 - 1


def check_values(s: FetchScenario, *, file: str) -> None:
    """Finite numbers, ranges, counts and camera sizes of a typed Fetch scenario; one line
    naming the field."""
    string(s.layout, file=file, field="layout", choices=("generated", "single_table"))
    parse_agent_spec(string(s.agent, file=file, field="agent"), file=file, field="agent")
    integer(s.seed, file=file, field="seed", lo=0, hi=MAX_SEED)
    if s.num_objects != -1:
        integer(s.num_objects, file=file, field="num_objects (-1: drawn from the seed)", lo=1, hi=20)
    number(s.plant.time_step, file=file, field="plant.time_step", lo=0.0, hi=0.01, lo_open=True, unit="s")
    dt = s.plant.time_step
    number(s.control_period, file=file, field="control_period", lo=dt, hi=1.0, unit="s")
    number(s.decision_period, file=file, field="decision_period", lo=dt, hi=60.0, unit="s")
    number(s.publish_period, file=file, field="publish_period", lo=0.0, hi=60.0, lo_open=True, unit="s")
    number(s.max_sim_time, file=file, field="max_sim_time", lo=0.0, hi=1e5, lo_open=True, unit="s")
    integer(s.max_steps, file=file, field="max_steps", lo=1, hi=10_000)
    integer(s.dead_loop_repeats, file=file, field="dead_loop_repeats", lo=1, hi=10_000)
    integer(s.dead_loop_no_progress, file=file, field="dead_loop_no_progress", lo=1, hi=10_000)
    number(s.lenient_radius, file=file, field="lenient_radius", lo=0.0, hi=100.0, unit="m")
    number(s.nav_speed, file=file, field="nav_speed", lo=0.0, hi=5.0, lo_open=True, unit="m/s")
    number(s.nav_yaw_rate, file=file, field="nav_yaw_rate", lo=0.0, hi=10.0, lo_open=True, unit="rad/s")
    check_gains(s.gains, file=file)
    check_camera(s.camera, file=file)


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
