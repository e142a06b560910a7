"""Unit tests of the G1 station's small LeafSystems, one at a time: GravityCompensation,
ParameterPins, FingerAngles and Telemetry, each built alone on a plant made here (from the
generated URDF, without the station config), inputs fixed, outputs evaluated.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from pydrake.common.value import Value
from pydrake.geometry import Box, HalfSpace
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    ContactResults,
    CoulombFriction,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from common.types import ARMS, ArmParameters, ControlParameters
from models.g1.robot import URDF, instance_position_index
from systems.g1.finger_angles import FingerAngles
from systems.g1.gravity_compensation import GravityCompensation
from systems.g1.parameter_pins import ParameterPins
from systems.g1.telemetry import Telemetry, contact_forces_by_body

PELVIS_HEIGHT = 0.793  # standing height (any height will do for these tests)
PERIOD = 0.02


def add_g1_model(plant: MultibodyPlant, *, actuators: bool):
    """The G1 from the generated URDF, pelvis welded upright; with `actuators`, one effort
    actuator per 1-DoF joint in joint order (as models/g1/robot.add_g1 adds them). The one
    place these tests depend on how the robot is built."""
    if not URDF.exists():
        pytest.skip(f"{URDF} is missing: run `make setup`")
    g1 = Parser(plant).AddModels(str(URDF))[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("pelvis", g1), RigidTransform([0, 0, PELVIS_HEIGHT]))
    if actuators:
        for index in plant.GetJointIndices(g1):
            joint = plant.get_joint(index)
            if joint.num_velocities() == 1:
                plant.AddJointActuator(f"{joint.name()}_actuator", joint, math.inf)
    return g1


@pytest.fixture(scope="module")
def robot():
    """The robot alone, continuous: the control plant's structure."""
    plant = MultibodyPlant(0.0)
    g1 = add_g1_model(plant, actuators=True)
    plant.Finalize()
    return plant, g1


@pytest.fixture(scope="module")
def world():
    """A free object added before the G1 (so the robot's positions are not the plant's), then
    the robot."""
    plant = MultibodyPlant(0.0)
    block = plant.AddRigidBody("block", plant.AddModelInstance("objects"),
                               SpatialInertia.SolidBoxWithMass(0.2, 0.05, 0.05, 0.05))
    g1 = add_g1_model(plant, actuators=False)
    plant.Finalize()
    return plant, g1, block


def bent_posture(plant, g1) -> np.ndarray:
    """Robot positions (its own ordering) with the waist and both arms bent, fingers apart."""
    context = plant.CreateDefaultContext()
    angles = {"waist_yaw_joint": 0.3, "waist_pitch_joint": 0.2, "left_shoulder_pitch_joint": -0.6,
              "left_shoulder_roll_joint": 0.4, "left_elbow_joint": 0.8, "left_wrist_pitch_joint": 0.3,
              "right_shoulder_pitch_joint": -0.9, "right_shoulder_roll_joint": -0.3, "right_elbow_joint": 0.5,
              "right_wrist_roll_joint": 0.4, "left_finger_a_joint": 0.11, "left_finger_b_joint": 0.33,
              "right_finger_a_joint": 0.22, "right_finger_b_joint": 0.44}
    for name, angle in angles.items():
        plant.GetJointByName(name, g1).set_angle(context, angle)
    return plant.GetPositions(context, g1)


def actuator_order(plant, g1) -> list[int]:
    """As the station computes it: the robot position index driven by each actuator."""
    return [instance_position_index(plant, g1, plant.get_joint_actuator(a).joint())
            for a in plant.GetJointActuatorIndices(g1)]


# -- GravityCompensation -------------------------------------------------------------------
def make_gravity(robot, q):
    plant, g1 = robot
    system = GravityCompensation(control_plant=plant, actuator_order=actuator_order(plant, g1), period=PERIOD)
    context = system.CreateDefaultContext()
    system.GetInputPort("robot_state").FixValue(context, np.concatenate([q, np.zeros(plant.num_velocities())]))
    return system, context, Simulator(system, context)


