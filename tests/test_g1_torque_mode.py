"""`--control torque`: the option (run and eval share it, default position), the spec's
check, and a whole torque-mode run of a scene meeting its outcome checks."""
from __future__ import annotations

import pytest

from app import build_parser
from cli.options import spec_from_args
from common.errors import UserError
from diagrams.g1.spec import G1RunSpec


@pytest.mark.parametrize("command", ["run", "eval"])
def test_control_defaults_to_position_and_takes_torque(command):
    base = [command, "g1/apply_pressure"] + (["--seeds", "6", "--out", "x.json"] if command == "eval" else [])
    name = "g1/apply_pressure"
    default = spec_from_args(build_parser().parse_args(base), name, "g1", None)
    torque = spec_from_args(build_parser().parse_args(base + ["--control", "torque"]), name, "g1", None)
    assert default.control == "position"
    assert torque.control == "torque"
    assert torque.as_dict()["control"] == "torque" and "control" not in default.as_dict()


def test_an_unknown_control_mode_is_a_one_line_error():
    with pytest.raises(UserError, match="--control must be one of position, torque") as e:
        G1RunSpec(scenario="g1/apply_pressure", control="velocity").check_options()
    assert "\n" not in str(e.value)
    with pytest.raises(SystemExit):
        build_parser().parse_args(["run", "g1/apply_pressure", "--control", "velocity"])


@pytest.mark.slow
def test_apply_pressure_in_torque_mode_meets_its_outcome_checks():
    from diagrams.g1.run import run

    result = run(G1RunSpec(scenario="g1/apply_pressure", pin_label=True, control="torque"))
    summary = result.summary
    assert summary["status"] == "ok" and summary["control"] == "torque"
    assert summary["success"], [c["reason"] for c in summary["outcomes"] if not c["passed"]]
    assert result.pipeline.diagram.HasSubsystemNamed("torque_impedance_right")
    assert not result.pipeline.diagram.HasSubsystemNamed("diff_ik")
