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