def test_gravity_compensation_after_initialization_is_minus_gravity_in_actuator_order(robot):
    plant, g1 = robot
    q = bent_posture(plant, g1)
    system, context, simulator = make_gravity(robot, q)
    simulator.Initialize()  # the initialization event samples the posture
    u = system.GetOutputPort("actuation").Eval(context)
    ref = plant.CreateDefaultContext()
    plant.SetPositions(ref, q)
    tau_g = plant.CalcGravityGeneralizedForces(ref)
    actuators = [plant.get_joint_actuator(a) for a in plant.GetJointActuatorIndices(g1)]
    assert len(u) == len(actuators) == 21
    for k, actuator in enumerate(actuators):
        assert u[k] == pytest.approx(-tau_g[actuator.joint().velocity_start()], abs=1e-9), actuator.name()
    # The order matters: joint order is not position order on the G1 (the fingers sit between the arms).
    assert actuator_order(plant, g1) != sorted(actuator_order(plant, g1))
    assert np.max(np.abs(u)) > 1.0


def test_gravity_compensation_holds_the_robot_still(robot):
    plant, g1 = robot
    q = bent_posture(plant, g1)
    system, context, simulator = make_gravity(robot, q)
    simulator.Initialize()
    u = system.GetOutputPort("actuation").Eval(context)
    ref = plant.CreateDefaultContext()
    plant.SetPositions(ref, q)
    plant.get_actuation_input_port().FixValue(ref, u)
    derivatives = plant.AllocateTimeDerivatives()
    plant.CalcTimeDerivatives(ref, derivatives)
    vdot = derivatives.get_vector().CopyToVector()[plant.num_positions():]
    np.testing.assert_allclose(vdot, 0.0, atol=1e-7)


def test_gravity_compensation_is_zero_for_the_waist_yaw_about_the_vertical(robot):
    plant, g1 = robot
    system, context, simulator = make_gravity(robot, bent_posture(plant, g1))
    simulator.Initialize()
    u = system.GetOutputPort("actuation").Eval(context)
    k = [plant.get_joint_actuator(a).joint().name() for a in plant.GetJointActuatorIndices(g1)].index("waist_yaw_joint")
    assert u[k] == pytest.approx(0.0, abs=1e-9)
    # ... while the waist pitch holds up the whole upper body.
    k = [plant.get_joint_actuator(a).joint().name()
         for a in plant.GetJointActuatorIndices(g1)].index("waist_pitch_joint")
    assert abs(u[k]) > 1.0


def test_gravity_compensation_is_sampled_at_its_period_and_held_between_samples(robot):
    plant, g1 = robot
    n = plant.num_positions()
    q1 = np.zeros(n)
    q2 = bent_posture(plant, g1)
    q3 = 0.5 * q2
    system, context, simulator = make_gravity(robot, q1)
    port = system.GetInputPort("robot_state")
    actuation = system.GetOutputPort("actuation")
    simulator.Initialize()
    np.testing.assert_allclose(actuation.Eval(context), system.torques(q1))
    port.FixValue(context, np.concatenate([q2, np.zeros(n)]))
    np.testing.assert_allclose(actuation.Eval(context), system.torques(q1))  # held
    simulator.AdvanceTo(0.5 * PERIOD)  # the sample at t = 0
    np.testing.assert_allclose(actuation.Eval(context), system.torques(q2))
    port.FixValue(context, np.concatenate([q3, np.zeros(n)]))
    simulator.AdvanceTo(0.9 * PERIOD)
    np.testing.assert_allclose(actuation.Eval(context), system.torques(q2))
    simulator.AdvanceTo(1.1 * PERIOD)
    np.testing.assert_allclose(actuation.Eval(context), system.torques(q3))
    assert not np.allclose(system.torques(q2), system.torques(q3))


# -- ParameterPins -------------------------------------------------------------------------
def _retrieved():
    return ControlParameters(left=ArmParameters(K=(3.0, 4.0, 5.0), D=(2.0, 2.0, 2.0), gripper_angle=0.2),
                             right=ArmParameters(K=(6.0, 6.0, 6.0), D=(1.0, 1.5, 2.0), gripper_angle=0.35),
                             impedance_id="imp-7", gripper_id="grip-3", impedance_score=0.9, note="retrieved")


