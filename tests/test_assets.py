"""Third-party visual assets (models/assets.py): the package map resolves the repository's
pybullet_data copy, which holds every file read; the table and floor change only in their
visuals; the committed box meshes are what the generator writes; the distractor splits are
disjoint, load and render; the cache rebuilds."""
import json
import re

import numpy as np
import pytest
from pydrake.geometry import Box, Mesh, Role
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.framework import DiagramBuilder

from common.errors import UserError
from models import assets
from models.g1.scene import OBJECTS

# Everything but <visual> elements and comments, exactly as committed before the textures
# (models/objects/table.sdf and floor.sdf at the commit that added them): collision
# geometry, contact and inertial properties must never change with the looks.
NON_VISUAL = {
    "table": '<?xml version="1.0"?>\n<sdf version="1.9" xmlns:drake="http://drake.mit.edu">\n  <model name="table">\n    <link name="table">\n      <inertial><pose>0 0 -0.02 0 0 0</pose><mass>25.0</mass><inertia><ixx>3.00333</ixx><iyy>1.33667</iyy><izz>4.33333</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>\n      <collision name="top_collision"><pose>0 0 -0.02 0 0 0</pose><geometry><box><size>0.8 1.2 0.04</size></box></geometry><drake:proximity_properties><drake:rigid_hydroelastic/><drake:mesh_resolution_hint>0.02</drake:mesh_resolution_hint><drake:hunt_crossley_dissipation>3.0</drake:hunt_crossley_dissipation><drake:mu_dynamic>0.6</drake:mu_dynamic><drake:mu_static>0.6</drake:mu_static></drake:proximity_properties></collision>\n    </link>\n  </model>\n</sdf>\n',  # noqa: E501
    "floor": '<?xml version="1.0"?>\n<sdf version="1.9" xmlns:drake="http://drake.mit.edu">\n  <model name="floor">\n    <link name="floor">\n      <collision name="floor_collision"><pose>0 0 -0.05 0 0 0</pose><geometry><box><size>4 4 0.1</size></box></geometry><drake:proximity_properties><drake:rigid_hydroelastic/><drake:mesh_resolution_hint>0.5</drake:mesh_resolution_hint><drake:mu_dynamic>0.6</drake:mu_dynamic><drake:mu_static>0.6</drake:mu_static></drake:proximity_properties></collision>\n    </link>\n  </model>\n</sdf>\n',  # noqa: E501
}


def non_visual(text: str) -> str:
    text = re.sub(r"\n\s*<visual .*?</visual>", "", text)
    return re.sub(r"<!--.*?-->\n", "", text)


def test_package_map_resolves_pybullet_data_and_its_opaque_copies():
    parser = Parser(AddMultibodyPlantSceneGraph(DiagramBuilder(), 0.0)[0])
    assets.add_asset_packages(parser)
    assets.add_asset_packages(parser)  # idempotent
    pm = parser.package_map()
    assert (assets.Path(pm.GetPath("pybullet_data")) / "table" / "table.png").is_file()
    from PIL import Image

    for rel in assets.OPAQUE_TEXTURES:
        with Image.open(assets.Path(pm.GetPath(assets.OPAQUE)) / rel) as im:
            assert im.mode == "RGB"


def test_missing_pybullet_data_copy_is_one_user_error(monkeypatch, tmp_path):
    monkeypatch.setattr(assets, "DATA", tmp_path / "nope")
    with pytest.raises(UserError, match=f"{tmp_path / 'nope'}: missing") as e:
        assets.pybullet_data_path()
    assert "\n" not in str(e.value)


def test_every_file_the_assets_read_is_in_the_repository_copy():
    """The table and floor textures, each distractor mesh, its MTL and texture maps and the
    URDF its colour comes from: all in models/objects/pybullet_data, nothing from a package."""
    data = assets.pybullet_data_path()
    assert data.is_relative_to(assets.REPO)
    needed = {*assets.OPAQUE_TEXTURES, "LICENSE.txt", "domino/license.txt"}
    for spec in assets.distractor_specs(data):
        needed.add(spec.rel)
        if spec.name.startswith("random_"):
            needed.add(spec.rel.replace(".obj", ".urdf"))
    for rel in sorted(needed):
        assert (data / rel).is_file(), rel


def test_the_copy_is_what_its_file_list_records():
    import hashlib

    data = assets.pybullet_data_path()
    listed = dict(reversed(line.split("  ", 1)) for line in (data / "FILES.sha256").read_text().splitlines())
    present = {str(p.relative_to(data)) for p in data.rglob("*") if p.is_file()} - {"FILES.sha256"}
    assert set(listed) == present
    for rel, digest in listed.items():
        assert hashlib.sha256((data / rel).read_bytes()).hexdigest() == digest, rel


