#!/usr/bin/env python3
"""Converts the Fetch MJCF of gymnasium-robotics 1.4.2 into a Drake URDF.

Source: the installed package's `envs/assets/` (installed without its dependencies;
models/fetch/ASSETS.md gives the files' origin and licences, which is why they are not kept
in this repository): `fetch/robot.xml` (body tree, joint axes, ranges, `ref` offsets,
inertias), `fetch/shared.xml` (mesh files, colours) and `stls/fetch/*.stl`. Output, in
`models/fetch/generated/` (gitignored, see models/fetch/.gitignore; regenerated on first use
by `ensure_fetch_urdf()`; deterministic):

- `fetch.urdf`: the robot for Drake. Root link `base_origin` (the builder welds it to the
  world), then the actuated base: prismatic `base_x_joint`, prismatic `base_y_joint`,
  revolute `base_yaw_joint`, then the MJCF tree from `base_link`. Every joint has a
  `<transmission>`, so the plant gets an actuator per joint (the builder sets
  `PdControllerGains`).
- `meshes/*.obj`: the MJCF's STL meshes as OBJ (visual only; Drake 1.51 rejects STL).

What is taken verbatim from the MJCF: the kinematic tree, joint axes, limits, the
head tilt joint's `ref` (folded into the joint origin so that Drake's q equals MuJoCo's
qpos), link masses and inertias of the arm, torso and head. What is ours (documented
deviations): collision geometry is primitives (boxes from each STL's bounding box in its
link frame, a cylinder for the base, the MJCF's own finger boxes); the MJCF's finger
inertia (4 kg, 0.1 kg m^2, a MuJoCo stabiliser) is replaced by the real Fetch finger mass
(0.08 kg); damping and effort limits follow the published Fetch URDF (fetch_ros) where it
has them, the MJCF's mocap-era dampings (1e11, 1e7) are dropped.

Run: `python -m models.fetch.convert_fetch` (or import and call `ensure_fetch_urdf()`).
"""
from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis, Quaternion
from pydrake.math import RollPitchYaw, RotationMatrix

from common.errors import UserError
from common.jsonio import write_text_atomic

HERE = Path(__file__).resolve().parent
GENERATED = HERE / "generated"
URDF_PATH = GENERATED / "fetch.urdf"
# Bump when the output format changes so stale generated files are rebuilt.
FORMAT_VERSION = "6"

# Effort limits [N or N m] and joint damping [N s/m or N m s/rad]. Arm/head/torso values are
# those of the published Fetch URDF (fetch_ros/fetch_description); base values are ours.
EFFORT = {
    "base_x_joint": 2000.0, "base_y_joint": 2000.0, "base_yaw_joint": 1000.0,
    "torso_lift_joint": 450.0, "head_pan_joint": 10.0, "head_tilt_joint": 10.0,
    "shoulder_pan_joint": 33.82, "shoulder_lift_joint": 131.76, "upperarm_roll_joint": 76.94,
    "elbow_flex_joint": 66.18, "forearm_roll_joint": 29.35, "wrist_flex_joint": 25.7,
    "wrist_roll_joint": 7.36, "r_gripper_finger_joint": 60.0, "l_gripper_finger_joint": 60.0,
}
DAMPING = {
    "torso_lift_joint": 100.0, "head_pan_joint": 0.5, "head_tilt_joint": 0.5,
    "shoulder_pan_joint": 1.0, "shoulder_lift_joint": 1.0, "upperarm_roll_joint": 1.0,
    "elbow_flex_joint": 1.0, "forearm_roll_joint": 1.0, "wrist_flex_joint": 1.0,
    "wrist_roll_joint": 1.0, "r_gripper_finger_joint": 5.0, "l_gripper_finger_joint": 5.0,
}
# Reflected rotor inertia [kg m^2] (URDF drake:rotor_inertia, gear ratio 1); keeps the light
# distal links well conditioned in the discrete solver. The MJCF uses armature=1 similarly.
ARMATURE = 0.05
FINGER_MASS = 0.08
# MuJoCo bodies we skip (mocap target, external camera).
SKIP_BODIES = {"robot0:mocap", "robot0:external_camera_body_0"}
# Links that get no collision geometry (internal to the base or sensors).
NO_COLLISION = {"estop_link", "laser_link", "head_camera_link", "head_camera_rgb_frame",
                "head_camera_rgb_optical_frame", "head_camera_depth_frame",
                "head_camera_depth_optical_frame", "gripper_camera_link",
                "gripper_camera_rgb_frame", "gripper_camera_rgb_optical_frame",
                "gripper_camera_depth_frame", "gripper_camera_depth_optical_frame",
                "torso_fixed_link"}
