"""Fast head-camera rendering for the VLM's data: one scene-only diagram for all G1 scenes.

Building the full station (controllers, differential IK, collision checker) costs ~1-2 s
per image. Training and the benchmark need thousands of images, so this module builds ONE
diagram with only what the camera sees, a render-only world (models/render_world.py):

    MultibodyPlant (G1 without actuators, table, floor, every object of every scene,
                    distractor and occluder bodies) + SceneGraph with a few RenderEngineVtk
                    renderers, one per light preset

and renders with `QueryObject.RenderColorImage`, the camera pose given per call; the
plant's poses are set in its own context and reach the SceneGraph as [q; v]. Per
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
    Ellipsoid,
    GeometryInstance,
    IllustrationProperties,
    MakeRenderEngineVtk,
    Mesh,
    PerceptionProperties,
    RenderCameraCore,
    RenderEngineVtkParams,
    Rgba,
    Sphere,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraInfo

from common.types import ARMS
from models.assets import add_asset_packages
from models.g1.config import G1StationConfig, load_station_config
from models.g1.robot import add_g1, robot_positions
from models.render_world import add_render_world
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
    shape: str          # "box" | "cylinder" | "sphere" | "mesh"
    size: tuple         # box: (x, y, z); cylinder: (radius, length); sphere: (radius,); mesh: (scale,)
    rgba: tuple = (1, 1, 1, 1)
    # Height of the body origin above the table when standing on it [m].
    rest_z: float = 0.0
    mesh: str = ""      # OBJ path (shape "mesh"; its own material and texture)

    def make_shape(self):
        if self.shape == "box":
            return Box(*self.size)
        if self.shape == "cylinder":
            return Cylinder(*self.size)
        if self.shape == "mesh":
            return Mesh(self.mesh, float(self.size[0]))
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
class Item:
    """One task or context object of a sample: its kind (models/objects/KIND.sdf), which
    variant (vlm/g1/variants.py; 0 = as the SDF draws it) and which copy of that body, its
    pose in world and the hand holding it ("" on the table)."""

    kind: str
    X_WO: RigidTransform
    variant: int = 0
    copy: int = 0
    held: str = ""

    @property
    def key(self) -> tuple[str, int, int]:
        return (self.kind, self.variant, self.copy)

    @property
    def visible_kind(self) -> str:
        """The name the question tree uses (vlm/questions/g1.yaml: right_hand:fork, tomato)."""
        return f"{self.held}:{self.kind}" if self.held else self.kind


@dataclass(frozen=True, kw_only=True)
class SceneSample:
    """Everything one rendered image depends on (drawn by vlm.g1.compose)."""

    # The family it was drawn as: "g1/NAME", "none", "context_only", ... (bookkeeping only;
    # the ground truth comes from what is visible, vlm.g1.compose.ground_truth).
    scene: str
    seed: int
    instance: Instance
    # Index into LIGHT_PRESETS.
    light: int
    # None: the instance's own scenario objects, variant 0 (what the station shows).
    items: tuple[Item, ...] | None = None
    distractors: tuple[Placement, ...] = ()
    occluder: Placement | None = None
    # Object the occluder was aimed at ("" without occluder).
    occluded_object: str = ""
    extra: dict = field(default_factory=dict, compare=False)


def mesh_props(assets) -> tuple[Prop, ...]:
    """Distractor props from models.assets meshes (origin at the bottom centre)."""
    return tuple(Prop(name=f"mesh_{a.name}", shape="mesh", size=(float(a.scale),), mesh=str(a.path))
                 for a in assets)


def kind_of(model: str) -> str:
    return Path(model).stem


def _scaled_shape(shape, s_G):
    """The shape scaled by s_G along its own axes (Sphere becomes an Ellipsoid)."""
    sx, sy, sz = (float(x) for x in s_G)
    if isinstance(shape, Box):
        return Box(shape.width() * sx, shape.depth() * sy, shape.height() * sz)
    if isinstance(shape, Sphere):
        r = shape.radius()
        return Ellipsoid(r * sx, r * sy, r * sz)
    if isinstance(shape, Ellipsoid):
        return Ellipsoid(shape.a() * sx, shape.b() * sy, shape.c() * sz)
    if isinstance(shape, Cylinder):
        return Cylinder(shape.radius() * 0.5 * (sx + sy), shape.length() * sz)
    if isinstance(shape, Mesh):
        return Mesh(shape.source().path(), float(np.cbrt(sx * sy * sz)) * shape.scale())
    raise TypeError(f"no variant rule for {type(shape).__name__}")


class SceneRenderer:
    """Every object kind of every scene (in variants) in one plant; renders a SceneSample in
    ~tens of milliseconds."""

    def __init__(self, *, cfg: G1StationConfig | None = None, light_presets=LIGHT_PRESETS,
                 prop_sets: dict[str, tuple[Prop, ...]] | None = None, image_scale: float = 1.0):
        """`prop_sets`: more named sets of distractor props besides "clutter" (DISTRACTORS),
        e.g. {"train_meshes": mesh_props(train_distractors())}; vlm.g1.compose's recipes
        name the sets they draw from. `image_scale` < 1 renders colour images smaller than
        the station's camera, same field of view (0.5: 320 x 240, ~2x faster; the model
        input is 160 x 120 either way)."""
        self.cfg = cfg or load_station_config()
        self.light_presets = tuple(light_presets)
        self.prop_sets = {"clutter": DISTRACTORS, **(prop_sets or {})}
        builder = DiagramBuilder()
        renderers = {self.renderer_name(i): RenderEngineVtkParams(
            lights=make_lights(intensity, direction), default_clear_color=clear_color(self.cfg.camera))
            for i, (intensity, direction) in enumerate(self.light_presets)}
        world, _ = add_render_world(builder, self._add_models, renderers=renderers)
        plant, scene_graph = world.plant, world.scene_graph
        # The render world's pose input: the render plant's [q; v], fixed from
        # `plant_context` before each query (_query).
        builder.ExportInput(world.poses.get_input_port(), "state")
        self.diagram = builder.Build()
        self.plant, self.scene_graph = plant, scene_graph
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = plant.CreateDefaultContext()
        self.sg_context = scene_graph.GetMyContextFromRoot(self.context)
        self._state_input = self.diagram.get_input_port(0)
        self._fixed_state = None
        full = camera_info(self.cfg.camera)
        self.info = full if image_scale == 1.0 else CameraInfo(
            int(round(full.width() * image_scale)), int(round(full.height() * image_scale)), full.fov_y())
        c = self.cfg.camera
        self.clipping = ClippingRange(c.clipping_near, c.clipping_far)
        self.cameras = [ColorRenderCamera(RenderCameraCore(self.renderer_name(i), self.info, self.clipping,
                                                           RigidTransform()), False)
                        for i in range(len(self.light_presets))]
        # Label images for pixel counts at half the resolution (4x cheaper; counts are
        # scaled back to full-resolution pixels).
        self.label_scale = 2
        self.label_info = CameraInfo(full.width() // 2, full.height() // 2, full.fov_y())
        self.label_camera = ColorRenderCamera(RenderCameraCore(self.renderer_name(0), self.label_info,
                                                               self.clipping, RigidTransform()), False)
        self.d435 = plant.GetBodyByName("d435_link", self.g1)
        self._exact_count = 0
        self._posed: set = set(self.bodies.values()) | {b for _, b in self.props.values()}
        self._park_spot = {b: RigidTransform([0.0, 3.0 * k, PARK_Z]) for k, b in
                           enumerate(list(self.bodies.values()) + [b for _, b in self.props.values()])}
        self._park_all()

    def _add_models(self, plant, scene_graph) -> None:
        """The G1, the table, the floor, every object kind of every scene in its variants
        and copies, and the props, in the render plant (models/render_world.py)."""
        from vlm.g1 import variants as V

        self.g1 = add_g1(plant, self.cfg, actuators=False)
        parser = Parser(plant)
        parser.SetAutoRenaming(True)
        add_asset_packages(parser)
        self.X_WT = RigidTransform(self.cfg.table_xyz)
        table = parser.AddModels(str(OBJECTS / "table.sdf"))[0]
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table", table), self.X_WT)
        floor = parser.AddModels(str(OBJECTS / "floor.sdf"))[0]
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("floor", floor))

        # Kinds, their models and how many copies a scene needs (two plates).
        self.scenarios = {name: load_scenario(name) for name in list_scenarios()}
        self.models: dict[str, str] = {}
        copies: dict[str, int] = {}
        for scenario in self.scenarios.values():
            count: dict[str, int] = {}
            for o in scenario.objects:
                k = kind_of(o.model)
                self.models.setdefault(k, o.model)
                count[k] = count.get(k, 0) + 1
            for k, c in count.items():
                copies[k] = max(copies.get(k, 0), c)
        self.kinds = sorted(self.models)
        inspector = scene_graph.model_inspector()
        # (kind, variant, copy) -> body; every object is a free body here (fixtures too),
        # so that one plant can show any scene.
        self.bodies: dict[tuple[str, int, int], object] = {}
        self.footprint: dict[str, float] = {}
        for ki, k in enumerate(self.kinds):
            for c in range(copies[k]):
                mi = parser.AddModels(str(OBJECTS / self.models[k]))[0]
                plant.RenameModelInstance(mi, f"{k}__v0c{c}")
                self.bodies[(k, 0, c)] = plant.GetBodyByName(k, mi)
            nominal = self.bodies[(k, 0, 0)]
            geoms = [(inspector.GetShape(g), inspector.GetPoseInFrame(g), inspector.GetPerceptionProperties(g))
                     for g in inspector.GetGeometries(plant.GetBodyFrameIdOrThrow(nominal.index()))
                     if inspector.GetPerceptionProperties(g) is not None]
            self.footprint[k] = max(_radius_xy(shape, X) for shape, X, _ in geoms)
            for v in V.ALL[1:]:
                var = V.variant(ki, v)
                for c in range(copies[k]):
                    mi = plant.AddModelInstance(f"{k}__v{v}c{c}")
                    body = plant.AddRigidBody(k, mi, nominal.default_spatial_inertia())
                    for j, (shape, X_BG, props) in enumerate(geoms):
                        s_G = np.abs(X_BG.rotation().matrix().T) @ np.asarray(var.scale)
                        X = RigidTransform(X_BG.rotation(), X_BG.translation() * np.asarray(var.scale))
                        g = GeometryInstance(X, _scaled_shape(shape, s_G), f"{k}_v{v}_{j}")
                        illustration, perception = _recoloured(props, var)
                        g.set_illustration_properties(illustration)
                        g.set_perception_properties(perception)
                        plant.RegisterVisualGeometry(body, g)
                    self.bodies[(k, v, c)] = body
        self.props = {}
        inertia = SpatialInertia(mass=0.1, p_PScm_E=np.zeros(3), G_SP_E=UnitInertia.SolidSphere(0.05))
        for prop in OCCLUDERS + tuple(p for ps in self.prop_sets.values() for p in ps):
            mi = plant.AddModelInstance(f"prop__{prop.name}")
            body = plant.AddRigidBody(prop.name, mi, inertia)
            if prop.shape == "mesh":  # the mesh's own material and texture
                g = GeometryInstance(RigidTransform(), prop.make_shape(), prop.name)
                g.set_illustration_properties(IllustrationProperties())
                g.set_perception_properties(PerceptionProperties())
                plant.RegisterVisualGeometry(body, g)
            else:
                plant.RegisterVisualGeometry(body, RigidTransform(), prop.make_shape(), prop.name,
                                             np.asarray(prop.rgba, dtype=float))
            self.props[prop.name] = (prop, body)

    @staticmethod
    def renderer_name(i: int) -> str:
        return f"vlm_light{i}"

    # ------------------------------------------------------------------ posing

    def _park_all(self) -> None:
        for body in self._posed:
            self.plant.SetFreeBodyPose(self.plant_context, body, self._park_spot[body])
        self._posed = set()

    def _place(self, body, X_WB: RigidTransform) -> None:
        self.plant.SetFreeBodyPose(self.plant_context, body, X_WB)
        self._posed.add(body)

    def hand_poses(self) -> dict[str, RigidTransform]:
        return {f"{side}_hand": self.plant.GetFrameByName(f"{side}_hand", self.g1).CalcPoseInWorld(
            self.plant_context) for side in ARMS}

    def object_poses(self, instance: Instance) -> dict[str, RigidTransform]:
        """World poses of the instance's objects, by the station's rule
        (build_g1_station): offsets added to the nominal placement in the frame named by
        `relative_to`; hand frames at the instance's initial posture (pose the robot first)."""
        hands = self.hand_poses()
        out = {}
        for o in instance.scenario.objects:
            dxyz, drpy = instance.object_offsets[o.name]
            X_FO = RigidTransform(RollPitchYaw(np.add(o.rpy, drpy)), np.add(o.xyz, dxyz))
            X_WF = resolve_frame_pose(o.relative_to, table=self.X_WT, objects={}, hands=hands)
            out[o.name] = X_WF.multiply(X_FO)
        return out

    def instance_items(self, instance: Instance) -> tuple[Item, ...]:
        """The instance's own objects as items (variant 0): the station's scene."""
        self.plant.SetPositions(self.plant_context, self.g1,
                                robot_positions(self.plant, self.g1, instance.initial_posture))
        poses = self.object_poses(instance)
        items, used = [], {}
        for o in instance.scenario.objects:
            k = kind_of(o.model)
            c = used.get(k, 0)
            used[k] = c + 1
            held = o.relative_to if o.relative_to in ("left_hand", "right_hand") else ""
            items.append(Item(kind=k, X_WO=poses[o.name], copy=c, held=held))
        return tuple(items)

    def pose(self, sample: SceneSample) -> tuple[Item, ...]:
        """Puts the context in the sample's state; returns the items posed."""
        self._park_all()
        instance = sample.instance
        self.plant.SetPositions(self.plant_context, self.g1,
                                robot_positions(self.plant, self.g1, instance.initial_posture))
        items = sample.items if sample.items is not None else self.instance_items(instance)
        for it in items:
            self._place(self.bodies[it.key], it.X_WO)
        for p in sample.distractors + ((sample.occluder,) if sample.occluder else ()):
            self._place(self.props[p.prop][1], p.X_WP)
        return items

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
        image = self._query().RenderColorImage(camera, self.scene_graph.world_frame_id(), self.X_WC(sample.instance))
        return np.array(image.data[:, :, :3], copy=True)

    def _query(self):
        """The render SceneGraph's QueryObject, its geometry posed from `plant_context`."""
        state = self.plant.GetPositionsAndVelocities(self.plant_context)
        if self._fixed_state is None or not np.array_equal(state, self._fixed_state):
            self._state_input.FixValue(self.context, state)
            self._fixed_state = state
        return self.scene_graph.get_query_output_port().Eval(self.sg_context)

    def body_label(self, body) -> int:
        """The render label Drake's plant gives a body's geometries (its body index)."""
        return int(body.index())

    def pixel_counts(self, sample: SceneSample, items) -> list[int]:
        """Pixels of each item in the current pose's label image, in full-resolution pixels
        (counted on a half-resolution label image, x 4)."""
        image = self._query().RenderLabelImage(self.label_camera, self.scene_graph.world_frame_id(),
                                       self.X_WC(sample.instance))
        values, counts = np.unique(image.data[:, :, 0], return_counts=True)
        table = dict(zip(values.tolist(), counts.tolist()))
        k = self.label_scale ** 2
        return [k * int(table.get(self.body_label(self.bodies[it.key]), 0)) for it in items]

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


