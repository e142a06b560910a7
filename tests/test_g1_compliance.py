"""The position-controlled G1 hand is as stiff as the impedance law says, and an unplanned
contact stops the arm (systems/g1/contact_reflex.py)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks.g1_stiffness import measure
from systems.g1.contact_reflex import force_limit, planned_contact_start


@pytest.mark.parametrize("K", [1.5, 6.0])  # the impedance database's K range (paper scale)
def test_the_hand_pushed_with_a_known_force_yields_with_the_retrieved_stiffness(K):
    r = measure(K, math.sqrt(K), force=5.0)
    # ΔF/Δx per axis within 20 % of K_SI (without the joint-deflection compensation the
    # joints' PD springs in series make it 0.4-0.7 K_SI).
    assert np.allclose(r["ratio"], 1.0, atol=0.2), r


def test_a_grasping_arm_expects_contact_shortly_before_its_first_close():
    assert planned_contact_start([0, 1.0, 1.7, 2.5], [0.9, 0.92, 0.86, 0.80], [2.6], grasp_lead=0.1) \
        == pytest.approx(2.5)


def test_a_tool_arm_expects_contact_from_the_segment_that_descends_to_its_lowest_waypoint():
    # follow_surface: above the board at 1.2 s, on it at 2.0 s and along it to 5.5 s.
    assert planned_contact_start([0, 1.2, 2.0, 5.5, 6.2], [0.95, 0.85, 0.815, 0.815, 0.87], [-1.0],
                                 grasp_lead=0.1) == pytest.approx(1.2)


def test_an_arm_without_a_plan_never_expects_contact():
    assert planned_contact_start([0.0], [0.9], [], grasp_lead=0.1) == math.inf


def test_the_force_limit_is_the_softest_axis_yielding_the_allowed_deviation():
    assert force_limit([4.0, 2.0, 6.0], k_si_per_unit=100.0, max_deviation=0.025, min_force=3.0) == pytest.approx(5.0)
    assert force_limit([1.0, 1.0, 1.0], k_si_per_unit=100.0, max_deviation=0.025, min_force=3.0) == pytest.approx(3.0)


@pytest.mark.slow
def test_an_unexpected_obstacle_before_a_grasp_triggers_the_reflex_and_is_not_crushed():
    from diagrams.g1.run import run
    from diagrams.g1.spec import G1RunSpec

    s = run(G1RunSpec(scenario="g1/grasp_lift", pin_label=True, perturb=("obstacle",))).summary
    assert s["reflex"] is not None and s["reflex"]["time"] < 2.5, s["reflex"]
    assert s["object_peak_forces"]["foam_obstacle"] <= 20.0


def _reflex_with_inputs(F_right, *, t, start=2.5):
    from pydrake.common.value import Value
    from pydrake.math import RigidTransform

    from common.types import ArmParameters, ControlParameters
    from systems.g1.contact_reflex import ContactReflex

    reflex = ContactReflex(contact_start={"left": math.inf, "right": start}, k_si_per_unit=100.0,
                           max_deviation=0.025, min_force=3.0, retreat=0.03, period=0.01)
    context = reflex.CreateDefaultContext()
    context.SetTime(t)
    arm = ArmParameters(K=(4.0, 4.0, 4.0), D=(1.5, 1.5, 1.5), gripper_angle=0.2)
    reflex.GetInputPort("control_parameters").FixValue(context, Value(ControlParameters(left=arm, right=arm)))
    reflex.GetInputPort("gripper_command").FixValue(context, [0.0, 0.0])
    for side in ("left", "right"):
        reflex.GetInputPort(f"X_WD_{side}").FixValue(context, Value(RigidTransform([0.4, 0.0, 0.9])))
        reflex.GetInputPort(f"X_WC_{side}").FixValue(context, Value(RigidTransform([0.4, 0.0, 0.85])))
        reflex.GetInputPort(f"F_ext_{side}").FixValue(context, F_right if side == "right" else [0.0, 0.0, 0.0])
    return reflex, context


def _update(reflex, context):
    state = reflex.AllocateDiscreteVariables()
    reflex.CalcForcedDiscreteVariableUpdate(context, state)
    context.SetDiscreteState(state.value(0))


def test_a_force_above_the_limit_before_planned_contact_holds_the_arm_back_along_the_force():
    reflex, context = _reflex_with_inputs([0.0, 0.0, 12.0], t=2.0)  # limit: 4 * 100 * 0.025 = 10 N
    _update(reflex, context)
    X = reflex.GetOutputPort("X_WD_right").Eval(context)
    # The compliant pose (z 0.85) moved 3 cm along the force (+z), not the plan's z 0.9.
    assert np.allclose(X.translation(), [0.4, 0.0, 0.88])
    event = reflex.event(context)
    assert event["arm"] == "right" and event["time"] == pytest.approx(2.0) and event["force"] == pytest.approx(12.0)
    # Latched: the plan moving on changes nothing, and the gripper stays as it was.
    from pydrake.common.value import Value
    from pydrake.math import RigidTransform
    reflex.GetInputPort("X_WD_right").FixValue(context, Value(RigidTransform([0.5, 0.0, 0.8])))
    reflex.GetInputPort("gripper_command").FixValue(context, [0.0, 1.0])
    assert np.allclose(reflex.GetOutputPort("X_WD_right").Eval(context).translation(), [0.4, 0.0, 0.88])
    assert reflex.GetOutputPort("gripper_command").Eval(context)[1] == 0.0


@pytest.mark.parametrize("F, t", [([0.0, 0.0, 8.0], 2.0),    # below the limit
                                  ([0.0, 0.0, 30.0], 2.6)])  # during the planned contact
def test_no_reflex_below_the_limit_or_during_planned_contact(F, t):
    reflex, context = _reflex_with_inputs(F, t=t)
    _update(reflex, context)
    assert reflex.event(context) is None
    assert np.allclose(reflex.GetOutputPort("X_WD_right").Eval(context).translation(), [0.4, 0.0, 0.9])
