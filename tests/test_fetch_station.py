"""The Fetch station Diagram: the ports it exports (the names the pipeline connects to), their
sizes (from the plant), the head camera built from Drake's CameraConfig, and the top-level
diagram's exported ports."""
from __future__ import annotations

import pytest
from pydrake.systems.framework import PortDataType
from pydrake.systems.sensors import CameraConfig

from diagrams.fetch.pipeline import build_fetch_pipeline
from diagrams.fetch.station import INPUTS, OUTPUTS, build_fetch_station
from scenarios.fetch.homes import single_table_episode
from scenarios.fetch.schema import FetchScenario
from vlm.fetch.observation import ReplayPolicy


def small_scenario():
    sc = FetchScenario()
    sc.camera.width, sc.camera.height = 64, 48
    return sc


@pytest.fixture(scope="module")
def station():
    return build_fetch_station(episode=single_table_episode(), scenario=small_scenario())


def names(ports):
    return [p.get_name() for p in ports]


def test_the_station_exports_the_ports_the_pipeline_uses(station):
    assert station.diagram.get_name() == "fetch_station"
    assert names(station.diagram.get_input_port(i) for i in range(station.diagram.num_input_ports())) == list(INPUTS)
    assert names(station.diagram.get_output_port(i) for i in range(station.diagram.num_output_ports())) == list(OUTPUTS)
    assert set(INPUTS) == {"fetch_desired_state"}
    assert {"fetch_state", "world_state", "head_camera_color_image", "head_camera_depth_image",
            "head_camera_label_image", "body_poses", "contact_results", "query_object"} <= set(OUTPUTS)


def test_the_station_port_sizes_come_from_the_plant(station):
    plant, fetch = station.plant, station.fetch
    diagram = station.diagram
    assert diagram.GetInputPort("fetch_desired_state").size() == plant.get_desired_state_input_port(fetch).size()
    assert diagram.GetOutputPort("fetch_state").size() == plant.num_multibody_states(fetch) == station.fetch_state_size
    assert diagram.GetOutputPort("world_state").size() == plant.num_multibody_states() == station.world_state_size
    assert station.fetch_nq == plant.num_positions(fetch)
    assert station.fetch_num_actuators == plant.get_actuation_input_port(fetch).size()
    for name in ("head_camera_color_image", "head_camera_depth_image", "head_camera_label_image", "body_poses",
                 "contact_results", "query_object"):
        assert station.diagram.GetOutputPort(name).get_data_type() == PortDataType.kAbstractValued


def test_the_head_camera_is_drakes_camera_config_applied(station):
    assert isinstance(station.scenario.camera, CameraConfig)
    context = station.diagram.CreateDefaultContext()
    image = station.diagram.GetOutputPort("head_camera_depth_image").Eval(context)
    assert (image.width(), image.height()) == (64, 48)
    K = station.intrinsics
    info = station.camera.default_depth_render_camera().core().intrinsics()
    assert (K.width, K.height, K.fx, K.cx) == (64, 48, info.focal_x(), info.center_x())
    # Images travel by port only: no LCM image publishers in the station.
    assert not [s for s in station.diagram.GetSystems() if "Lcm" in type(s).__name__]


def test_the_pipeline_exports_its_results_and_without_an_agent_the_skill_commands():
    sc = small_scenario()
    with_agent = build_fetch_pipeline(episode=single_table_episode(), scenario=sc, policy=ReplayPolicy([])).diagram
    assert with_agent.get_name() == "fetch_home"
    outputs = names(with_agent.get_output_port(i) for i in range(with_agent.num_output_ports()))
    assert {"flags", "status", "action", "fetch_state", "body_poses"} <= set(outputs)
    assert with_agent.num_input_ports() == 0
    skills = build_fetch_pipeline(episode=single_table_episode(), scenario=sc).diagram
    assert names(skills.get_input_port(i) for i in range(skills.num_input_ports())) == ["nav_command", "arm_command"]
    outputs = names(skills.get_output_port(i) for i in range(skills.num_output_ports()))
    assert {"nav_state", "arm_state", "fetch_state"} <= set(outputs) and "flags" not in outputs


