"""The Fetch home station: the Diagram "fetch_station" (build_fetch_station) with the world plant (Fetch +
generated home + objects, diagrams/fetch/world.py), the head RGB-D camera, the plant's PD
actuators fed through a zero-order hold, and gravity compensation; its inputs are commands
and its outputs state, images and contact results, all exported by name (as in Drake's
examples/hardware_sim and the manipulation course's MakeHardwareStation). The skills and
the agent are composed around it in diagrams/fetch/pipeline.py.

    fetch_desired_state ─► ZeroOrderHold ─► plant PD actuators (desired state)
    plant fetch state ─► gravity_compensation ─► ZeroOrderHold ─► plant actuation
    plant world_state ─► MultibodyPositionToGeometryPose ─► render SceneGraph ─► RgbdSensor (head)
      ─► head_camera_{color,depth,label}_image

Rendering: the camera looks at a second, render-only SceneGraph holding the VTK renderer,
posed from the simulation plant's state by MultibodyPositionToGeometryPose on a
render-only plant with the same models in the same order (make_render_world, on
models/render_world.py). The simulation SceneGraph holds no renderer, so its geometry
queries (contact, every physics step) update no render poses; the render chain is
evaluated only when an image is.

build_fetch_station returns the Diagram in a FetchStation holder with the plant, the
camera and the bodies, as diagrams/g1/station.py's build_g1_station does (a Diagram
subclass that keeps its subsystems in Python attributes is never freed).

Settings: the scenario's `plant`, `control_period`, `camera` and `gains`, which start from
models/fetch/fetch_station.yaml (models/fetch/config.py: FetchStationConfig).

Physics: MultibodyPlant from the scenario's MultibodyPlantConfig (discrete SAP,
hydroelastic contact with point-contact fallback). The base is dynamic, on PD actuators of
its x / y / yaw joints (not kinematic). Furniture and walls are welded boxes (one body per
piece, so the label image tells them apart); objects are free bodies: the task's target
rigid-hydroelastic (a patch against the compliant finger pads) standing on four point-contact
feet, the others point contact (diagrams/fetch/world.py: add_objects); grasps are contact
grasps (see systems/fetch/arm.py). The step is 1/150 s (models/fetch/fetch_station.yaml
says why).
Self-collisions of the robot are filtered.

(No `from __future__ import annotations` here: pydrake's yaml_load_typed needs the
scenario dataclasses' field types as real types, not strings.)
"""

from dataclasses import dataclass

from pydrake.geometry import CollisionFilterDeclaration, GeometrySet, RenderEngineVtkParams, SceneGraph
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex, PdControllerGains
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.lcm import ApplyLcmBusConfig
from pydrake.systems.primitives import ZeroOrderHold
from pydrake.systems.sensors import ApplyCameraConfig, RgbdSensor

from diagrams.fetch.world import add_home, add_objects, object_initial_pose
from models import render_world
from models.fetch.config import FetchGains
from models.fetch.robot import ARM8, CARRY, add_fetch, make_control_plant
from models.render_world import RenderWorld
from scenarios.fetch.homes import Episode
from scenarios.fetch.schema import FetchScenario
from skills.fetch.geometry import Intrinsics
from systems.fetch.gravity_compensation import FetchGravityCompensation

# The station's exported ports (the pipeline connects to these names).
INPUTS = ("fetch_desired_state",)
OUTPUTS = ("fetch_state", "world_state", "head_camera_color_image", "head_camera_depth_image",
           "head_camera_label_image", "body_poses", "contact_results", "query_object")


# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class FetchStation:
    """What build_fetch_station made: the Diagram and the models the pipeline builds on
    (for building around the station, not for reading results)."""

    # The station Diagram "fetch_station" (ports: see build_fetch_station).
    diagram: Diagram
    # The simulation plant and SceneGraph inside `diagram` (the SceneGraph holds no renderer).
    plant: MultibodyPlant
    scene_graph: SceneGraph
    # The cameras' render-only world (models/render_world.py): its plant and SceneGraph.
    render_plant: MultibodyPlant
    render_scene_graph: SceneGraph
    # The Fetch in `plant`.
    fetch: ModelInstanceIndex
    # The head camera (RgbdSensor) and its intrinsics.
    camera: RgbdSensor
    intrinsics: Intrinsics
    # Bodies of `plant`: {furniture name: body}, {object body name: body}.
    furniture_bodies: dict
    object_bodies: dict
    # What the station was built for.
    episode: Episode
    scenario: FetchScenario
    # Sizes (from the plant): the Fetch's positions, its [q; v], the whole plant's [q; v],
    # its actuators.
    fetch_nq: int
    fetch_state_size: int
    world_state_size: int
    fetch_num_actuators: int


