"""The install: constraints.txt pins every direct dependency and extra at pyproject.toml's
version; the core needs none of the extras; a feature whose extra is missing fails with
one line naming it."""
import re
import sys
import tomllib

import pytest

from common.errors import UserError
from common.paths import REPO


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _pins(lines) -> dict[str, str]:
    out = {}
    for line in lines:
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            out[_norm(name)] = version.strip()
    return out


def test_constraints_pin_every_dependency_and_extra_at_the_pyproject_version():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    wanted = _pins(project["dependencies"])
    for extra in ("cluster", "test", "draw"):
        wanted |= _pins(project["optional-dependencies"][extra])
    locked = _pins((REPO / "constraints.txt").read_text().splitlines())
    for name, version in wanted.items():
        assert name in locked, f"constraints.txt lacks {name}"
        assert locked[name].split("+")[0] == version, (name, locked[name], version)
    assert "-c constraints.txt" in (REPO / "Makefile").read_text()


def test_the_core_install_has_no_test_cluster_draw_or_heavy_asset_package():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    core = set(_pins(project["dependencies"]))
    assert not core & {"ray", "pytest", "hypothesis", "pin", "pytest-timeout", "mujoco-core", "pydot",
                       "graphviz-pure", "pybullet", "gymnasium-robotics", "mujoco"}


def test_eval_ray_without_ray_names_the_cluster_extra(monkeypatch):
    from common.evaluation import ray_version

    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(UserError, match=r"pip install -e '\.\[cluster\]'"):
        ray_version()


def test_an_svg_diagram_without_the_draw_extra_names_it(monkeypatch, tmp_path):
    from cli import scenarios

    monkeypatch.setattr(scenarios.shutil, "which", lambda name: None)
    monkeypatch.setattr(scenarios.sys, "executable", str(tmp_path / "python"))
    with pytest.raises(UserError, match=r"graphviz-pure is not installed: pip install -e '\.\[draw\]'"):
        scenarios.graphviz_executable()

    class Diagram:
        def GetGraphvizString(self, max_depth):
            return "digraph { a -> b }"

    monkeypatch.setitem(sys.modules, "pydot", None)
    with pytest.raises(UserError, match=r"pydot is not installed: pip install -e '\.\[draw\]'"):
        scenarios.draw(Diagram(), tmp_path / "d.svg", depth=1)
    assert scenarios.draw(Diagram(), tmp_path / "d.dot", depth=1).read_text() == "digraph { a -> b }"


def test_the_fetch_mjcf_package_is_installed_without_its_dependencies():
    from models.fetch.convert_fetch import GYMNASIUM_ROBOTICS

    assert f"--no-deps {GYMNASIUM_ROBOTICS}" in (REPO / "Makefile").read_text()
    assert not (REPO / "models" / "fetch" / "mjcf").exists()  # upstream CC BY-NC-SA: not redistributed


def test_a_missing_fetch_mjcf_package_names_the_install_command(monkeypatch):
    import importlib.util

    from models.fetch import convert_fetch

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "gymnasium_robotics" else real(name, *a))
    with pytest.raises(UserError, match=r"pip install --no-deps gymnasium-robotics==1\.4\.2"):
        convert_fetch.mjcf_dir()