def _fixed_gains(p: ControlParameters) -> ControlParameters:
    """A baseline: fixed gains on both arms, the retrieved gripper angles."""
    def pin(arm):
        return replace(arm, K=(10.0, 10.0, 10.0), D=(3.0, 3.0, 3.0))

    return replace(p, left=pin(p.left), right=pin(p.right), note=p.note + "; gains pinned")


def make_pins(pins):
    system = ParameterPins(pins=pins, model_value=_retrieved())
    context = system.CreateDefaultContext()
    return system, context


def test_parameter_pins_apply_the_override_function_to_their_input():
    system, context = make_pins(_fixed_gains)
    system.GetInputPort("control_parameters").FixValue(context, Value(_retrieved()))
    p = system.GetOutputPort("control_parameters").Eval(context)
    assert p.left == ArmParameters(K=(10.0, 10.0, 10.0), D=(3.0, 3.0, 3.0), gripper_angle=0.2)
    assert p.right == ArmParameters(K=(10.0, 10.0, 10.0), D=(3.0, 3.0, 3.0), gripper_angle=0.35)
    assert p.impedance_id == "imp-7" and p.gripper_id == "grip-3" and p.note == "retrieved; gains pinned"


def test_parameter_pins_follow_a_new_input():
    system, context = make_pins(_fixed_gains)
    port = system.GetInputPort("control_parameters")
    port.FixValue(context, Value(_retrieved()))
    assert system.GetOutputPort("control_parameters").Eval(context).left.gripper_angle == 0.2
    changed = replace(_retrieved(), left=replace(_retrieved().left, gripper_angle=0.05), abstained=True)
    port.FixValue(context, Value(changed))
    p = system.GetOutputPort("control_parameters").Eval(context)
    assert p.left.gripper_angle == 0.05 and p.abstained and p.left.K == (10.0, 10.0, 10.0)


def test_parameter_pins_with_the_identity_pass_the_parameters_through():
    system, context = make_pins(lambda p: p)
    system.GetInputPort("control_parameters").FixValue(context, Value(_retrieved()))
    assert system.GetOutputPort("control_parameters").Eval(context) == _retrieved()


# -- FingerAngles --------------------------------------------------------------------------
def test_finger_angles_pick_finger_a_of_each_hand_from_the_robot_state(world):
    plant, g1, _ = world
    system = FingerAngles(plant=plant, g1=g1)
    context = system.CreateDefaultContext()
    q = bent_posture(plant, g1)  # finger a: left 0.11, right 0.22; finger b: 0.33, 0.44
    v = np.arange(1.0, plant.num_velocities(g1) + 1.0)
    system.GetInputPort("robot_state").FixValue(context, np.concatenate([q, v]))
    np.testing.assert_allclose(system.GetOutputPort("finger_angles").Eval(context), [0.11, 0.22])


# -- Telemetry -----------------------------------------------------------------------------
def hand_setup(plant, g1):
    """Hand bodies (palm and fingers) and the hand frame H given on the palm (a non-trivial
    X_BH), as the station passes them."""
    context = plant.CreateDefaultContext()
    bodies, frames = {}, {}
    for side in ARMS:
        palm = plant.GetBodyByName(f"{side}_gripper_palm", g1)
        bodies[side] = [palm] + [plant.GetBodyByName(f"{side}_finger_{f}", g1) for f in "ab"]
        frames[side] = (palm, plant.CalcRelativeTransform(context, palm.body_frame(),
                                                          plant.GetFrameByName(f"{side}_hand", g1)))
    return bodies, frames


def fix_telemetry_inputs(system, context, *, poses, contacts, fingers=(0.1, 0.2)):
    system.GetInputPort("body_poses").FixValue(context, Value(poses))
    system.GetInputPort("contact_results").FixValue(context, Value(contacts))
    system.GetInputPort("gripper_state").FixValue(context, list(fingers))
    for k, side in enumerate(ARMS):
        system.GetInputPort(f"X_WD_{side}").FixValue(context, Value(RigidTransform([0.3, 0.1 + k, 0.9])))
        system.GetInputPort(f"X_WC_{side}").FixValue(context, Value(RigidTransform([0.31, 0.12 + k, 0.88])))
        system.GetInputPort(f"F_virtual_{side}").FixValue(context, [1.0 + k, 2.0, 3.0])
        system.GetInputPort(f"F_est_{side}").FixValue(context, [-1.0, -2.0 - k, -3.0])