def test_only_the_render_world_renders_and_the_cameras_still_see_the_scene(station):
    """The simulation SceneGraph holds no renderer (its contact queries update no render
    poses); the head camera looks at the render-only SceneGraph, posed from the plant's
    state, and still sees the home: a varied colour image, finite depth where the floor is,
    and render labels that are the simulation plant's body indices."""
    import numpy as np
    from pydrake.geometry import RenderLabel, SceneGraph

    assert station.scene_graph.RendererCount() == 0
    assert station.render_scene_graph.HasRenderer(station.scenario.camera.renderer_name)
    renderers = [s for s in station.diagram.GetSystems() if isinstance(s, SceneGraph) and s.RendererCount() > 0]
    assert renderers == [station.render_scene_graph]
    assert station.render_plant.GetPositionNames() == station.plant.GetPositionNames()
    context = station.diagram.CreateDefaultContext()
    rgb = np.asarray(station.diagram.GetOutputPort("head_camera_color_image").Eval(context).data)[:, :, :3].copy()
    depth = np.asarray(station.diagram.GetOutputPort("head_camera_depth_image").Eval(context).data)[:, :, 0]
    label = np.asarray(station.diagram.GetOutputPort("head_camera_label_image").Eval(context).data)[:, :, 0]
    assert rgb.reshape(-1, 3).std(axis=0).max() > 5.0
    # The floor (the world body's visuals, label 0) fills part of the view, at finite depth.
    floor = depth[label == int(station.plant.world_body().index())]
    assert floor.size > 0.05 * depth.size
    assert np.isfinite(floor).all() and (floor > 0.3).all() and (floor < 10.0).all()
    bodies = set(range(station.plant.num_bodies()))  # render labels are body indices
    seen = set(np.unique(label).tolist())
    reserved = {int(RenderLabel.kEmpty), int(RenderLabel.kDontCare), int(RenderLabel.kDoNotRender)}
    assert seen & bodies and seen <= bodies | reserved
    # The render world follows the simulation plant's state: turning the base turns the view.
    pc = station.plant.GetMyMutableContextFromRoot(context)
    yaw = station.plant.GetJointByName("base_yaw_joint", station.fetch)
    yaw.set_angle(pc, yaw.get_angle(pc) + 1.5)
    turned = np.asarray(station.diagram.GetOutputPort("head_camera_color_image").Eval(context).data)[:, :, :3]
    assert np.abs(turned.astype(int) - rgb.astype(int)).mean() > 1.0


def test_the_grasp_contact_is_soft_pads_on_a_rigid_target_that_stands_on_feet(station):
    """The target is rigid-hydroelastic and the finger pads compliant, so the grasp patch is
    soft-rigid (never two tetrahedral meshes intersected per step); it stands on four
    point-contact feet just below its bottom (one point contact alone lets a flat bottom
    rock); the other objects are point contact; the furniture is rigid-hydroelastic."""
    from pydrake.geometry import Role, Sphere

    plant, inspector = station.plant, station.scene_graph.model_inspector()

    def kind(gid):
        props = inspector.GetProperties(gid, Role.kProximity)
        if not props.HasProperty("hydroelastic", "compliance_type"):
            return "point"
        return "compliant" if props.HasProperty("hydroelastic", "hydroelastic_modulus") else "rigid"

    def kinds(body):
        return {kind(g) for g in plant.GetCollisionGeometriesForBody(body)}

    target = station.object_bodies[station.episode.target]
    geometries = plant.GetCollisionGeometriesForBody(target)
    main = [g for g in geometries if kind(g) == "rigid"]
    feet = [g for g in geometries if kind(g) == "point"]
    assert len(main) == 1 and len(feet) == 4 and len(geometries) == 5
    assert all(isinstance(inspector.GetShape(g), Sphere) for g in feet)
    placed = next(o for o in station.episode.objects if o.body == station.episode.target)
    bottom = -placed.height / 2
    for g in feet:
        radius = inspector.GetShape(g).radius()
        z = inspector.GetPoseInFrame(g).translation()[2]
        assert bottom - 0.002 < z - radius < bottom  # each foot's bottom just below the object's
    others = [b for name, b in station.object_bodies.items() if name != station.episode.target]
    assert all(kinds(b) == {"point"} for b in others)
    pads = {k for name in ("r_gripper_finger_link", "l_gripper_finger_link")
            for k in kinds(plant.GetBodyByName(name, station.fetch))}
    assert pads == {"compliant"}
    assert all(kinds(b) == {"rigid"} for b in station.furniture_bodies.values())


def test_the_target_rests_still_on_its_feet(station):
    """With the robot holding still, the target standing on the table does not creep or
    rock (on the one point contact of a rigid flat bottom, a resting cylinder moved at
    ~3 cm/s)."""
    import numpy as np
    from pydrake.systems.analysis import Simulator

    context = station.diagram.CreateDefaultContext()
    plant = station.plant
    pc = plant.GetMyContextFromRoot(context)
    q = plant.GetPositions(pc, station.fetch)
    station.diagram.GetInputPort("fetch_desired_state").FixValue(context, np.concatenate([q, np.zeros(len(q))]))
    target = station.object_bodies[station.episode.target]
    p0 = target.EvalPoseInWorld(pc).translation().copy()
    simulator = Simulator(station.diagram, context)
    speeds = []
    for t in np.arange(0.1, 1.01, 0.1):
        simulator.AdvanceTo(t)
        speeds.append(np.linalg.norm(target.EvalSpatialVelocityInWorld(pc).translational()))
    assert max(speeds[2:]) < 2e-3, speeds
    assert np.linalg.norm(target.EvalPoseInWorld(pc).translation() - p0) < 2e-3