FINGER_CONTACT = """
      <drake:proximity_properties>
        <drake:compliant_hydroelastic/>
        <drake:hydroelastic_modulus value="5e6"/>
        <drake:hunt_crossley_dissipation value="5"/>
        <drake:mu_dynamic value="1.0"/>
        <drake:mu_static value="1.0"/>
      </drake:proximity_properties>"""


GYMNASIUM_ROBOTICS = "gymnasium-robotics==1.4.2"   # installed by `make setup` with --no-deps


def mjcf_dir() -> Path:
    """The installed gymnasium-robotics Fetch MJCF directory (`envs/assets/fetch`; its meshes
    are in `../stls/fetch`), or a one-line UserError. The package is installed without its
    dependencies (MuJoCo, PettingZoo, ...): only its files are read, the package is never
    imported."""
    import importlib.util

    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or spec.origin is None:
        raise UserError(f"gymnasium-robotics is not installed (it ships the Fetch MJCF): "
                        f"pip install --no-deps {GYMNASIUM_ROBOTICS}")
    path = Path(spec.origin).parent / "envs" / "assets" / "fetch"
    for name in ("robot.xml", "shared.xml"):
        if not (path / name).is_file():
            raise UserError(f"{path / name}: missing; reinstall: pip install --no-deps --force-reinstall "
                            f"{GYMNASIUM_ROBOTICS}")
    return path


def _floats(text: str | None, default) -> np.ndarray:
    if text is None:
        return np.array(default, dtype=float)
    return np.array([float(x) for x in text.split()], dtype=float)


def _quat_to_R(q) -> np.ndarray:
    """MuJoCo quaternion (w, x, y, z; any non-zero norm) -> rotation matrix."""
    q = np.asarray(q, dtype=float)
    return RotationMatrix(Quaternion(q / np.linalg.norm(q))).matrix()


def _euler_xyz_to_R(e) -> np.ndarray:
    """MuJoCo's default eulerseq "xyz" (intrinsic x, then y, then z) -> rotation matrix."""
    a, b, c = e
    return (RotationMatrix.MakeXRotation(a) @ RotationMatrix.MakeYRotation(b)
            @ RotationMatrix.MakeZRotation(c)).matrix()


def _axis_angle_R(axis, angle) -> np.ndarray:
    k = np.asarray(axis, dtype=float)
    return RotationMatrix(AngleAxis(angle, k / np.linalg.norm(k))).matrix()


def _R_to_rpy(R) -> tuple[float, float, float]:
    """URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    rpy = RollPitchYaw(RotationMatrix(np.asarray(R, dtype=float)))
    return rpy.roll_angle(), rpy.pitch_angle(), rpy.yaw_angle()


def _origin(p, R) -> str:
    r, pi, y = _R_to_rpy(R)
    return (f'<origin xyz="{p[0]:.9g} {p[1]:.9g} {p[2]:.9g}" '
            f'rpy="{r:.12g} {pi:.12g} {y:.12g}"/>')


def _body_rotation(body) -> np.ndarray:
    if body.get("quat") is not None:
        return _quat_to_R(_floats(body.get("quat"), [1, 0, 0, 0]))
    if body.get("euler") is not None:
        return _euler_xyz_to_R(_floats(body.get("euler"), [0, 0, 0]))
    return np.eye(3)


def _short(name: str) -> str:
    return name.split(":", 1)[1] if ":" in name else name


def _convert_meshes(src_dir: Path, mesh_files: dict[str, str], out_dir: Path) -> dict[str, np.ndarray]:
    """Writes OBJ files; returns each mesh's bounds (2x3) in its own frame."""
    import trimesh

    out_dir.mkdir(parents=True, exist_ok=True)
    bounds = {}
    for name, fname in sorted(mesh_files.items()):
        mesh = trimesh.load(src_dir / fname, force="mesh")
        target = out_dir / (Path(fname).stem + ".obj")
        mesh.export(target, include_normals=True)
        bounds[name] = np.asarray(mesh.bounds, dtype=float)
    return bounds


def _rgba_for(geom, classes: dict[str, str], body_class: str | None) -> str:
    if geom.get("rgba"):
        return geom.get("rgba")
    cls = geom.get("class")
    if cls and cls in classes:
        return classes[cls]
    return "0.85 0.85 0.85 1"