def build_fetch_station(*, episode: Episode, scenario: FetchScenario) -> FetchStation:
    """The plant, the home, the head camera and the joint-level control of one episode.

    .. pydrake_system::

        name: fetch_station
        input_ports:
        - fetch_desired_state
        output_ports:
        - fetch_state
        - world_state
        - head_camera_color_image
        - head_camera_depth_image
        - head_camera_label_image
        - body_poses
        - contact_results
        - query_object

    `fetch_desired_state` is [q_d; v_d] of the Fetch's actuated joints (JOINTS order,
    sampled every `control_period`); `fetch_state` the Fetch's [q; v], `world_state` the
    whole plant's; the images are Drake's ImageRgba8U / ImageDepth32F / ImageLabel16I;
    `query_object` is for visualizers.
    """
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(scenario.plant, builder)
    fetch = add_fetch(plant)
    furniture_bodies = add_home(plant, episode.home)
    object_bodies = add_objects(plant, episode.objects, hydroelastic={episode.target})
    _set_gains(plant, fetch, scenario.gains)
    plant.Finalize()
    for o in episode.objects:
        f = episode.home.furniture_named(o.receptacle)
        plant.SetDefaultFloatingBaseBodyPose(object_bodies[o.body], object_initial_pose(o, f.height))
    _set_default_robot(plant, fetch, episode.start_pose)
    _filter_self_collisions(plant, scene_graph, fetch)

    # Head RGB-D camera (scenario.camera: Drake's CameraConfig) on the "vtk" renderer of
    # the render-only world. The images go to the systems through ports only: the LCM
    # bus is a no-op bus, so ApplyCameraConfig adds no image publishers.
    world, _ = make_render_world(builder, episode, scenario)
    render_world.connect_to_plant(builder, world, plant)
    camera, intrinsics = add_head_camera(builder, world, scenario)

    # Joint-level control: the plant's PD actuators track the desired state; gravity
    # compensation (on the robot-only control plant) adds the feed-forward torques. Both
    # are sampled at `control_period` (zero-order holds), so the Python systems upstream
    # run at that rate rather than at every plant step.
    robot_state = plant.get_state_output_port(fetch)
    gravity = builder.AddSystem(FetchGravityCompensation(plant=make_control_plant()))
    desired = plant.get_desired_state_input_port(fetch)
    actuation = plant.get_actuation_input_port(fetch)
    hold_q = builder.AddNamedSystem("desired_state_hold", ZeroOrderHold(scenario.control_period, desired.size()))
    hold_u = builder.AddNamedSystem("gravity_hold", ZeroOrderHold(scenario.control_period, actuation.size()))
    builder.Connect(robot_state, gravity.GetInputPort("robot_state"))
    builder.Connect(hold_q.get_output_port(), desired)
    builder.Connect(gravity.GetOutputPort("actuation"), hold_u.get_input_port())
    builder.Connect(hold_u.get_output_port(), actuation)

    builder.ExportInput(hold_q.get_input_port(), "fetch_desired_state")
    builder.ExportOutput(robot_state, "fetch_state")
    builder.ExportOutput(plant.get_state_output_port(), "world_state")
    builder.ExportOutput(camera.color_image_output_port(), "head_camera_color_image")
    builder.ExportOutput(camera.depth_image_32F_output_port(), "head_camera_depth_image")
    builder.ExportOutput(camera.label_image_output_port(), "head_camera_label_image")
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
    diagram = builder.Build()
    diagram.set_name("fetch_station")
    return FetchStation(
        diagram=diagram, plant=plant, scene_graph=scene_graph, render_plant=world.plant,
        render_scene_graph=world.scene_graph, fetch=fetch, camera=camera, intrinsics=intrinsics,
        furniture_bodies=furniture_bodies, object_bodies=object_bodies, episode=episode, scenario=scenario,
        fetch_nq=plant.num_positions(fetch), fetch_state_size=plant.num_multibody_states(fetch),
        world_state_size=plant.num_multibody_states(), fetch_num_actuators=plant.num_actuated_dofs(fetch))


# -- construction helpers -----------------------------------------------------------------
def _set_gains(plant, fetch, g: FetchGains):
    kp = {"base_x_joint": g.base_kp, "base_y_joint": g.base_kp, "base_yaw_joint": g.yaw_kp,
          "torso_lift_joint": g.torso_kp, "head_pan_joint": g.head_kp, "head_tilt_joint": g.head_kp,
          "r_gripper_finger_joint": g.finger_kp, "l_gripper_finger_joint": g.finger_kp}
    kd = {"base_x_joint": g.base_kd, "base_y_joint": g.base_kd, "base_yaw_joint": g.yaw_kd,
          "torso_lift_joint": g.torso_kd, "head_pan_joint": g.head_kd, "head_tilt_joint": g.head_kd,
          "r_gripper_finger_joint": g.finger_kd, "l_gripper_finger_joint": g.finger_kd}
    for n, p_, d_ in zip(ARM8[1:], g.arm_kp, g.arm_kd):
        kp[n], kd[n] = p_, d_
    # (GetJointActuatorIndices(instance) is empty before Finalize; filter by instance.)
    for a in plant.GetJointActuatorIndices():
        act = plant.get_mutable_joint_actuator(a)
        if act.model_instance() != fetch:
            continue
        n = act.joint().name()
        act.set_controller_gains(PdControllerGains(p=kp[n], d=kd[n]))


