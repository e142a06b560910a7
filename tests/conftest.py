"""Fixtures shared by several test files: the Fetch's robot-only control plant and its
kinematics (tests/test_fetch_skill_systems.py, tests/test_fetch_decision_systems.py)."""
import pytest

from models.fetch.robot import FetchKinematics, make_control_plant


@pytest.fixture(scope="module")
def control_plant():
    return make_control_plant()


@pytest.fixture(scope="module")
def kin(control_plant):
    return FetchKinematics(plant=control_plant)
