"""The G1 as the plant and the controllers see it: the generated URDF
(models/g1/build_g1.py), joint names, PD actuators from the station config, position
indexing, postures, and the robot-only control plant (with a collision checker) that
differential IK and the estimators use.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex, PdControllerGains
from pydrake.planning import (
    CollisionCheckerParams,
    RobotDiagram,
    RobotDiagramBuilder,
    SceneGraphCollisionChecker,
)

from common.errors import UserError
from common.paths import REPO
from models.g1.config import G1StationConfig

G1_DIR = REPO / "models" / "g1"



URDF = G1_DIR / "generated" / "g1_station.urdf"



def arm_joint_names(side: str) -> list[str]:
    return [f"{side}_{j}_joint" for j in (
        "shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_roll", "wrist_pitch", "wrist_yaw")]



def finger_joint_names(side: str) -> list[str]:
    return [f"{side}_finger_a_joint", f"{side}_finger_b_joint"]



def _effort_limits() -> dict[str, float]:
    root = ET.parse(URDF).getroot()
    return {j.get("name"): float(j.find("limit").get("effort"))
            for j in root.findall("joint") if j.find("limit") is not None}



def add_g1(plant: MultibodyPlant, cfg: G1StationConfig, *, actuators: bool,
           effort_joints: frozenset[str] = frozenset()) -> ModelInstanceIndex:
    """Adds the G1 (pelvis welded at standing height) and, if `actuators`, one actuator per
    joint, in joint order: PD-controlled, except the joints named in `effort_joints` (pure
    effort input, same effort limits). Returns the model instance."""
    if not URDF.exists():
        raise UserError(f"{URDF.relative_to(REPO)} is missing: run `make setup` (models/g1/build_g1.py)")
    g1 = Parser(plant).AddModels(str(URDF))[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("pelvis", g1),
                     RigidTransform([0.0, 0.0, cfg.pelvis_height]))
    if actuators:
        efforts = _effort_limits()
        for index in plant.GetJointIndices(g1):
            joint = plant.get_joint(index)
            if joint.num_velocities() != 1:
                continue
            gains = next((g for g in cfg.pd_gains if joint.name().startswith(g.prefix)), None)
            if gains is None:
                raise UserError(f"models/g1/g1_station.yaml: pd_gains: no entry matches joint {joint.name()}")
            actuator = plant.AddJointActuator(f"{joint.name()}_actuator", joint, efforts[joint.name()])
            if joint.name() not in effort_joints:
                actuator.set_controller_gains(PdControllerGains(p=gains.kp, d=gains.kd))
    return g1



def instance_position_index(plant, instance, joint) -> int:
    """Index of a 1-DoF joint's position within `plant.GetPositions(context, instance)`.
    (Drake numbers positions in tree order, not in joint order.)"""
    marker = np.zeros(plant.num_positions())
    marker[joint.position_start()] = 1.0
    return int(np.flatnonzero(plant.GetPositionsFromArray(instance, marker))[0])



def robot_positions(plant, g1, posture: dict[str, float]) -> np.ndarray:
    """The robot's position vector (its own ordering) for a joint-name -> angle dict."""
    q = np.zeros(plant.num_positions(g1))
    for name, angle in posture.items():
        if not plant.HasJointNamed(name, g1):
            raise UserError(f"initial_posture: no joint named {name!r} on the G1")
        joint = plant.GetJointByName(name, g1)
        lo, hi = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
        if not lo <= angle <= hi:
            raise UserError(f"initial_posture.{name}: {angle:.3f} outside the joint limits [{lo:.3f}, {hi:.3f}]")
        q[instance_position_index(plant, g1, joint)] = angle
    return q



@dataclass
class ControlPlant:
    """The robot alone (no objects): the model differential IK and the estimators use."""

    diagram: RobotDiagram                # plant + scene graph, the collision checker's model
    plant: MultibodyPlant                # the robot, never simulated
    g1: ModelInstanceIndex
    checker: SceneGraphCollisionChecker  # differential IK's collision checker
    q0: np.ndarray                       # initial posture (the plant's default positions)

    def hand_pose(self, side: str, q: np.ndarray | None = None) -> RigidTransform:
        context = self.plant.CreateDefaultContext()
        self.plant.SetPositions(context, self.q0 if q is None else q)
        return self.plant.GetFrameByName(f"{side}_hand", self.g1).CalcPoseInWorld(context)



def make_control_plant(cfg: G1StationConfig, posture: dict[str, float]) -> ControlPlant:
    rb = RobotDiagramBuilder(time_step=cfg.plant.time_step)
    # Same actuators as the simulation (their order maps the net actuation to joint
    # torques in the external-force estimator); this plant is never simulated.
    g1 = add_g1(rb.plant(), cfg, actuators=True)
    rb.plant().Finalize()
    q0 = robot_positions(rb.plant(), g1, posture)
    rb.plant().SetDefaultPositions(q0)
    diagram = rb.Build()
    checker = SceneGraphCollisionChecker(CollisionCheckerParams(
        model=diagram, robot_model_instances=[g1], edge_step_size=0.05))
    return ControlPlant(diagram=diagram, plant=diagram.plant(), g1=g1, checker=checker, q0=q0)



def check_same_ordering(plant, g1, control: ControlPlant) -> None:
    """The robot's positions in the simulation plant and in the control plant must be in
    the same order (differential IK reads one and commands the other)."""
    for index in control.plant.GetJointIndices(control.g1):
        joint = control.plant.get_joint(index)
        if joint.num_positions() != 1:
            continue
        mine = instance_position_index(plant, g1, plant.GetJointByName(joint.name(), g1))
        if mine != joint.position_start():
            raise RuntimeError(f"robot position order differs between plants at joint {joint.name()}")
