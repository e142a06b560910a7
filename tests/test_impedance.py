"""CartesianImpedance alone: inputs fixed, stepped by a Simulator (or one forced update).

After `Simulator.AdvanceTo(k h)` the periodic updates at 0, h, ..., (k−1) h have run (the
one at k h runs at the start of the next advance), so the state holds e(k h).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import Simulator

from common.envelope import D_MAX, K_MAX
from common.errors import UserError
from common.types import ArmParameters, ControlParameters
from systems.g1.impedance import (
    PAPER_CONTROL_ROWS,
    PERIOD_S,
    CartesianImpedance,
    damping_ratio,
    discretize_zoh,
    paper_to_si,
    validate_gains,
)

X_WD = RigidTransform(RollPitchYaw(0.3, -0.2, 1.1), [0.35, -0.2, 0.9])


def params(K, D, *, arm="right", other=((1.0, 1.0, 1.0), (1.0, 1.0, 1.0))):
    """ControlParameters with `K`, `D` on `arm` and harmless gains on the other arm."""
    mine = ArmParameters(K=tuple(K), D=tuple(D), gripper_angle=0.0)
    theirs = ArmParameters(K=other[0], D=other[1], gripper_angle=0.0)
    return ControlParameters(**{arm: mine, ("left" if arm == "right" else "right"): theirs})


def make(K, D, *, F_ext=(0.0, 0.0, 0.0), X=X_WD, arm="right", **kwargs):
    system = CartesianImpedance(arm=arm, **kwargs)
    context = system.CreateDefaultContext()
    system.get_control_parameters_input_port().FixValue(context, params(K, D, arm=arm))
    system.get_X_WD_input_port().FixValue(context, X)
    system.get_F_ext_input_port().FixValue(context, np.asarray(F_ext, dtype=float))
    return system, context, Simulator(system, context)


def analytic_step(t, *, K, D, M, F0):
    """e(t), ė(t) of M ë + D ė + K e = F0 from rest, closed form per damping regime."""
    e_ss = F0 / K
    wn = math.sqrt(K / M)
    zeta = D / (2.0 * math.sqrt(K * M))
    if zeta < 1.0 - 1e-9:
        wd = wn * math.sqrt(1.0 - zeta ** 2)
        decay = np.exp(-zeta * wn * t)
        e = e_ss * (1.0 - decay * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t)))
        e_dot = e_ss * decay * wn ** 2 / wd * np.sin(wd * t)
    elif zeta <= 1.0 + 1e-9:
        decay = np.exp(-wn * t)
        e = e_ss * (1.0 - decay * (1.0 + wn * t))
        e_dot = e_ss * wn ** 2 * t * decay
    else:
        root = math.sqrt(zeta ** 2 - 1.0)
        s1, s2 = -wn * (zeta - root), -wn * (zeta + root)
        e = e_ss * (1.0 + (s2 * np.exp(s1 * t) - s1 * np.exp(s2 * t)) / (s1 - s2))
        e_dot = e_ss * s1 * s2 * (np.exp(s1 * t) - np.exp(s2 * t)) / (s1 - s2)
    return e, e_dot


# Paper-scale gains with ζ = D / sqrt(K) (default mapping, 1 kg): x under-damped (ζ = 0.25),
# y critically damped (ζ = 1), z over-damped (ζ = 3).
K_STEP = (4.0, 4.0, 1.0)
D_STEP = (0.5, 2.0, 3.0)


@pytest.mark.parametrize("mass", [1.0, 2.5])
def test_step_response_matches_analytic_mass_spring_damper(mass):
    F0 = np.array([2.0, -3.0, 1.5])
    system, context, simulator = make(K_STEP, D_STEP, F_ext=F0, virtual_mass=mass)
    K_si, D_si = paper_to_si(K_STEP, D_STEP)
    zeta = damping_ratio(K_si, D_si, mass)
    assert zeta[0] < 1.0 and zeta[1] == pytest.approx(1.0 / math.sqrt(mass)) and zeta[2] > 1.0

    peak = np.zeros(3)  # largest |e| / |e_ss| seen
    for k in range(1, 51):  # one second
        simulator.AdvanceTo(k * PERIOD_S)
        e = system.get_e_output_port().Eval(context)
        peak = np.maximum(peak, e / (F0 / K_si))
        e_dot = system.get_e_dot_output_port().Eval(context)
        for axis in range(3):
            e_ref, e_dot_ref = analytic_step(k * PERIOD_S, K=K_si[axis], D=D_si[axis], M=mass, F0=F0[axis])
            assert e[axis] == pytest.approx(e_ref, abs=1e-12, rel=1e-9)
            assert e_dot[axis] == pytest.approx(e_dot_ref, abs=1e-11, rel=1e-9)
        np.testing.assert_allclose(system.get_virtual_force_output_port().Eval(context),
                                   K_si * e + D_si * e_dot, rtol=1e-12, atol=1e-12)
        X_WC = system.get_X_WC_output_port().Eval(context)
        np.testing.assert_allclose(X_WC.translation(), X_WD.translation() + e, atol=1e-12)
    # The regimes really are there: exactly the under-damped axes overshoot.
    assert np.all((peak > 1.0 + 1e-3) == (zeta < 1.0))


def test_at_rest_without_disturbance_virtual_force_is_zero():
    system, context, simulator = make((5.0, 5.0, 5.0), (3.0, 3.0, 3.0))
    simulator.AdvanceTo(2.0)
    assert np.all(system.get_virtual_force_output_port().Eval(context) == 0.0)
    X_WC = system.get_X_WC_output_port().Eval(context)
    np.testing.assert_allclose(X_WC.GetAsMatrix4(), X_WD.GetAsMatrix4(), atol=1e-15)


def test_disturbance_removed_virtual_force_decays_to_zero():
    system, context, simulator = make((3.0, 3.0, 3.0), (2.0, 2.0, 2.0), F_ext=(0.0, 0.0, -8.0))
    simulator.AdvanceTo(1.0)
    assert system.get_virtual_force_output_port().Eval(context)[2] == pytest.approx(-8.0, rel=1e-3)
    system.get_F_ext_input_port().FixValue(context, np.zeros(3))
    simulator.AdvanceTo(3.0)
    assert np.abs(system.get_virtual_force_output_port().Eval(context)).max() < 1e-6


def test_moving_desired_pose_does_not_excite_the_law():
    """ė is relative to the desired trajectory: x_d is given per step, never differentiated."""
    system, context, simulator = make((2.0, 2.0, 2.0), (1.0, 1.0, 1.0))
    for k in range(1, 30):
        X = RigidTransform(RotationMatrix.MakeZRotation(0.1 * k), [0.05 * k, 0.0, 0.9 - 0.01 * k])
        system.get_X_WD_input_port().FixValue(context, X)
        simulator.AdvanceTo(k * PERIOD_S + PERIOD_S / 2)  # runs the update at k h with X
        assert np.all(system.get_e_output_port().Eval(context) == 0.0)
        assert np.all(system.get_virtual_force_output_port().Eval(context) == 0.0)
        np.testing.assert_allclose(system.get_X_WC_output_port().Eval(context).GetAsMatrix4(),
                                   X.GetAsMatrix4(), atol=1e-12)


def test_compliant_rotation_is_the_desired_rotation_under_force():
    system, context, simulator = make((2.0, 2.0, 2.0), (1.0, 1.0, 1.0), F_ext=(5.0, -5.0, 5.0))
    simulator.AdvanceTo(0.5)
    X_WC = system.get_X_WC_output_port().Eval(context)
    assert np.linalg.norm(X_WC.translation() - X_WD.translation()) > 0.01
    np.testing.assert_allclose(X_WC.rotation().matrix(), X_WD.rotation().matrix(), atol=1e-12)


def test_equal_displacement_stiffer_gains_give_larger_virtual_force():
    """What the paper reads off its plots: at the same displacement (geometry, e.g. a hand
    held against a surface), stiffer gains mean a larger virtual force, F = K e (ė = 0)."""
    displacement = np.array([0.0, 0.0, -0.02])
    forces = []
    for Kz in (2.0, 4.0, 6.0):
        system, context, _ = make((Kz, Kz, Kz), (1.5, 1.5, 1.5))
        update = system.AllocateDiscreteVariables()
        system.CalcForcedDiscreteVariableUpdate(context, update)  # latches the gains
        context.SetDiscreteState(update)
        context.SetDiscreteState(0, displacement)  # group 0: e
        forces.append(system.get_virtual_force_output_port().Eval(context)[2])
        K_si, _ = paper_to_si((Kz,) * 3, (1.5,) * 3)
        assert forces[-1] == pytest.approx(K_si[2] * displacement[2])
    assert abs(forces[0]) < abs(forces[1]) < abs(forces[2])


def test_same_external_force_stiffer_gains_settle_closer_at_equal_force():
    """The other reading, under the same F_ext: the steady state is K e = F_ext, so stiffer
    gains yield less displacement and the same virtual force (= F_ext)."""
    F = np.array([0.0, 0.0, 6.0])
    settled = {}
    for Kz in (2.0, 6.0):
        system, context, simulator = make((Kz, Kz, Kz), (2.0, 2.0, 2.0), F_ext=F)
        simulator.AdvanceTo(3.0)
        settled[Kz] = (system.get_e_output_port().Eval(context)[2],
                       system.get_virtual_force_output_port().Eval(context)[2])
    assert settled[6.0][0] == pytest.approx(settled[2.0][0] / 3.0, rel=1e-6)
    assert settled[2.0][1] == pytest.approx(6.0, rel=1e-6)
    assert settled[6.0][1] == pytest.approx(6.0, rel=1e-6)


def test_gains_changed_at_run_time_take_effect_at_the_next_update():
    F = np.array([3.0, 0.0, 0.0])
    system, context, simulator = make((2.0, 2.0, 2.0), (2.0, 2.0, 2.0), F_ext=F)
    simulator.AdvanceTo(3.0)
    assert system.get_e_output_port().Eval(context)[0] == pytest.approx(3.0 / 200.0, rel=1e-6)
    system.get_control_parameters_input_port().FixValue(context, params((6.0,) * 3, (3.0,) * 3))
    simulator.AdvanceTo(6.0)
    assert system.get_e_output_port().Eval(context)[0] == pytest.approx(3.0 / 600.0, rel=1e-6)
    np.testing.assert_allclose(system.get_gains_si_output_port().Eval(context),
                               [600.0] * 3 + [60.0] * 3)


def test_each_arm_reads_its_own_gains():
    both = ControlParameters(left=ArmParameters(K=(2.0,) * 3, D=(1.0,) * 3, gripper_angle=0.0),
                             right=ArmParameters(K=(6.0,) * 3, D=(1.5,) * 3, gripper_angle=0.0))
    for arm, K_si in (("left", 200.0), ("right", 600.0)):
        system = CartesianImpedance(arm=arm)
        context = system.CreateDefaultContext()
        system.get_control_parameters_input_port().FixValue(context, both)
        system.get_X_WD_input_port().FixValue(context, X_WD)
        system.get_F_ext_input_port().FixValue(context, np.zeros(3))
        Simulator(system, context).AdvanceTo(0.0)
        assert system.get_gains_si_output_port().Eval(context)[0] == K_si
        assert system.get_name() == f"impedance_{arm}"


def test_discretisation_is_stable_over_the_whole_envelope():
    K_MIN = D_MIN = 1e-3
    for K in (K_MIN, 1.0, K_MAX):
        for D in (D_MIN, 1.0, D_MAX):
            K_si, D_si = paper_to_si((K,) * 3, (D,) * 3)
            A_d, _ = discretize_zoh(K_si, D_si, 1.0, PERIOD_S)
            assert np.abs(np.linalg.eigvals(A_d)).max() < 1.0, (K, D)


def test_paper_rows_map_to_reasonable_damping_and_keep_their_order():
    rows = list(PAPER_CONTROL_ROWS.values())
    K_si, D_si = paper_to_si([k for k, _ in rows], [d for _, d in rows])
    zeta = damping_ratio(K_si, D_si, 1.0)
    assert np.all((zeta > 0.6) & (zeta < 1.4))
    np.testing.assert_allclose(zeta, [d / math.sqrt(k) for k, d in rows])
    assert np.argsort(K_si, kind="stable").tolist() == np.argsort([k for k, _ in rows], kind="stable").tolist()
    assert np.argsort(D_si, kind="stable").tolist() == np.argsort([d for _, d in rows], kind="stable").tolist()


def test_outputs_have_no_direct_feedthrough():
    system = CartesianImpedance(arm="left")
    for i in range(system.num_input_ports()):
        for o in range(system.num_output_ports()):
            assert not system.HasDirectFeedthrough(i, o)


BAD_GAINS = [
    ((-1.0, 2.0, 2.0), (1.0, 1.0, 1.0), "Kx=-1.0"),
    ((2.0, 0.0, 2.0), (1.0, 1.0, 1.0), "Ky=0.0"),
    ((2.0, 2.0, float("nan")), (1.0, 1.0, 1.0), "Kz=nan"),
    ((2.0, 2.0, 2.0), (float("inf"), 1.0, 1.0), "Dx=inf"),
    ((2.0, 2.0, 1e6), (1.0, 1.0, 1.0), "Kz=1000000.0"),
    ((2.0, 2.0, 2.0), (1.0, 1.0, 500.0), "Dz=500.0"),
    ((2.0, 2.0), (1.0, 1.0, 1.0), "K must have 3 entries"),
    (("soft", 2.0, 2.0), (1.0, 1.0, 1.0), "K must be three numbers"),
]


@pytest.mark.parametrize("K, D, field", BAD_GAINS)
def test_bad_gains_rejected_beforehand_with_one_line_naming_the_field(K, D, field):
    with pytest.raises(UserError) as info:
        validate_gains(ArmParameters(K=K, D=D, gripper_angle=0.0), where="scenario.yaml: gains.right")
    message = str(info.value)
    assert "\n" not in message and field in message and message.startswith("scenario.yaml: gains.right")


@pytest.mark.parametrize("K, D, field", BAD_GAINS[:6])
def test_bad_gains_on_the_input_stop_the_run_with_one_line_naming_the_field(K, D, field):
    system, context, simulator = make(K, D)
    with pytest.raises(UserError) as info:
        simulator.AdvanceTo(0.1)
    message = str(info.value)
    assert "\n" not in message and field in message
    assert "impedance_right" in message and "control_parameters.right" in message


def test_bad_constructor_arguments_are_rejected():
    for kwargs in ({"arm": "middle"}, {"arm": "left", "virtual_mass": 0.0},
                   {"arm": "left", "virtual_mass": float("nan")}, {"arm": "left", "period": -0.02},
                   {"arm": "left", "k_scale": 0.0}):
        with pytest.raises(UserError):
            CartesianImpedance(**kwargs)


def test_wires_to_abstract_sources_in_a_diagram():
    """The ports accept what upstream systems emit: a ControlParameters value and a
    RigidTransform value from abstract output ports, a 3-vector force."""
    from pydrake.common.value import AbstractValue
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

    builder = DiagramBuilder()
    impedance = builder.AddSystem(CartesianImpedance(arm="left", X_WC_initial=X_WD))
    gains = builder.AddSystem(ConstantValueSource(AbstractValue.Make(params((3.0,) * 3, (2.0,) * 3, arm="left"))))
    pose = builder.AddSystem(ConstantValueSource(AbstractValue.Make(X_WD)))
    force = builder.AddSystem(ConstantVectorSource(np.array([0.0, 0.0, 3.0])))
    builder.Connect(gains.get_output_port(), impedance.GetInputPort("control_parameters"))
    builder.Connect(pose.get_output_port(), impedance.GetInputPort("X_WD"))
    builder.Connect(force.get_output_port(), impedance.GetInputPort("F_ext"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    Simulator(diagram, context).AdvanceTo(2.0)
    sub = impedance.GetMyContextFromRoot(context)
    assert impedance.GetOutputPort("virtual_force").Eval(sub)[2] == pytest.approx(3.0, rel=1e-4)
    assert impedance.GetOutputPort("X_WC").Eval(sub).translation()[2] == pytest.approx(
        X_WD.translation()[2] + 3.0 / 300.0, rel=1e-4)
