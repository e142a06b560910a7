"""The Drake Fetch (models/fetch/generated/fetch.urdf) against its source, the gymnasium-robotics
MJCF, evaluated by MuJoCo itself: same joint values, same link poses within 1 mm / 1 mrad."""
from __future__ import annotations

import numpy as np
import pytest

from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from models.fetch.convert_fetch import ensure_fetch_urdf, mjcf_dir

mujoco = pytest.importorskip("mujoco")

JOINTS = ["torso_lift_joint", "head_pan_joint", "head_tilt_joint", "shoulder_pan_joint",
          "shoulder_lift_joint", "upperarm_roll_joint", "elbow_flex_joint", "forearm_roll_joint",
          "wrist_flex_joint", "wrist_roll_joint", "r_gripper_finger_joint", "l_gripper_finger_joint"]
BODIES = ["torso_lift_link", "head_tilt_link", "head_camera_rgb_optical_frame", "shoulder_lift_link",
          "elbow_flex_link", "wrist_roll_link", "gripper_link", "r_gripper_finger_link",
          "l_gripper_finger_link"]


@pytest.fixture(scope="module")
def models():
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(ensure_fetch_urdf()))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_origin"))
    plant.Finalize()
    mj = mujoco.MjModel.from_xml_path(str(mjcf_dir() / "reach.xml"))
    return plant, mj


def _mj_pose(mj, data, name):
    b = mj.body("robot0:" + name).id
    return RigidTransform(RotationMatrix(data.xmat[b].reshape(3, 3)), data.xpos[b].copy())


@pytest.mark.parametrize("seed", range(5))
def test_link_poses_match_mujoco_forward_kinematics_within_a_millimetre(models, seed):
    plant, mj = models
    rng = np.random.default_rng(seed)
    data = mujoco.MjData(mj)
    context = plant.CreateDefaultContext()
    for name in JOINTS:
        j = mj.joint("robot0:" + name)
        lo, hi = (j.range if mj.jnt_limited[j.id] else (-np.pi, np.pi))
        q = rng.uniform(lo, hi)
        data.qpos[mj.jnt_qposadr[j.id]] = q
        plant.GetJointByName(name).set_angle(context, q) if plant.GetJointByName(name).type_name() == "revolute" \
            else plant.GetJointByName(name).set_translation(context, q)
    yaw = rng.uniform(-np.pi, np.pi)
    plant.GetJointByName("base_yaw_joint").set_angle(context, yaw)
    mujoco.mj_kinematics(mj, data)
    X_WBase_mj = _mj_pose(mj, data, "base_link")
    X_WBase = plant.GetFrameByName("base_link").CalcPoseInWorld(context)
    for name in BODIES:
        X_BaseL_mj = X_WBase_mj.inverse() @ _mj_pose(mj, data, name)
        X_BaseL = X_WBase.inverse() @ plant.GetFrameByName(name).CalcPoseInWorld(context)
        err_p = np.linalg.norm(X_BaseL.translation() - X_BaseL_mj.translation())
        err_R = np.linalg.norm((X_BaseL.rotation().inverse() @ X_BaseL_mj.rotation()).ToAngleAxis().angle())
        assert err_p < 1e-3, f"{name}: {err_p * 1000:.3f} mm"
        assert err_R < 1e-3, f"{name}: {err_R:.2e} rad"


def test_robot_has_the_actuated_planar_base_and_all_arm_head_gripper_joints(models):
    plant, _ = models
    actuated = {plant.get_joint_actuator(a).joint().name() for a in plant.GetJointActuatorIndices()}
    assert {"base_x_joint", "base_y_joint", "base_yaw_joint", *JOINTS} == actuated
    assert plant.GetJointByName("base_x_joint").type_name() == "prismatic"
    assert plant.GetJointByName("base_yaw_joint").type_name() == "revolute"
    assert plant.GetJointByName("r_gripper_finger_joint").type_name() == "prismatic"
