"""Every scenario, both robots: a name `g1/NAME` (scenarios/g1/NAME.yaml), `fetch/NAME`
(scenarios/fetch/NAME.yaml), or the path of a user's own YAML file anywhere, whose robot is
told by its keys (a G1 scenario's fields or a Fetch scenario's)."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from common.errors import UserError
from common.validation import read_yaml
from scenarios.fetch.schema import FetchScenario
from scenarios.fetch.schema import list_scenarios as list_fetch
from scenarios.g1.schema import SCENARIO_DIR, Scenario
from scenarios.g1.schema import list_scenarios as list_g1

ROBOTS = ("g1", "fetch")


@dataclass(frozen=True, kw_only=True)
class ScenarioRef:
    # "g1" or "fetch".
    robot: str
    # What the user named: "g1/NAME", "fetch/NAME", or the file's path as given.
    name: str
    # The YAML file.
    path: Path


def all_scenarios() -> list[str]:
    return list_g1() + list_fetch()


def check_known(name: str) -> None:
    """One line naming the known scenarios when `name` is not one of them."""
    resolve(name)


def _looks_like_path(text: str) -> bool:
    return text.endswith((".yaml", ".yml")) or "/" in text.strip("/") and not text.startswith(ROBOTS)


def robot_of_file(path: Path) -> str:
    """"g1" or "fetch" from the file's top-level keys (each robot's scenario fields)."""
    raw = read_yaml(path, file=str(path))  # UTF-8, Drake's tags; one-line errors
    if not isinstance(raw, dict) or not raw:
        raise UserError(f"{path}: expected a mapping of scenario fields at the top level")
    keys = set(map(str, raw))
    fits = [robot for robot, schema in (("g1", Scenario), ("fetch", FetchScenario))
            if keys <= {f.name for f in dataclasses.fields(schema)}]
    if len(fits) == 1:
        return fits[0]
    if path.parent.name in ROBOTS:
        return path.parent.name
    if not fits:
        g1 = sorted(keys - {f.name for f in dataclasses.fields(Scenario)})
        fetch = sorted(keys - {f.name for f in dataclasses.fields(FetchScenario)})
        raise UserError(f"{path}: neither a G1 scenario (unknown fields {', '.join(g1)}) nor a Fetch "
                        f"scenario (unknown fields {', '.join(fetch)})")
    raise UserError(f"{path}: cannot tell a G1 from a Fetch scenario by its fields "
                    f"({', '.join(sorted(keys))}); put it in a folder named g1/ or fetch/")


def resolve(text: str) -> ScenarioRef:
    """A scenario name or a YAML file's path -> ScenarioRef; one line when neither."""
    known = all_scenarios()
    if text in known:
        robot, stem = text.split("/", 1)
        folder = SCENARIO_DIR / robot
        return ScenarioRef(robot=robot, name=text, path=folder / f"{stem}.yaml")
    path = Path(text)
    if path.is_file():
        return ScenarioRef(robot=robot_of_file(path), name=text, path=path)
    if _looks_like_path(text):
        raise UserError(f"{text}: no such scenario file")
    raise UserError(f"unknown scenario {text!r}; known: {', '.join(known)} (or the path of a YAML file)")