def _radius_xy(shape, X_BG) -> float:
    """Horizontal reach of one geometry from the body origin [m] (for spacing objects)."""
    if isinstance(shape, Box):
        half = np.abs(X_BG.rotation().matrix()) @ (0.5 * np.array([shape.width(), shape.depth(), shape.height()]))
        r = float(np.hypot(half[0], half[1]))
    elif isinstance(shape, Sphere):
        r = shape.radius()
    elif isinstance(shape, Ellipsoid):
        r = max(shape.a(), shape.b(), shape.c())
    elif isinstance(shape, Cylinder):
        r = max(shape.radius(), 0.5 * shape.length())
    else:
        r = 0.05
    return r + float(np.hypot(*X_BG.translation()[:2]))


def _recoloured(props, var) -> tuple[IllustrationProperties, PerceptionProperties]:
    """Illustration and perception properties of a variant: the diffuse colour changed by
    the variant, a texture kept (the plant adds the body's render label)."""
    out = (IllustrationProperties(), PerceptionProperties())
    for p in out:
        if props.HasProperty("phong", "diffuse"):
            c = props.GetProperty("phong", "diffuse")
            p.AddProperty("phong", "diffuse", Rgba(*var.colour((c.r(), c.g(), c.b(), c.a()))))
        if props.HasProperty("phong", "diffuse_map"):
            p.AddProperty("phong", "diffuse_map", props.GetProperty("phong", "diffuse_map"))
    return out