def test_telemetry_columns_name_each_arm_then_each_object(world):
    plant, g1, block = world
    bodies, frames = hand_setup(plant, g1)
    system = Telemetry(plant=plant, hand_bodies=bodies, hand_frames=frames, objects={"block": block})
    def per_arm(s):
        return ([f"{s}_{k}_{a}" for k in ("des", "cmd", "act") for a in "xyz"]
                + [f"{s}_f_hand_{a}" for a in "xyz"] + [f"{s}_finger", f"{s}_f_hand_peak"]
                + [f"{s}_f_virtual_{a}" for a in "xyz"] + [f"{s}_f_est_{a}" for a in "xyz"])

    expected = per_arm("left") + per_arm("right") + ["block_force", "block_force_peak", "block_x", "block_y",
                                                     "block_z", "block_tilt"]
    assert system.columns() == expected
    assert system.GetOutputPort("telemetry").size() == len(expected) == 46


def test_telemetry_values_for_a_known_pose_without_contact(world):
    plant, g1, block = world
    bodies, frames = hand_setup(plant, g1)
    system = Telemetry(plant=plant, hand_bodies=bodies, hand_frames=frames, objects={"block": block})
    context = system.CreateDefaultContext()
    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, g1, bent_posture(plant, g1))
    roll, pitch = 0.3, 0.4
    plant.SetFreeBodyPose(plant_context, block, RigidTransform(RollPitchYaw(roll, pitch, 1.0), [0.45, -0.1, 0.8]))
    poses = plant.get_body_poses_output_port().Eval(plant_context)
    fix_telemetry_inputs(system, context, poses=list(poses), contacts=ContactResults())
    row = dict(zip(system.columns(), system.GetOutputPort("telemetry").Eval(context)))
    for k, side in enumerate(ARMS):
        def get(name, side=side):
            return np.array([row[f"{side}_{name}_{a}"] for a in "xyz"])

        np.testing.assert_allclose(get("des"), [0.3, 0.1 + k, 0.9])
        np.testing.assert_allclose(get("cmd"), [0.31, 0.12 + k, 0.88])
        X_WH = plant.GetFrameByName(f"{side}_hand", g1).CalcPoseInWorld(plant_context)
        np.testing.assert_allclose(get("act"), X_WH.translation(), atol=1e-12)
        np.testing.assert_array_equal(get("f_hand"), 0.0)
        assert row[f"{side}_finger"] == (0.1, 0.2)[k]
        np.testing.assert_allclose(get("f_virtual"), [1.0 + k, 2.0, 3.0])
        np.testing.assert_allclose(get("f_est"), [-1.0, -2.0 - k, -3.0])
    # The bent arms' hands are not where they are at q = 0 (the act columns follow the posture).
    p_W_hand = plant.GetFrameByName("left_hand", g1).CalcPoseInWorld(plant.CreateDefaultContext()).translation()
    assert np.linalg.norm(np.array([row[f"left_act_{a}"] for a in "xyz"]) - p_W_hand) > 0.05
    assert row["block_force"] == 0.0
    np.testing.assert_allclose([row["block_x"], row["block_y"], row["block_z"]], [0.45, -0.1, 0.8])
    # The object's z axis is tilted from the world's by acos(cos(roll) cos(pitch)); yaw does not tilt.
    assert row["block_tilt"] == pytest.approx(math.degrees(math.acos(math.cos(roll) * math.cos(pitch))))


