"""Camera geometry against Drake's renderer: 3D point -> pixel -> depth image -> 3D within 1 cm,
and the box + depth grasp estimate on a rendered object."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.geometry import (ClippingRange, ColorRenderCamera, DepthRange, DepthRenderCamera, MakeRenderEngineVtk,
                              RenderCameraCore, RenderEngineVtkParams, Box, Cylinder)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from systems.fetch_geometry import Intrinsics, backproject, estimate_grasp, project
from vlm.owmm_schema import pixels_to_box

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
    plant.RegisterVisualGeometry(w, RigidTransform([0.9, 0, TABLE_TOP - 0.02]), Box(0.8, 1.2, 0.04), "table", [0.6, 0.4, 0.3, 1])
    x, y, r, h = CYL
    plant.RegisterVisualGeometry(w, RigidTransform([x, y, TABLE_TOP + h / 2]), Cylinder(r, h), "mug", [0.9, 0.1, 0.1, 1])
    plant.Finalize()
    core = RenderCameraCore("vtk", CameraInfo(W, H, FOV), ClippingRange(0.05, 10), RigidTransform())
    cam = b.AddSystem(RgbdSensor(sg.world_frame_id(), X_WC, ColorRenderCamera(core), DepthRenderCamera(core, DepthRange(0.05, 8))))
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
    us = [c[0] for c in corners]; vs = [c[1] for c in corners]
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
