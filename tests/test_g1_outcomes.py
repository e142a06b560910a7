"""Outcome checks and control metrics on synthetic time series, and the pinning flags."""
import math

import numpy as np
import pytest

from common.errors import UserError
from common.types import ArmParameters, ControlParameters
from diagrams.g1.spec import parse_pins
from scenarios.g1.outcomes import check_outcome, control_metrics
from scenarios.g1.schema import OutcomeCheck

T = np.arange(0.0, 6.0, 0.04)


def series(**cols):
    names = ["time"] + list(cols)
    rows = np.column_stack([T] + [np.broadcast_to(np.asarray(v, float), T.shape) for v in cols.values()])
    return names, rows


def hand(fz, side="right"):
    return {f"{side}_f_hand_x": 0.0, f"{side}_f_hand_y": 0.0, f"{side}_f_hand_z": fz}


def test_contact_kept_passes_with_steady_contact_and_fails_when_lost():
    check = OutcomeCheck(kind="contact_kept", arm="right", window=[1.0, 5.0], fraction=0.9, max=15.0)
    assert check_outcome(check, *series(**hand(3.0)))["passed"]
    lost = np.where((T > 2) & (T < 4), 0.0, 3.0)
    result = check_outcome(check, *series(**hand(lost)))
    assert not result["passed"] and "lost contact" in result["reason"]


def test_contact_kept_fails_when_pressing_too_hard():
    check = OutcomeCheck(kind="contact_kept", arm="right", window=[1.0, 5.0], fraction=0.9, max=15.0)
    result = check_outcome(check, *series(**hand(20.0)))
    assert not result["passed"] and "too hard" in result["reason"]


def test_force_band_counts_samples_inside_the_band():
    check = OutcomeCheck(kind="force_band", arm="right", window=[0, 6], min=2.0, max=10.0, fraction=0.8)
    assert check_outcome(check, *series(**hand(5.0)))["passed"]
    assert not check_outcome(check, *series(**hand(1.0)))["passed"]


def test_max_force_reports_a_crushed_object():
    check = OutcomeCheck(kind="max_force", object="egg", max=25.0)
    cols = dict(egg_force=np.where(T > 3, 30.0, 1.0), egg_x=0, egg_y=0, egg_z=0.8, egg_tilt=0)
    result = check_outcome(check, *series(**cols))
    assert not result["passed"] and "crushed" in result["reason"] and result["value"] == pytest.approx(30.0)


def test_lifted_needs_height_and_a_steady_hold():
    check = OutcomeCheck(kind="lifted", object="block", height=0.10, hold=2.0, max_slip=0.01)
    z = 0.8 + np.clip(T - 1.0, 0, 0.12)
    base = dict(block_force=1.0, block_x=0, block_y=0, block_tilt=0)
    assert check_outcome(check, *series(block_z=z, **base))["passed"]
    dropped = np.where(T > 3.0, 0.8, z)
    result = check_outcome(check, *series(block_z=dropped, **base))
    assert not result["passed"]


def test_placed_checks_zone_distance_and_tilt():
    check = OutcomeCheck(kind="placed", object="egg", zone="plate", radius=0.05, max_tilt_deg=20)
    cols = dict(egg_force=0, egg_x=0.41, egg_y=0.0, egg_z=0.8, egg_tilt=90.0,
                plate_force=0, plate_x=0.40, plate_y=0.0, plate_z=0.78, plate_tilt=0)
    assert check_outcome(check, *series(**cols))["passed"]
    cols["egg_x"] = 0.50
    assert "from its zone" in check_outcome(check, *series(**cols))["reason"]
    cols["egg_x"], cols["egg_tilt"] = 0.41, np.where(T > 3, 10.0, 90.0)
    assert "not upright" in check_outcome(check, *series(**cols))["reason"]


def test_control_metrics_correlation_of_virtual_and_true_force():
    f = np.sin(T)
    cols = {"right_des_z": 0.8, "right_act_z": 0.79, "right_f_virtual_z": f, "right_f_hand_z": 2 * f + 0.1}
    m = control_metrics(*series(**cols), "right")
    assert m["force_correlation"] == pytest.approx(1.0)
    assert m["mean_abs_z_err"] == pytest.approx(0.01) and m["max_virtual_force"] == pytest.approx(1.0, abs=1e-3)


def test_control_metrics_correlation_is_nan_without_force():
    cols = {"right_des_z": 0.8, "right_act_z": 0.8, "right_f_virtual_z": 0.0, "right_f_hand_z": 0.0}
    assert math.isnan(control_metrics(*series(**cols), "right")["force_correlation"])


BASE = ControlParameters(left=ArmParameters(K=(3, 3, 3), D=(2, 2, 2), gripper_angle=0.3),
                         right=ArmParameters(K=(3, 3, 3), D=(2, 2, 2), gripper_angle=0.3))


def test_gains_flag_sets_one_arm_or_both():
    p = parse_pins(["right:2,1"], ["left:0.1"], BASE)
    assert p.right.K == (2.0, 2.0, 2.0) and p.right.D == (1.0, 1.0, 1.0) and p.left.K == (3, 3, 3)
    assert p.left.gripper_angle == pytest.approx(0.1)
    both = parse_pins(["4/4/6,1.5"], None, BASE)
    assert both.left.K == (4.0, 4.0, 6.0) and both.right.D == (1.5, 1.5, 1.5)


@pytest.mark.parametrize("flag", ["right:-1,1", "nan,1", "1e6,1", "2", "middle:2,1", "a,b"])
def test_bad_gains_flag_gives_one_line_error(flag):
    with pytest.raises(UserError) as e:
        parse_pins([flag], None, BASE)
    assert "\n" not in str(e.value) and "--gains" in str(e.value)


def test_gripper_angle_outside_finger_limits_is_rejected():
    with pytest.raises(UserError, match="gripper angle"):
        parse_pins(None, ["right:1.2"], BASE)