def build_urdf(src: Path | None = None, out_dir: Path = GENERATED) -> str:
    """Returns the URDF text (and writes the meshes into out_dir/meshes)."""
    src = src or mjcf_dir()
    shared = ET.parse(src / "shared.xml").getroot()
    robot = ET.parse(src / "robot.xml").getroot()
    mesh_files = {m.get("name"): m.get("file") for m in shared.iter("mesh")}
    classes = {}
    joint_defaults = {}  # class -> joint attributes set by that default class
    for d in shared.iter("default"):
        j = d.find("joint")
        if d.get("class") and j is not None:
            joint_defaults[d.get("class")] = dict(j.attrib)
    for d in shared.iter("default"):
        g = d.find("geom")
        if d.get("class") and g is not None and g.get("rgba"):
            classes[d.get("class")] = g.get("rgba")
    stl_dir = (src / ".." / "stls" / "fetch").resolve()
    bounds = _convert_meshes(stl_dir, mesh_files, out_dir / "meshes")

    links: list[str] = []
    joints: list[str] = []
    trans: list[str] = []

    def add_link(name, inertial_xml, visuals, collisions):
        links.append(f'  <link name="{name}">\n{inertial_xml}{visuals}{collisions}  </link>')

    def inertial(mass, p, R, diag):
        return (f'    <inertial>\n      {_origin(p, R)}\n      <mass value="{mass:.9g}"/>\n'
                f'      <inertia ixx="{diag[0]:.9g}" ixy="0" ixz="0" iyy="{diag[1]:.9g}" '
                f'iyz="0" izz="{diag[2]:.9g}"/>\n    </inertial>\n')

    def add_joint(name, jtype, parent, child, p, R, axis=None, lower=None, upper=None):
        axis_xml = "" if axis is None else f'\n    <axis xyz="{axis[0]:g} {axis[1]:g} {axis[2]:g}"/>'
        limit_xml = ""
        if jtype in ("revolute", "prismatic", "continuous"):
            lim = "" if lower is None else f'lower="{lower:.9g}" upper="{upper:.9g}" '
            limit_xml = f'\n    <limit {lim}effort="{EFFORT[name]:g}" velocity="10"/>'
            damping = DAMPING.get(name, 0.0)
            limit_xml += f'\n    <dynamics damping="{damping:g}"/>'
            trans.append(
                f'  <transmission name="{name}_trans">\n'
                f'    <type>transmission_interface/SimpleTransmission</type>\n'
                f'    <joint name="{name}"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>\n'
                f'    <actuator name="{name}_motor"><mechanicalReduction>1</mechanicalReduction>'
                f'<drake:rotor_inertia value="{ARMATURE:g}"/><drake:gear_ratio value="1"/></actuator>\n'
                f'  </transmission>')
        joints.append(f'  <joint name="{name}" type="{jtype}">\n    <parent link="{parent}"/>\n'
                      f'    <child link="{child}"/>\n    {_origin(p, R)}{axis_xml}{limit_xml}\n  </joint>')

    # The actuated planar base: world-welded origin, x slide, y slide, yaw.
    tiny = inertial(1.0, [0, 0, 0], np.eye(3), [0.01, 0.01, 0.01])
    add_link("base_origin", "", "", "")
    add_link("base_x_link", tiny, "", "")
    add_link("base_y_link", tiny, "", "")
    add_joint("base_x_joint", "prismatic", "base_origin", "base_x_link", [0, 0, 0], np.eye(3),
              axis=[1, 0, 0], lower=-100, upper=100)
    add_joint("base_y_joint", "prismatic", "base_x_link", "base_y_link", [0, 0, 0], np.eye(3),
              axis=[0, 1, 0], lower=-100, upper=100)
    add_joint("base_yaw_joint", "continuous", "base_y_link", "base_link", [0, 0, 0], np.eye(3),
              axis=[0, 0, 1])

    def visit(body, parent_name: str | None, childclass: str | None):
        name = _short(body.get("name"))
        childclass = body.get("childclass", childclass)
        # Inertia.
        inert = body.find("inertial")
        inertial_xml = ""
        if inert is not None and float(inert.get("mass", 0)) > 0:
            mass = float(inert.get("mass"))
            p = _floats(inert.get("pos"), [0, 0, 0])
            R = _quat_to_R(_floats(inert.get("quat"), [1, 0, 0, 0]))
            diag = _floats(inert.get("diaginertia"), [0, 0, 0])
            if "finger" in name:
                mass, diag, R = FINGER_MASS, np.array([2e-5, 2e-5, 2e-5]), np.eye(3)
            inertial_xml = inertial(mass, p, R, diag)
        visuals, collisions = "", ""
        for gi, geom in enumerate(body.findall("geom")):
            rgba = _rgba_for(geom, classes, None)
            gp = _floats(geom.get("pos"), [0, 0, 0])
            gR = _quat_to_R(_floats(geom.get("quat"), [1, 0, 0, 0]))
            if geom.get("mesh"):
                mesh = geom.get("mesh")
                obj = Path(mesh_files[mesh]).stem + ".obj"
                visuals += (f'    <visual name="{name}_visual">\n      {_origin(gp, gR)}\n'
                            f'      <geometry><mesh filename="meshes/{obj}"/></geometry>\n'
                            f'      <material name="{name}_mat"><color rgba="{rgba}"/></material>\n'
                            f'    </visual>\n')
                if name in NO_COLLISION:
                    continue
                lo, hi = bounds[mesh]
                if name == "base_link":
                    radius = 0.5 * max(hi[0] - lo[0], hi[1] - lo[1])
                    length = hi[2] - 0.02
                    collisions += (f'    <collision name="{name}_collision">\n'
                                   f'      <origin xyz="0 0 {0.02 + length / 2:.6g}" rpy="0 0 0"/>\n'
                                   f'      <geometry><cylinder radius="{radius:.6g}" '
                                   f'length="{length:.6g}"/></geometry>\n'
                                   f'    </collision>\n')
                else:
                    c = 0.5 * (lo + hi)
                    s = hi - lo
                    collisions += (f'    <collision name="{name}_collision">\n'
                                   f'      <origin xyz="{c[0]:.6g} {c[1]:.6g} {c[2]:.6g}" rpy="0 0 0"/>\n'
                                   f'      <geometry><box size="{s[0]:.6g} {s[1]:.6g} {s[2]:.6g}"/></geometry>\n'
                                   f'    </collision>\n')
            elif geom.get("type") == "box":
                size = 2 * _floats(geom.get("size"), [0, 0, 0])
                box = f'<box size="{size[0]:.6g} {size[1]:.6g} {size[2]:.6g}"/>'
                visuals += (f'    <visual name="{name}_visual">\n      {_origin(gp, gR)}\n'
                            f'      <geometry>{box}</geometry>\n'
                            f'      <material name="{name}_mat"><color rgba="{rgba}"/></material>\n'
                            f'    </visual>\n')
                props = FINGER_CONTACT if "finger" in name else ""
                collisions += (f'    <collision name="{name}_collision">\n      {_origin(gp, gR)}\n'
                               f'      <geometry>{box}</geometry>{props}\n    </collision>\n')
        add_link(name, inertial_xml, visuals, collisions)
        if parent_name is not None:
            p = _floats(body.get("pos"), [0, 0, 0])
            R = _body_rotation(body)
            jnt = body.find("joint")
            if jnt is None:
                add_joint(f"{name}_fixed", "fixed", parent_name, name, p, R)
            else:
                attrs = {**joint_defaults.get(childclass, {}), **jnt.attrib}
                jname = _short(attrs["name"])
                axis = _floats(attrs.get("axis"), [0, 0, 1])
                jtype = attrs.get("type", "hinge")
                ref = float(attrs.get("ref", 0.0))
                limited = attrs.get("limited", "false") == "true"
                rng = _floats(jnt.get("range"), [0, 0]) if jnt.get("range") else None
                if jtype == "slide":
                    p = p - axis / np.linalg.norm(axis) * ref
                    urdf_type = "prismatic"
                else:
                    # MuJoCo: the body pose in the XML is the pose at qpos == ref.
                    R = R @ _axis_angle_R(axis, -ref)
                    urdf_type = "revolute" if limited else "continuous"
                if urdf_type == "continuous":
                    add_joint(jname, urdf_type, parent_name, name, p, R, axis=axis)
                else:
                    add_joint(jname, urdf_type, parent_name, name, p, R, axis=axis,
                              lower=rng[0], upper=rng[1])
        for child in body.findall("body"):
            if child.get("name") in SKIP_BODIES:
                continue
            visit(child, name, childclass)

    base = next(b for b in robot.findall("body") if b.get("name") == "robot0:base_link")
    visit(base, None, None)
    # The tool frame: MJCF site robot0:grip, 2 cm ahead of gripper_link between the fingers.
    grip = base.find(".//site[@name='robot0:grip']")
    gp = _floats(grip.get("pos"), [0, 0, 0])
    add_link("grip_frame", "", "", "")
    add_joint("grip_frame_fixed", "fixed", "gripper_link", "grip_frame", gp, np.eye(3))

    return ('<?xml version="1.0"?>\n'
            f'<!-- Generated by models/fetch/convert_fetch.py (format {FORMAT_VERSION}) from '
            'gymnasium-robotics fetch/robot.xml. Do not edit. -->\n'
            '<robot name="fetch" xmlns:drake="http://drake.mit.edu">\n'
            + "\n".join(links) + "\n" + "\n".join(joints) + "\n" + "\n".join(trans) + "\n</robot>\n")


def ensure_fetch_urdf() -> Path:
    """Returns the path of the generated URDF, converting first if missing or stale."""
    stamp = GENERATED / ".format"
    if URDF_PATH.exists() and stamp.exists() and stamp.read_text().strip() == FORMAT_VERSION:
        return URDF_PATH
    write_text_atomic(URDF_PATH, build_urdf())
    stamp.write_text(FORMAT_VERSION)
    return URDF_PATH


def main() -> int:
    path = ensure_fetch_urdf()
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