def _set_default_robot(plant, fetch, pose):
    q = dict(zip(("base_x_joint", "base_y_joint", "base_yaw_joint"), pose))
    q.update(dict(zip(ARM8, CARRY)))
    q.update({"head_tilt_joint": 0.45, "r_gripper_finger_joint": 0.05, "l_gripper_finger_joint": 0.05})
    for n, v in q.items():
        j = plant.GetJointByName(n, fetch)
        if j.type_name() == "prismatic":
            j.set_default_translation(v)
        else:
            j.set_default_angle(v)


def _filter_self_collisions(plant, scene_graph, fetch):
    ids = []
    for b in plant.GetBodyIndices(fetch):
        ids += plant.GetCollisionGeometriesForBody(plant.get_body(b))
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(GeometrySet(ids)))


class FetchRenderWorld:
    """The station's head camera and render-only world without the physics: the same models
    in the same order (so the same state layout and render labels as FetchStation's plant),
    the same renderer and CameraConfig, posed from a world state on an input port. For the
    kinematic episode generator (diagrams/fetch/kinematic_episode.py), which poses the robot
    and the objects itself and renders the views an episode's agent would see.

    `diagram` (name "fetch_render_world"):

    .. pydrake_system::

        name: fetch_render_world
        input_ports:
        - world_state
        output_ports:
        - head_camera_color_image
        - head_camera_depth_image
        - head_camera_label_image

    `world_state` is the world plant's [q; v] (FetchStation's `world_state` layout). Members:
    `plant` (the render plant, continuous; its default positions hold the objects' initial
    poses), `fetch`, `furniture_bodies`, `object_bodies`, `camera`, `intrinsics`, `episode`.
    (A plain holder, not a Diagram subclass: a Diagram subclass holding its own subsystems
    in Python attributes is never freed, about 20 MB per episode.)
    """

    def __init__(self, *, episode: Episode, scenario: FetchScenario):
        self.episode = episode
        builder = DiagramBuilder()
        world, (self.fetch, self.furniture_bodies, self.object_bodies) = make_render_world(builder, episode, scenario)
        plant = world.plant
        for o in episode.objects:
            f = episode.home.furniture_named(o.receptacle)
            plant.SetDefaultFloatingBaseBodyPose(self.object_bodies[o.body], object_initial_pose(o, f.height))
        self.plant = plant
        self.camera, self.intrinsics = add_head_camera(builder, world, scenario)
        builder.ExportInput(world.poses.get_input_port(), "world_state")
        builder.ExportOutput(self.camera.color_image_output_port(), "head_camera_color_image")
        builder.ExportOutput(self.camera.depth_image_32F_output_port(), "head_camera_depth_image")
        builder.ExportOutput(self.camera.label_image_output_port(), "head_camera_label_image")
        self.diagram = builder.Build()
        self.diagram.set_name("fetch_render_world")


# ----------------------------------------------------------------------------------------------
def make_render_world(builder, episode: Episode, scenario: FetchScenario):
    """The cameras' render-only world (models/render_world.py), not yet posed: a plant with
    the Fetch, the home and the objects in the simulation plant's order (so the same state
    layout, body indices and so render labels, which are body indices), without collision
    geometry, and the head camera's "vtk" renderer. Returns (RenderWorld, (fetch instance,
    {furniture name: body}, {object body name: body}))."""
    def add_models(plant, _scene_graph):
        return (add_fetch(plant), add_home(plant, episode.home, collision=False),
                add_objects(plant, episode.objects, collision=False))

    return render_world.add_render_world(builder, add_models,
                                         renderers={scenario.camera.renderer_name: RenderEngineVtkParams()})


def add_head_camera(builder, world: RenderWorld, scenario: FetchScenario):
    """The head RGB-D camera (scenario.camera: Drake's CameraConfig) in the render-only
    world; returns (RgbdSensor, Intrinsics). The images go to the systems through ports
    only: the LCM bus is a no-op bus, so ApplyCameraConfig adds no image publishers."""
    lcm_buses = ApplyLcmBusConfig({scenario.camera.lcm_bus: None}, builder)
    ApplyCameraConfig(config=scenario.camera, builder=builder, lcm_buses=lcm_buses, plant=world.plant,
                      scene_graph=world.scene_graph)
    camera = builder.GetSubsystemByName(f"rgbd_sensor_{scenario.camera.name}")
    return camera, Intrinsics.from_camera_info(camera.default_color_render_camera().core().intrinsics())
