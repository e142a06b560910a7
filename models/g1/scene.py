"""The G1 tabletop scene: the table, the floor and a scenario instance's objects
(models/objects/*.sdf) added to a plant; the head camera's intrinsics, mounting and lights.
Shared by the station (diagrams/g1/station.py) and the dataset renderer (vlm/g1/render.py),
so both see identical pixels for the same instance.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from pydrake.geometry import (
    LightParameter,
    Rgba,
)
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.systems.sensors import CameraConfig, CameraInfo

from common.paths import REPO
from models.assets import add_asset_packages
from models.g1.config import G1StationConfig

OBJECTS = REPO / "models" / "objects"



# Drake's camera frame C (z forward, x right, y down) in the d435_link frame B (x forward, z up).
R_BC = RotationMatrix(np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]))



def resolve_frame_pose(relative_to: str, *, table: RigidTransform, objects: dict, hands: dict) -> RigidTransform:
    if relative_to == "world":
        return RigidTransform()
    if relative_to == "table":
        return table
    if relative_to in hands:
        return hands[relative_to]
    return RigidTransform(objects[relative_to].translation())  # object: position only



def add_scene(plant, instance, cfg: G1StationConfig, hands0: dict):
    """Adds the table, the floor and the instance's objects (welded fixtures, free bodies at
    their sampled poses as default poses). Returns (X_WT, object name -> body, name -> X_WO)."""
    parser = Parser(plant)
    add_asset_packages(parser)  # package://pybullet_data/... textures (models/assets.py)
    parser.SetAutoRenaming(True)
    X_WT = RigidTransform(cfg.table_xyz)
    table = parser.AddModels(str(OBJECTS / "table.sdf"))[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table", table), X_WT)

    floor = parser.AddModels(str(OBJECTS / "floor.sdf"))[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("floor", floor))

    object_bodies, X_WO = {}, {}
    for o in instance.scenario.objects:
        mi = parser.AddModels(str(OBJECTS / o.model))[0]
        plant.RenameModelInstance(mi, o.name)
        body = plant.GetBodyByName(Path(o.model).stem, mi)
        dxyz, drpy = instance.object_offsets[o.name]
        X_FO = RigidTransform(RollPitchYaw(np.add(o.rpy, drpy)), np.add(o.xyz, dxyz))
        X_WF = resolve_frame_pose(o.relative_to, table=X_WT, objects={}, hands=hands0)
        X_WO[o.name] = X_WF.multiply(X_FO)
        if o.fixed:
            plant.WeldFrames(plant.world_frame(), body.body_frame(), X_WO[o.name])
        else:
            plant.SetDefaultFloatingBaseBodyPose(body, X_WO[o.name])
        object_bodies[o.name] = body
    return X_WT, object_bodies, X_WO



def camera_pose_in_body(instance) -> RigidTransform:
    """X_BC: the optical frame in d435_link, with the instance's viewpoint jitter."""
    dxyz, drpy = instance.camera_offset
    return RigidTransform(RollPitchYaw(drpy), dxyz).multiply(RigidTransform(R_BC))



FILL_RATIO = 0.35                  # fill light (camera frame) relative to the key light



def clear_color(camera: CameraConfig) -> list[float]:
    """The renderer's background (models/g1/g1_station.yaml: camera.background), RGB."""
    return [float(x) for x in camera.background.rgba[:3]]



def camera_info(camera: CameraConfig) -> CameraInfo:
    """The head camera's intrinsics (models/g1/g1_station.yaml: camera): Drake's
    CameraConfig.MakeCameras() core, principal point at the image centre."""
    color, _ = camera.MakeCameras()
    return color.core().intrinsics()



def make_lights(intensity: float, direction) -> list:
    """A directional key light in world from `direction`, and a fill light from the camera."""
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    return [LightParameter(type="directional", color=Rgba(1, 1, 1, 1), intensity=float(intensity),
                           direction=d, frame="world"),
            LightParameter(type="directional", color=Rgba(1, 1, 1, 1), intensity=FILL_RATIO * float(intensity),
                           direction=np.array([0.0, 0.0, 1.0]), frame="camera")]
