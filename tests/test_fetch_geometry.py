"""Camera geometry against Drake's renderer: 3D point -> pixel -> depth image -> 3D within 1 cm,
and the box + depth grasp estimate on a rendered object."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.geometry import (
    Box,
    ClippingRange,
    ColorRenderCamera,
    Cylinder,
    DepthRange,
    DepthRenderCamera,
    MakeRenderEngineVtk,
    RenderCameraCore,
    RenderEngineVtkParams,
    Sphere,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from skills.fetch.geometry import Intrinsics, backproject, estimate_grasp, project
from vlm.fetch.owmm_schema import pixels_to_box

W, H, FOV = 320, 240, math.radians(50)
X_WC = RigidTransform(RollPitchYaw(-math.pi / 2 - 0.8, 0, -math.pi / 2), [0.0, 0.0, 1.4])
TABLE_TOP = 0.75
CYL = (0.8, 0.05, 0.04, 0.10)  # x, y, radius, height


@pytest.fixture(scope="module")
def rendered():
    b = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(b, 0.0)
    sg.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    w = plant.world_body()
    plant.RegisterVisualGeometry(w, RigidTransform([0.9, 0, TABLE_TOP - 0.02]), Box(0.8, 1.2, 0.04), "table",
                                 [0.6, 0.4, 0.3, 1])
    x, y, r, h = CYL
    plant.RegisterVisualGeometry(w, RigidTransform([x, y, TABLE_TOP + h / 2]), Cylinder(r, h), "mug",
                                 [0.9, 0.1, 0.1, 1])
    plant.Finalize()
    core = RenderCameraCore("vtk", CameraInfo(W, H, FOV), ClippingRange(0.05, 10), RigidTransform())
    cam = b.AddSystem(RgbdSensor(sg.world_frame_id(), X_WC, ColorRenderCamera(core),
                                 DepthRenderCamera(core, DepthRange(0.05, 8))))
    b.Connect(sg.get_query_output_port(), cam.query_object_input_port())
    d = b.Build()
    ctx = d.CreateDefaultContext()
    depth = np.array(cam.depth_image_32F_output_port().Eval(cam.GetMyContextFromRoot(ctx)).data)[:, :, 0]
    return Intrinsics.from_fov_y(W, H, FOV), X_WC.GetAsMatrix4(), depth


def test_projection_and_backprojection_are_inverse_analytically():
    K = Intrinsics.from_fov_y(640, 480, FOV)
    rng = np.random.default_rng(0)
    X = X_WC.GetAsMatrix4()
    for _ in range(50):
        p = np.array([rng.uniform(0.5, 2.0), rng.uniform(-0.5, 0.5), rng.uniform(0.3, 1.0)])
        u, v, z = project(K, X, p)
        assert np.linalg.norm(backproject(K, X, u, v, z) - p) < 1e-9


def test_round_trip_through_a_rendered_depth_image_is_within_one_centimetre(rendered):
    K, X, depth = rendered
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(40):
        p = np.array([rng.uniform(0.6, 1.2), rng.uniform(-0.4, 0.4), TABLE_TOP])
        if math.hypot(p[0] - CYL[0], p[1] - CYL[1]) < 0.1:
            continue  # behind / under the mug
        u, v, _ = project(K, X, p)
        if not (0 <= u < W - 1 and 0 <= v < H - 1):
            continue
        iu, iv = int(round(u)), int(round(v))
        q = backproject(K, X, iu, iv, float(depth[iv, iu]))
        # Same pixel centre: compare with the table-plane point seen through that pixel centre.
        assert abs(q[2] - TABLE_TOP) < 0.01, q
        assert np.linalg.norm(q[:2] - p[:2]) < 0.01 + 0.005 * np.linalg.norm(p - X[:3, 3])
        checked += 1
    assert checked >= 15


def test_grasp_estimate_from_box_and_depth_finds_the_object_axis(rendered):
    K, X, depth = rendered
    x, y, r, h = CYL
    corners = [project(K, X, (x + dx, y + dy, TABLE_TOP + dz)) for dx in (-r, r) for dy in (-r, r) for dz in (0, h)]
    us = [c[0] for c in corners]
    vs = [c[1] for c in corners]
    box = pixels_to_box(int(min(us)), int(min(vs)), int(max(us)) + 1, int(max(vs)) + 1, W, H)
    g = estimate_grasp(K, X, depth, box)
    assert g is not None
    assert math.hypot(g.p_WG[0] - x, g.p_WG[1] - y) < 0.01
    assert abs(g.surface_z - TABLE_TOP) < 0.01 and abs(g.top_z - (TABLE_TOP + h)) < 0.01
    assert TABLE_TOP + 0.02 < g.p_WG[2] < TABLE_TOP + h


def test_grasp_estimate_on_a_bare_surface_is_none(rendered):
    K, X, depth = rendered
    u, v, _ = project(K, X, (0.9, -0.4, TABLE_TOP))
    box = pixels_to_box(int(u) - 5, int(v) - 5, int(u) + 5, int(v) + 5, W, H)
    assert estimate_grasp(K, X, depth, box) is None


# -- grasp yaw, sphere equator and obstacle height (seeds 900052 / 900073) ----------
def render_scene(items, width=W, height=H):
    """Depth image of a table top plus `items` [(shape, RigidTransform)] from X_WC."""
    b = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(b, 0.0)
    sg.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    w = plant.world_body()
    plant.RegisterVisualGeometry(w, RigidTransform([0.9, 0, TABLE_TOP - 0.02]), Box(0.8, 1.2, 0.04), "table",
                                 [0.6, 0.4, 0.3, 1])
    for k, (shape, X) in enumerate(items):
        plant.RegisterVisualGeometry(w, X, shape, f"item_{k}", [0.9, 0.1, 0.1, 1])
    plant.Finalize()
    core = RenderCameraCore("vtk", CameraInfo(width, height, FOV), ClippingRange(0.05, 10), RigidTransform())
    cam = b.AddSystem(RgbdSensor(sg.world_frame_id(), X_WC, ColorRenderCamera(core),
                                 DepthRenderCamera(core, DepthRange(0.05, 8))))
    b.Connect(sg.get_query_output_port(), cam.query_object_input_port())
    d = b.Build()
    ctx = d.CreateDefaultContext()
    depth = np.array(cam.depth_image_32F_output_port().Eval(cam.GetMyContextFromRoot(ctx)).data)[:, :, 0]
    return Intrinsics.from_fov_y(width, height, FOV), X_WC.GetAsMatrix4(), depth


def box_around(K, X, centre, half_xy, h):
    x, y = centre
    corners = [project(K, X, (x + dx, y + dy, TABLE_TOP + dz)) for dx in (-half_xy, half_xy)
               for dy in (-half_xy, half_xy) for dz in (0, h)]
    us = [c[0] for c in corners]
    vs = [c[1] for c in corners]
    return pixels_to_box(int(min(us)), int(min(vs)), int(max(us)) + 1, int(max(vs)) + 1, K.width, K.height)


def closing_direction(yaw):
    return np.array([-math.sin(yaw), math.cos(yaw)])


@pytest.mark.parametrize("size, yaw", [((0.047, 0.047, 0.047), 0.75),    # seed 900052's cube, turned
                                       ((0.060, 0.045, 0.180), 1.0),     # a cereal box
                                       ((0.065, 0.040, 0.055), -0.4)])   # a sponge
def test_grasp_yaw_closes_the_fingers_across_a_turned_box(size, yaw):
    from skills.fetch.geometry import estimate_grasp
    x, y = 0.85, 0.02
    K, X, depth = render_scene([(Box(*size), RigidTransform(RollPitchYaw(0, 0, yaw), [x, y, TABLE_TOP + size[2] / 2]))],
                               width=640, height=480)
    g = estimate_grasp(K, X, depth, box_around(K, X, (x, y), 0.05, size[2]), base_yaw=0.0)
    assert g is not None and g.top_shape == "rectangle" and g.yaw is not None
    assert abs(g.yaw) <= math.pi / 2 + 1e-9  # the equivalent yaw nearest the base's
    # The fingers close along one of the box's sides: the short one unless it is square.
    short = (np.array([-math.sin(yaw), math.cos(yaw)]) if size[1] <= size[0]
             else np.array([math.cos(yaw), math.sin(yaw)]))
    c = closing_direction(g.yaw)
    if abs(size[0] - size[1]) < 1e-6:
        side_b = np.array([short[1], -short[0]])
        assert max(abs(c @ short), abs(c @ side_b)) > math.cos(math.radians(4))
    else:
        assert abs(c @ short) > math.cos(math.radians(4)), (math.degrees(g.yaw), yaw)
        assert abs(g.width - min(size[:2])) < 0.006
    assert math.hypot(g.p_WG[0] - x, g.p_WG[1] - y) < 0.006  # the top face's centre
    assert g.clear_z is None  # nothing else around


def test_round_objects_keep_the_arms_yaw_and_a_sphere_is_grasped_at_its_equator():
    from skills.fetch.geometry import estimate_grasp
    K, X, depth = render_scene([(Cylinder(0.04, 0.10), RigidTransform([0.85, -0.15, TABLE_TOP + 0.05])),
                                (Sphere(0.037), RigidTransform([0.85, 0.15, TABLE_TOP + 0.037]))],
                               width=640, height=480)
    cyl = estimate_grasp(K, X, depth, box_around(K, X, (0.85, -0.15), 0.045, 0.10), base_yaw=0.0)
    assert cyl.top_shape == "round" and not cyl.sphere and cyl.yaw is None
    sph = estimate_grasp(K, X, depth, box_around(K, X, (0.85, 0.15), 0.04, 0.074), base_yaw=0.0)
    assert sph.top_shape == "round" and sph.sphere and sph.yaw is None
    assert abs(sph.p_WG[2] - (TABLE_TOP + 0.037)) < 0.008  # the equator (+5 mm): the pads touch there
    assert math.hypot(sph.p_WG[0] - 0.85, sph.p_WG[1] - 0.15) < 0.008


def test_a_tall_board_beside_a_sphere_sets_the_clearance_height_and_turns_the_fingers_away():
    # Seed 900073: a peach on a bed 0.125 m from the 0.9 m headboard, on the arm's side.
    from skills.fetch.geometry import estimate_grasp, gripper_clearance
    board_top = 0.90
    x, y = 0.85, 0.0
    board = (Box(0.5, 0.08, board_top - TABLE_TOP),
             RigidTransform([x + 0.05, y - 0.125 - 0.04, (board_top + TABLE_TOP) / 2]))
    K, X, depth = render_scene([(Sphere(0.037), RigidTransform([x, y, TABLE_TOP + 0.037])), board],
                               width=640, height=480)
    g = estimate_grasp(K, X, depth, box_around(K, X, (x, y), 0.04, 0.074), base_yaw=0.0)
    assert g is not None and g.sphere
    assert g.clear_z is not None and abs(g.clear_z - board_top) < 0.01
    # At yaw 0 the open fingers reach 0.068 m towards the board (0.057 m clearance): enough,
    # so the arm's own yaw is kept.
    assert g.yaw is None
    # Closer (0.09 m): the fingers turn to close along the board.
    board = (Box(0.5, 0.08, board_top - TABLE_TOP),
             RigidTransform([x + 0.05, y - 0.09 - 0.04, (board_top + TABLE_TOP) / 2]))
    K, X, depth = render_scene([(Sphere(0.037), RigidTransform([x, y, TABLE_TOP + 0.037])), board],
                               width=640, height=480)
    g = estimate_grasp(K, X, depth, box_around(K, X, (x, y), 0.04, 0.074), base_yaw=0.0)
    assert g.yaw is not None and abs(closing_direction(g.yaw) @ np.array([0.0, 1.0])) < 0.5
    assert gripper_clearance(np.array([[x, y - 0.09]]), (x, y), g.yaw) >= 0.03


def test_obstacles_behind_the_object_do_not_raise_the_clearance_height():
    # A wall 0.2 m behind the object (seen from the camera) is not on the arm's way.
    from skills.fetch.geometry import estimate_grasp
    x, y = 0.85, 0.0
    wall = (Box(0.05, 1.0, 1.0), RigidTransform([x + 0.2 + 0.025, y, TABLE_TOP + 0.5]))
    K, X, depth = render_scene([(Cylinder(0.04, 0.10), RigidTransform([x, y, TABLE_TOP + 0.05])), wall],
                               width=640, height=480)
    g = estimate_grasp(K, X, depth, box_around(K, X, (x, y), 0.045, 0.10), base_yaw=0.0)
    assert g is not None and g.clear_z is None


def test_the_swing_region_reaches_a_headboard_end_but_leaves_the_robots_own_arm_out():
    # Seed 900160: a bottle on a bed 0.34 m from the end of the 0.9 m headboard, on the side
    # the arm swings back to its carry posture. The robot's own arm in the view (here a box
    # near the robot's base axis) is not an obstacle.
    from skills.fetch.geometry import obstacle_height
    x, y = 0.85, 0.0
    headboard = (Box(0.08, 0.5, 0.9 - TABLE_TOP), RigidTransform([x - 0.2, y - 0.30 - 0.25, (0.9 + TABLE_TOP) / 2]))
    robot_xy = (0.25, 0.0)  # the base axis 0.6 m from the bottle, 0.53 m from the headboard's end
    arm = (Box(0.08, 0.08, 0.2), RigidTransform([robot_xy[0] + 0.30, robot_xy[1] - 0.15, 1.0]))
    K, X, depth = render_scene([(Cylinder(0.034, 0.19), RigidTransform([x, y, TABLE_TOP + 0.095])), headboard, arm],
                               width=640, height=480)
    z = obstacle_height(K, X, depth, (x, y, TABLE_TOP), core=0.05, robot_xy=robot_xy)
    assert z is not None and abs(z - 0.9) < 0.01
    # The arm alone would count without the robot's position.
    K, X, depth = render_scene([(Cylinder(0.034, 0.19), RigidTransform([x, y, TABLE_TOP + 0.095])), arm],
                               width=640, height=480)
    assert obstacle_height(K, X, depth, (x, y, TABLE_TOP), core=0.05, robot_xy=robot_xy) is None
    assert obstacle_height(K, X, depth, (x, y, TABLE_TOP), core=0.05) is not None


def test_a_box_that_cuts_off_the_objects_bottom_still_finds_the_table_as_the_surface():
    """An agent's box can be tighter than the object (seed 900045: a 18.4 cm carton whose box
    stops above its bottom, so the box holds no table pixel). The surface is still the table
    and the grasp `grasp_depth` below the top."""
    size, yaw, (x, y) = (0.069, 0.069, 0.184), 0.74, (0.85, 0.02)
    K, X, depth = render_scene([(Box(*size), RigidTransform(RollPitchYaw(0, 0, yaw), [x, y, TABLE_TOP + size[2] / 2]))],
                               width=640, height=480)
    corners = [project(K, X, (x + dx, y + dy, TABLE_TOP + dz)) for dx in (-0.049, 0.049) for dy in (-0.049, 0.049)
               for dz in (0.3 * size[2], size[2])]
    us, vs = [c[0] for c in corners], [c[1] for c in corners]
    box = pixels_to_box(int(min(us)), int(min(vs)), int(max(us)) + 1, int(max(vs)) + 1, K.width, K.height)
    g = estimate_grasp(K, X, depth, box, base_yaw=0.0)
    assert g is not None and g.top_shape == "rectangle"
    assert abs(g.surface_z - TABLE_TOP) < 0.01
    assert abs(g.p_WG[2] - (g.top_z - 0.035)) < 0.005