@pytest.fixture(scope="module")
def pressed_block():
    """A toy scene with real point contacts: a block on the ground, a 'left palm' pressing
    on it from above, a 'right palm' in the air. The block is 2 mm into the ground, the palm
    1 mm into the block (so the ground's contact on the block is the larger one)."""
    builder = DiagramBuilder()
    # Continuous: its contact results are those of the context's state (a discrete plant's
    # come from its last step, none before the first).
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.0, contact_model="point"), builder)
    friction = CoulombFriction(1.0, 1.0)
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform(), HalfSpace(), "ground", friction)
    instance = plant.AddModelInstance("toy")
    bodies = {}
    for name, size, mass in (("block", (0.1, 0.1, 0.1), 1.0), ("left_palm", (0.06, 0.06, 0.02), 0.5),
                             ("right_palm", (0.06, 0.06, 0.02), 0.5)):
        body = plant.AddRigidBody(name, instance, SpatialInertia.SolidBoxWithMass(mass, *size))
        plant.RegisterCollisionGeometry(body, RigidTransform(), Box(*size), name, friction)
        bodies[name] = body
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetFreeBodyPose(plant_context, bodies["block"], RigidTransform([0.0, 0.0, 0.048]))
    plant.SetFreeBodyPose(plant_context, bodies["left_palm"], RigidTransform([0.0, 0.0, 0.097 + 0.01]))
    plant.SetFreeBodyPose(plant_context, bodies["right_palm"], RigidTransform([1.0, 0.0, 0.5]))
    contacts = plant.get_contact_results_output_port().Eval(plant_context)
    poses = list(plant.get_body_poses_output_port().Eval(plant_context))
    return plant, bodies, contacts, poses


def test_contact_forces_by_body_are_equal_and_opposite_with_the_peak_single_contact(pressed_block):
    _, bodies, contacts, _ = pressed_block
    assert contacts.num_point_pair_contacts() == 2 and contacts.num_hydroelastic_contacts() == 0
    net, peak = contact_forces_by_body(contacts, {})
    world, block, palm = 0, int(bodies["block"].index()), int(bodies["left_palm"].index())
    assert set(net) == {world, block, palm}  # the right palm touches nothing
    np.testing.assert_allclose(net[world] + net[block] + net[palm], 0.0, atol=1e-9)
    assert net[palm][2] > 0 and net[world][2] < 0  # the block pushes the palm up and the ground down
    np.testing.assert_allclose(net[palm][:2], 0.0, atol=1e-9)
    # World and palm each have one contact (with the block): peak = |net| there, and the
    # block's peak is the larger of its two contacts, more than its net force.
    assert peak[palm] == pytest.approx(np.linalg.norm(net[palm]))
    assert peak[world] == pytest.approx(np.linalg.norm(net[world]))
    assert peak[world] > peak[palm]
    assert peak[block] == pytest.approx(max(peak[world], peak[palm]))
    assert peak[block] > np.linalg.norm(net[block])


def test_telemetry_reports_the_contact_force_on_the_hand_and_the_peak_on_the_object(pressed_block):
    plant, bodies, contacts, poses = pressed_block
    system = Telemetry(plant=plant, hand_bodies={"left": [bodies["left_palm"]], "right": [bodies["right_palm"]]},
                       hand_frames={s: (bodies[f"{s}_palm"], RigidTransform([0.0, 0.0, -0.01])) for s in ARMS},
                       objects={"block": bodies["block"]})
    context = system.CreateDefaultContext()
    fix_telemetry_inputs(system, context, poses=poses, contacts=contacts)
    row = dict(zip(system.columns(), system.GetOutputPort("telemetry").Eval(context)))
    net, peak = contact_forces_by_body(contacts, {})
    f_left = np.array([row[f"left_f_hand_{a}"] for a in "xyz"])
    np.testing.assert_allclose(f_left, net[int(bodies["left_palm"].index())])
    assert f_left[2] > 0
    np.testing.assert_array_equal([row[f"right_f_hand_{a}"] for a in "xyz"], 0.0)
    assert row["block_force"] == pytest.approx(peak[int(bodies["block"].index())]) and row["block_force"] > f_left[2]
    np.testing.assert_allclose([row[f"left_act_{a}"] for a in "xyz"], [0.0, 0.0, 0.097])  # the palm's underside
    np.testing.assert_allclose([row["block_x"], row["block_y"], row["block_z"], row["block_tilt"]], [0, 0, 0.048, 0],
                               atol=1e-12)
