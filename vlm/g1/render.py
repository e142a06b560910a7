"""Fast head-camera rendering for the VLM's data: one scene-only diagram for all G1 scenes.

Building the full station (controllers, differential IK, collision checker) costs ~1-2 s
per image. Training and the benchmark need thousands of images, so this module builds ONE
diagram with only what the camera sees:

    MultibodyPlant (G1 without actuators, table, floor, every object of every scene,
                    distractor and occluder bodies) + SceneGraph with a few RenderEngineVtk
                    renderers, one per light preset

and renders with `QueryObject.RenderColorImage`, the camera pose given per call. Per
sample, the objects of the chosen scene are posed on the table (the others are parked far
outside the clipping range), the robot gets the instance's posture, and the camera pose is
X_WB(d435_link) * X_BC with the instance's viewpoint jitter.

Consistent with the station (models/g1/scene.py and diagrams/g1/station.py): same URDF and object SDFs, same
table pose, same object placement rule (`resolve_frame_pose`, hand-held objects relative
to the hand at the initial posture), same camera intrinsics and clipping
(models/g1/g1_station.yaml: camera), same d435 mount and optical-frame rotation
(`camera_pose_in_body`), same clear colour and the same two-light set-up (a directional
key light in world, a 0.35 fill light in the camera frame). The only difference: the key
light comes from a small fixed set of presets (LIGHT_PRESETS, drawn from the scenarios'
Randomization ranges) instead of being drawn per image; `render(..., exact_light=True)`
adds a renderer with the instance's own light (slow; used by the consistency test).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.geometry import (
    Box,
    ClippingRange,
    ColorRenderCamera,
    Cylinder,
    MakeRenderEngineVtk,
    RenderCameraCore,
    RenderEngineVtkParams,
    Sphere,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from pydrake.systems.framework import DiagramBuilder

from common.types import ARMS
from models.g1.config import G1StationConfig, load_station_config
from models.g1.robot import add_g1, robot_positions
from models.g1.scene import (
    OBJECTS,
    camera_info,
    camera_pose_in_body,
    clear_color,
    make_lights,
    resolve_frame_pose,
)
from scenarios.g1.schema import Instance, list_scenarios, load_scenario

log = logging.getLogger(__name__)


# Key-light presets (intensity, direction before normalisation), spanning the scenarios'
# default Randomization: intensity in [0.7, 1.3], direction (0.3, 0.2, -1) +- 0.3 per axis.
LIGHT_PRESETS: tuple[tuple[float, tuple[float, float, float]], ...] = (
    (1.00, (0.30, 0.20, -1.00)),
    (0.72, (0.05, 0.45, -0.80)),
    (1.28, (0.55, -0.05, -1.20)),
    (0.85, (0.00, -0.10, -0.75)),
    (1.15, (0.50, 0.45, -1.25)),
)


@dataclass(frozen=True)
class Prop:
    """A primitive body that is not part of any task (distractor or occluder)."""

    name: str
    shape: str          # "box" | "cylinder" | "sphere"
    size: tuple         # box: (x, y, z); cylinder: (radius, length); sphere: (radius,)
    rgba: tuple
    # Height of the body origin above the table when standing on it [m].
    rest_z: float = 0.0

    def make_shape(self):
        if self.shape == "box":
            return Box(*self.size)
        if self.shape == "cylinder":
            return Cylinder(*self.size)
        return Sphere(*self.size)


# Everyday clutter in colours and shapes unlike the task objects.
DISTRACTORS: tuple[Prop, ...] = (
    Prop("mug", "cylinder", (0.04, 0.09), (0.10, 0.75, 0.80, 1), 0.045),
    Prop("book", "box", (0.15, 0.10, 0.03), (0.80, 0.20, 0.60, 1), 0.015),
    Prop("can", "cylinder", (0.033, 0.12), (0.45, 0.45, 0.50, 1), 0.06),
    Prop("phone", "box", (0.14, 0.07, 0.01), (0.08, 0.08, 0.10, 1), 0.005),
    Prop("ball", "sphere", (0.035,), (1.00, 0.55, 0.00, 1), 0.035),
    Prop("cube", "box", (0.07, 0.07, 0.07), (0.15, 0.20, 0.45, 1), 0.035),
)
# Tall bodies stood between the camera and a task object (their feet sink through the
# table top, which hides them, so one body covers any occluding height).
OCCLUDERS: tuple[Prop, ...] = (
    Prop("cereal_box", "box", (0.05, 0.12, 0.60), (0.75, 0.62, 0.45, 1)),
    Prop("panel", "box", (0.04, 0.16, 0.60), (0.40, 0.50, 0.60, 1)),
    Prop("vase", "cylinder", (0.045, 0.60), (0.90, 0.90, 0.88, 1)),
)
PARK_Z = -20.0  # parked bodies stand here: far outside the camera's clipping range


@dataclass(frozen=True, kw_only=True)
class Placement:
    """Where one prop stands for a sample (pose in world)."""

    prop: str
    X_WP: RigidTransform


@dataclass(frozen=True, kw_only=True)
class SceneSample:
    """Everything one rendered image depends on (drawn by vlm.g1.dataset.sample_scene)."""

    # "g1/NAME" or "none" (robot, table and at most distractors).
    scene: str
    seed: int
    instance: Instance
    # Index into LIGHT_PRESETS.
    light: int
    distractors: tuple[Placement, ...] = ()
    occluder: Placement | None = None
    # Object the occluder was aimed at ("" without occluder).
    occluded_object: str = ""
    extra: dict = field(default_factory=dict, compare=False)


class SceneRenderer:
    """All nine scenes in one plant; renders a SceneSample in ~tens of milliseconds."""

    def __init__(self, *, cfg: G1StationConfig | None = None, light_presets=LIGHT_PRESETS):
        self.cfg = cfg or load_station_config()
        self.light_presets = tuple(light_presets)
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.0), builder)
        self.g1 = add_g1(plant, self.cfg, actuators=False)
        parser = Parser(plant)
        parser.SetAutoRenaming(True)
        self.X_WT = RigidTransform(self.cfg.table_xyz)
        table = parser.AddModels(str(OBJECTS / "table.sdf"))[0]
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table", table), self.X_WT)
        floor = parser.AddModels(str(OBJECTS / "floor.sdf"))[0]
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("floor", floor))

        # (scene, object name) -> body; every object is a free body here (fixtures too),
        # so that one plant can show any scene.
        self.scenarios = {name: load_scenario(name) for name in list_scenarios()}
        self.bodies: dict[tuple[str, str], object] = {}
        for scene, scenario in self.scenarios.items():
            for o in scenario.objects:
                mi = parser.AddModels(str(OBJECTS / o.model))[0]
                plant.RenameModelInstance(mi, f"{scene.replace('/', '_')}__{o.name}")
                self.bodies[(scene, o.name)] = plant.GetBodyByName(Path(o.model).stem, mi)
        self.props = {}
        inertia = SpatialInertia(mass=0.1, p_PScm_E=np.zeros(3), G_SP_E=UnitInertia.SolidSphere(0.05))
        for prop in DISTRACTORS + OCCLUDERS:
            mi = plant.AddModelInstance(f"prop__{prop.name}")
            body = plant.AddRigidBody(prop.name, mi, inertia)
            plant.RegisterVisualGeometry(body, RigidTransform(), prop.make_shape(), prop.name,
                                         np.asarray(prop.rgba, dtype=float))
            self.props[prop.name] = (prop, body)
        plant.Finalize()

        for i, (intensity, direction) in enumerate(self.light_presets):
            scene_graph.AddRenderer(self.renderer_name(i), MakeRenderEngineVtk(RenderEngineVtkParams(
                lights=make_lights(intensity, direction), default_clear_color=clear_color(self.cfg.camera))))
        self.diagram = builder.Build()
        self.plant, self.scene_graph = plant, scene_graph
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = plant.GetMyMutableContextFromRoot(self.context)
        self.sg_context = scene_graph.GetMyContextFromRoot(self.context)
        self.info = camera_info(self.cfg.camera)
        c = self.cfg.camera
        self.clipping = ClippingRange(c.clipping_near, c.clipping_far)
        self.cameras = [ColorRenderCamera(RenderCameraCore(self.renderer_name(i), self.info, self.clipping,
                                                           RigidTransform()), False)
                        for i in range(len(self.light_presets))]
        self.d435 = plant.GetBodyByName("d435_link", self.g1)
        self._exact_count = 0
        self._park_all()

    @staticmethod
    def renderer_name(i: int) -> str:
        return f"vlm_light{i}"

    # ------------------------------------------------------------------ posing

    def _park_all(self) -> None:
        for k, body in enumerate(list(self.bodies.values()) + [b for _, b in self.props.values()]):
            self.plant.SetFreeBodyPose(self.plant_context, body, RigidTransform([0.0, 3.0 * k, PARK_Z]))

    def object_poses(self, instance: Instance) -> dict[str, RigidTransform]:
        """World poses of the instance's objects, by the station's rule
        (build_g1_station): offsets added to the nominal placement in the frame named by
        `relative_to`; hand frames at the instance's initial posture."""
        scenario = instance.scenario
        hands = {f"{side}_hand": self.plant.GetFrameByName(f"{side}_hand", self.g1).CalcPoseInWorld(
            self.plant_context) for side in ARMS}
        out = {}
        for o in scenario.objects:
            dxyz, drpy = instance.object_offsets[o.name]
            X_FO = RigidTransform(RollPitchYaw(np.add(o.rpy, drpy)), np.add(o.xyz, dxyz))
            X_WF = resolve_frame_pose(o.relative_to, table=self.X_WT, objects={}, hands=hands)
            out[o.name] = X_WF.multiply(X_FO)
        return out

    def pose(self, sample: SceneSample) -> dict[str, RigidTransform]:
        """Puts the context in the sample's state; returns the task objects' poses."""
        self._park_all()
        instance = sample.instance
        self.plant.SetPositions(self.plant_context, self.g1,
                                robot_positions(self.plant, self.g1, instance.initial_posture))
        poses = self.object_poses(instance) if sample.scene != "none" else {}
        for name, X in poses.items():
            self.plant.SetFreeBodyPose(self.plant_context, self.bodies[(sample.scene, name)], X)
        for p in sample.distractors + ((sample.occluder,) if sample.occluder else ()):
            self.plant.SetFreeBodyPose(self.plant_context, self.props[p.prop][1], p.X_WP)
        return poses

    def X_WC(self, instance: Instance) -> RigidTransform:
        """The head camera's optical frame in world for the current posture."""
        X_WB = self.plant.EvalBodyPoseInWorld(self.plant_context, self.d435)
        return X_WB.multiply(camera_pose_in_body(instance))

    # ------------------------------------------------------------------ rendering

    def render(self, sample: SceneSample, *, exact_light: bool = False) -> np.ndarray:
        """RGB (H, W, 3) uint8 head-camera image of the sample."""
        self.pose(sample)
        return self.render_current(sample, exact_light=exact_light)

    def render_current(self, sample: SceneSample, *, exact_light: bool = False) -> np.ndarray:
        camera = self.cameras[sample.light]
        if exact_light:
            camera = self._exact_camera(sample.instance)
        query = self.scene_graph.get_query_output_port().Eval(self.sg_context)
        image = query.RenderColorImage(camera, self.scene_graph.world_frame_id(), self.X_WC(sample.instance))
        return np.array(image.data[:, :, :3], copy=True)

    def render_labels(self, sample: SceneSample) -> np.ndarray:
        """Label image (H, W) int of the current pose (call `pose` first)."""
        query = self.scene_graph.get_query_output_port().Eval(self.sg_context)
        image = query.RenderLabelImage(self.cameras[0], self.scene_graph.world_frame_id(),
                                       self.X_WC(sample.instance))
        return np.array(image.data[:, :, 0], copy=True)

    def body_label(self, body) -> int:
        """The render label Drake's plant gives a body's geometries (its body index)."""
        return int(body.index())

    def _exact_camera(self, instance: Instance) -> ColorRenderCamera:
        # A renderer with this instance's own light, added to the context (slow: VTK loads
        # every mesh again); for checking consistency with the station, not for datasets.
        self._exact_count += 1
        name = f"vlm_exact{self._exact_count}"
        self.scene_graph.AddRenderer(
            self.scene_graph.GetMyMutableContextFromRoot(self.context), name,
            MakeRenderEngineVtk(RenderEngineVtkParams(
                lights=make_lights(instance.light_intensity, instance.light_direction),
                default_clear_color=clear_color(self.cfg.camera))))
        return ColorRenderCamera(RenderCameraCore(name, self.info, self.clipping, RigidTransform()), False)