@pytest.mark.parametrize("name", ["table", "floor"])
def test_only_visuals_changed_and_textures_reach_the_camera_only(name):
    assert non_visual((OBJECTS / f"{name}.sdf").read_text(encoding="utf-8")) == NON_VISUAL[name]
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(builder, 0.0)
    parser = Parser(plant)
    assets.add_asset_packages(parser)
    parser.AddModels(str(OBJECTS / f"{name}.sdf"))
    plant.Finalize()
    inspector = sg.model_inspector()
    perception = inspector.GetAllGeometryIds(Role.kPerception)
    illustration = inspector.GetAllGeometryIds(Role.kIllustration)
    assert perception and len(perception) == len(illustration)
    assert not set(perception) & set(illustration)
    for g in perception:  # our textured meshes, with a package texture that exists
        assert isinstance(inspector.GetShape(g), Mesh)
        texture = inspector.GetPerceptionProperties(g).GetProperty("phong", "diffuse_map")
        assert assets.Path(texture).is_file(), texture
    for g in illustration:  # Meshcat: the plain boxes as before
        assert isinstance(inspector.GetShape(g), Box)
    (collision,) = inspector.GetAllGeometryIds(Role.kProximity)
    assert isinstance(inspector.GetShape(collision), Box)


def test_committed_box_meshes_are_the_generators_output(tmp_path):
    for path in assets.write_box_meshes(tmp_path):
        assert path.read_text() == (assets.MESHES / path.name).read_text(), path.name


def test_box_mesh_uvs_stay_in_one_texture_and_normals_point_out():
    text = assets.textured_box_obj((4.0, 4.0, 0.1), (1.0, 1.0), (0, 1, 2))
    uv = np.array([[float(x) for x in line.split()[1:]] for line in text.splitlines() if line.startswith("vt ")])
    assert uv.min() >= 0.0 and uv.max() <= 1.0
    v = np.array([[float(x) for x in line.split()[1:]] for line in text.splitlines() if line.startswith("v ")])
    vn = np.array([[float(x) for x in line.split()[1:]] for line in text.splitlines() if line.startswith("vn ")])
    for line in (line for line in text.splitlines() if line.startswith("f ")):
        idx = [tuple(int(i) - 1 for i in c.split("/")) for c in line.split()[1:]]
        a, b, c = (v[i[0]] for i in idx)
        assert np.dot(np.cross(b - a, c - a), vn[idx[0][2]]) > 0  # counter-clockwise from outside
    assert np.allclose(v.min(axis=0), [-2, -2, -0.05]) and np.allclose(v.max(axis=0), [2, 2, 0.05])


def test_distractor_splits_are_disjoint_sized_and_render():
    test, train = assets.unseen_distractors(), assets.train_distractors()
    assert len(test) >= 30 and len(train) >= 30
    assert not {a.name for a in test} & {a.name for a in train}
    assert not {a.source for a in test} & {a.source for a in train}
    for a in test + train:
        assert a.path.is_file() and a.licence in (assets.ZLIB, assets.DOMINO, assets.DUCK)
        assert 0.05 - 1e-6 <= max(a.size) <= 0.15 + 1e-6, (a.name, a.size)
    assert [a.name for a in assets.unseen_distractors(3)] == [a.name for a in test[:3]]
    with pytest.raises(UserError):
        assets.distractors("val")
    # All of them at once in one plant, drawn in one image.
    from pydrake.geometry import (
        ClippingRange,
        ColorRenderCamera,
        MakeRenderEngineVtk,
        RenderCameraCore,
        RenderEngineVtkParams,
    )
    from pydrake.math import RollPitchYaw
    from pydrake.systems.sensors import CameraInfo

    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(builder, 0.0)
    bodies = []
    for a in test + train:
        body = plant.AddRigidBody(a.name, plant.AddModelInstance(a.name), SpatialInertia.SolidSphereWithMass(0.1, 0.05))
        assets.register_distractor(plant, body, a)
        bodies.append(body)
    plant.Finalize()
    sg.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    for k, body in enumerate(bodies):
        plant.SetFreeBodyPose(plant.GetMyMutableContextFromRoot(ctx), body,
                              RigidTransform([0.2 * (k % 10) - 0.9, 0.2 * (k // 10) - 0.9, 0.0]))
    camera = ColorRenderCamera(RenderCameraCore("vtk", CameraInfo(320, 320, 1.2), ClippingRange(0.1, 5.0),
                                                RigidTransform()), False)
    query = sg.get_query_output_port().Eval(sg.GetMyContextFromRoot(ctx))
    rgb = query.RenderColorImage(camera, sg.world_frame_id(),
                                 RigidTransform(RollPitchYaw(np.pi, 0, 0), [0, 0, 2.0])).data[:, :, :3]
    assert (np.abs(rgb.astype(int) - rgb[0, 0].astype(int)).sum(axis=2) > 12).mean() > 0.05


def test_distractor_cache_is_rebuilt_when_deleted(tmp_path, capsys):
    specs = [s for s in assets.distractor_specs() if s.name in ("duck", "random_000", "mug")]
    root = tmp_path / "cache"
    manifest = assets.distractor_cache(root, specs)
    first = json.loads(manifest.read_text())["assets"]
    assert [e["name"] for e in first] == ["duck", "mug", "random_000"]
    assert "3 of 3 load and render" in capsys.readouterr().out
    stamp = manifest.stat().st_mtime_ns
    assert assets.distractor_cache(root, specs) == manifest and manifest.stat().st_mtime_ns == stamp  # reused
    assets.shutil.rmtree(root)
    manifest = assets.distractor_cache(root, specs)
    assert json.loads(manifest.read_text())["assets"] == first
    assert [a.name for a in assets.unseen_distractors(root=root)] == ["duck", "random_000"]
    assert not list(root.glob(".*"))  # no temporary directories left behind
