"""The Fetch as the controllers see it: joint order, named postures, and a robot-only control
plant (same URDF, same kinematics as the robot in the world plant) for forward kinematics,
inverse kinematics and gravity compensation (FetchKinematics).
"""
from __future__ import annotations

import math

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.solvers import Solve

from models.fetch.convert_fetch import ensure_fetch_urdf

# Actuated joints in actuator (== URDF transmission) order; the plant's desired-state input
# and the robot state use this order too (one dof per joint).
JOINTS = ("base_x_joint", "base_y_joint", "base_yaw_joint", "torso_lift_joint", "head_pan_joint",
          "head_tilt_joint", "shoulder_pan_joint", "shoulder_lift_joint", "upperarm_roll_joint",
          "elbow_flex_joint", "forearm_roll_joint", "wrist_flex_joint", "wrist_roll_joint",
          "r_gripper_finger_joint", "l_gripper_finger_joint")



BASE = JOINTS[0:3]



HEAD = JOINTS[4:6]



ARM8 = (JOINTS[3],) + JOINTS[6:13]  # torso + 7 arm joints



FINGERS = JOINTS[13:15]



CONTINUOUS = ("upperarm_roll_joint", "forearm_roll_joint", "wrist_roll_joint")



TOOL_FRAME = "grip_frame"



CAMERA_BODY = "head_camera_rgb_optical_frame"



# Named postures of torso + 7 arm joints (ARM8 order).
# TUCK: Fetch's standard tuck (arm folded inside the base footprint, out of the camera view);
# used for the scene-frame renders only: joint moves out of it sweep the forearm low in front.
TUCK = (0.30, 1.32, 1.40, -0.20, 1.72, 0.0, 1.66, 0.0)



# CARRY: the arm's rest and carry posture: tool beside the head on the right, gripper down,
# every link within 0.40 m of the base axis (the planner's inflation radius); it covers the
# right edge of the head camera's view. Joint moves from it to any pre-grasp stay above the
# target height. (Solved once by IK for the tool at (0.10, -0.30, 1.10) in the base frame.)
CARRY = (0.386, -0.34, -0.80, -2.05, 2.01, -2.47, -1.54, 0.59)



FINGER_OPEN = 0.05



FINGER_CLOSED = 0.0



# The top-down tool orientation in the base frame: tool x (approach) = -z, tool y = base y.
R_BASE_TOOL_DOWN = RotationMatrix(np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]))



def add_fetch(plant: MultibodyPlant):
    """Adds the Fetch to a plant and welds `base_origin` to the world; returns the model instance."""
    model = Parser(plant, "fetch").AddModels(str(ensure_fetch_urdf()))[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_origin", model))
    return model



def make_control_plant() -> MultibodyPlant:
    """A continuous robot-only plant (finalized) for kinematics and gravity."""
    plant = MultibodyPlant(0.0)
    add_fetch(plant)
    plant.Finalize()
    return plant



def tool_rotation(yaw: float) -> RotationMatrix:
    return RotationMatrix.MakeZRotation(yaw) @ R_BASE_TOOL_DOWN



class FetchKinematics:
    """FK / IK on the control plant. Robot q is in JOINTS order (one position per joint)."""

    def __init__(self, *, plant: MultibodyPlant | None = None):
        self.plant = plant or make_control_plant()
        self.context = self.plant.CreateDefaultContext()
        p = self.plant
        self.q_index = {n: p.GetJointByName(n).position_start() for n in JOINTS}
        assert [self.q_index[n] for n in JOINTS] == list(range(len(JOINTS))), "unexpected joint order"
        self.tool = p.GetFrameByName(TOOL_FRAME)
        self.camera = p.GetBodyByName(CAMERA_BODY).body_frame()

    def set_q(self, q):
        self.plant.SetPositions(self.context, np.asarray(q, dtype=float))

    def X_WT(self, q) -> RigidTransform:
        self.set_q(q)
        return self.tool.CalcPoseInWorld(self.context)

    def X_WC(self, q) -> RigidTransform:
        self.set_q(q)
        return self.camera.CalcPoseInWorld(self.context)

    def solve_tool_ik(self, q_now, p_WT, yaw: float, *, q_seed8=None, tol: float = 0.004,
                      angle_tol: float = 0.03) -> tuple[float, ...] | None:
        """Torso + arm (ARM8) placing the tool at p_WT pointing down with the given yaw; the
        base, head and fingers stay at q_now. None if infeasible."""
        p = self.plant
        ik = InverseKinematics(p, self.context, with_joint_limits=True)
        q = ik.q()
        p_WT = np.asarray(p_WT, dtype=float)
        ik.AddPositionConstraint(self.tool, np.zeros(3), p.world_frame(), p_WT - tol, p_WT + tol)
        ik.AddOrientationConstraint(p.world_frame(), tool_rotation(yaw), self.tool, RotationMatrix(), angle_tol)
        prog = ik.get_mutable_prog()
        # Measured joints can sit a hair outside their limits (a PD target at the limit);
        # clip, or the fixed-joint bounds would contradict the limit constraints.
        q_now = np.clip(np.asarray(q_now, dtype=float), p.GetPositionLowerLimits(), p.GetPositionUpperLimits())
        fixed = BASE + HEAD + FINGERS
        for n in fixed:
            k = self.q_index[n]
            prog.AddBoundingBoxConstraint(q_now[k], q_now[k], q[k])
        for n in CONTINUOUS:
            k = self.q_index[n]
            prog.AddBoundingBoxConstraint(-math.pi, math.pi, q[k])
        seed = q_now.copy()
        ref8 = np.asarray(q_seed8 if q_seed8 is not None else CARRY)
        for n, v in zip(ARM8, ref8):
            seed[self.q_index[n]] = v
        W = np.diag([0.0 if n in fixed else (0.2 if n == "torso_lift_joint" else 1.0) for n in JOINTS])
        prog.AddQuadraticErrorCost(W, seed, q)
        best = None
        for attempt in range(3):
            guess = (seed if attempt == 0
                     else seed + np.random.default_rng(attempt).normal(0, 0.3, seed.size) * np.diag(W).clip(0, 1))
            r = Solve(prog, guess)
            if r.is_success():
                sol = r.GetSolution(q)
                best = tuple(float(sol[self.q_index[n]]) for n in ARM8)
                break
        return best
