#!/usr/bin/env python3
"""Builds the G1 station model from example-robot-data's g1_29dof_rev_1_0.urdf.

What it does (settings in models/g1/g1_station.yaml):
  * converts every STL mesh to OBJ (Drake 1.51 rejects STL collision meshes; the VTK
    renderer and Meshcat read OBJ), into models/g1/generated/meshes/;
  * locks the legs (their joints become fixed at 0) and removes collision geometry from
    the pelvis and legs, which stand below and behind the table edge;
  * replaces each rubber hand by a 1-DoF two-finger gripper (rigid palm box, two hinged
    finger boxes with compliant rubber-pad hydroelastic contact and pad friction) and a
    tool frame `{side}_hand` between the fingers;
  * keeps the URDF's kinematics, joint limits, inertias and the `d435_link` camera frame.

Writes models/g1/generated/g1_station.urdf. Run by `make setup`; idempotent.
"""
from __future__ import annotations

import copy
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import trimesh

from models.g1.config import G1StationConfig, GripperConfig, load_station_config

HERE = Path(__file__).resolve().parent
OUT = HERE / "generated"
DRAKE_NS = "http://drake.mit.edu"


def source_dir() -> Path:
    """The g1_description directory inside the installed example-robot-data package."""
    for base in map(Path, sys.path):
        d = base / "cmeel.prefix/share/example-robot-data/robots/g1_description"
        if d.is_dir():
            return d
    raise SystemExit("build_g1.py: example-robot-data is not installed (pip install example-robot-data)")


def convert_meshes(src: Path, dst: Path, max_faces: int, stems: set[str]) -> None:
    """STL -> OBJ; meshes above `max_faces` triangles are decimated (quadric error
    metric) to keep rendering and the Meshcat recording light."""
    dst.mkdir(parents=True, exist_ok=True)
    for stl in sorted(p for p in src.glob("*.STL") if p.stem in stems):
        obj = dst / (stl.stem + ".obj")
        if obj.exists() and obj.stat().st_mtime >= stl.stat().st_mtime:
            continue
        mesh = trimesh.load(stl, force="mesh")
        if len(mesh.faces) > max_faces:
            mesh = mesh.simplify_quadric_decimation(face_count=max_faces)
        mesh.export(obj, file_type="obj", include_normals=True)


def _box(parent: ET.Element, tag: str, size, xyz, rpy=(0, 0, 0), material: str | None = None):
    el = ET.SubElement(parent, tag)
    ET.SubElement(el, "origin", xyz=" ".join(map(str, xyz)), rpy=" ".join(map(str, rpy)))
    geo = ET.SubElement(el, "geometry")
    ET.SubElement(geo, "box", size=" ".join(map(str, size)))
    if material:
        ET.SubElement(el, "material", name=material)
    return el


def _inertial(link: ET.Element, mass: float, size, xyz) -> None:
    a, b, c = size
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz=" ".join(map(str, xyz)), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=str(mass))
    ET.SubElement(
        inertial, "inertia",
        ixx=str(mass * (b * b + c * c) / 12), iyy=str(mass * (a * a + c * c) / 12),
        izz=str(mass * (a * a + b * b) / 12), ixy="0", ixz="0", iyz="0",
    )


def _proximity(collision: ET.Element, mu: float, pad_modulus: float | None = None,
               resolution: float = 0.01) -> None:
    """Rigid hydroelastic, or compliant (a rubber pad) when `pad_modulus` [Pa] is given."""
    props = ET.SubElement(collision, f"{{{DRAKE_NS}}}proximity_properties")
    if pad_modulus is None:
        ET.SubElement(props, f"{{{DRAKE_NS}}}rigid_hydroelastic")
    else:
        ET.SubElement(props, f"{{{DRAKE_NS}}}compliant_hydroelastic")
        ET.SubElement(props, f"{{{DRAKE_NS}}}hydroelastic_modulus", value=str(pad_modulus))
        ET.SubElement(props, f"{{{DRAKE_NS}}}mesh_resolution_hint", value=str(resolution))
    ET.SubElement(props, f"{{{DRAKE_NS}}}mu_dynamic", value=str(mu))
    ET.SubElement(props, f"{{{DRAKE_NS}}}mu_static", value=str(mu))
    ET.SubElement(props, f"{{{DRAKE_NS}}}hunt_crossley_dissipation", value="3.0")


def add_gripper(robot: ET.Element, side: str, palm_joint: ET.Element, g: GripperConfig) -> None:
    """Adds palm, two fingers (joints `{side}_finger_a_joint`, `{side}_finger_b_joint`) and
    the tool frame `{side}_hand` to the wrist, at the rubber hand's mount frame."""
    wrist = palm_joint.find("parent").get("link")
    mount = palm_joint.find("origin")
    palm = ET.SubElement(robot, "link", name=f"{side}_gripper_palm")
    px = g.palm_size[0]
    _inertial(palm, g.palm_mass, g.palm_size, (px / 2, 0, 0))
    _box(palm, "visual", g.palm_size, (px / 2, 0, 0), material="dark")
    _proximity(_box(palm, "collision", g.palm_size, (px / 2, 0, 0)), g.finger_friction)
    j = ET.SubElement(robot, "joint", name=f"{side}_gripper_mount", type="fixed")
    ET.SubElement(j, "origin", xyz=mount.get("xyz"), rpy=mount.get("rpy"))
    ET.SubElement(j, "parent", link=wrist)
    ET.SubElement(j, "child", link=palm.get("name"))

    length, thick, height = g.finger_size
    for name, sign in (("a", 1.0), ("b", -1.0)):
        finger = ET.SubElement(robot, "link", name=f"{side}_finger_{name}")
        # Finger box: from the hinge along +x, its inner face toward the gripper's centre.
        centre = (length / 2, -sign * 0.0, 0)
        _inertial(finger, g.finger_mass, g.finger_size, centre)
        _box(finger, "visual", g.finger_size, centre, material="finger")
        _proximity(_box(finger, "collision", g.finger_size, centre), g.finger_friction,
                   pad_modulus=g.pad_modulus)
        fj = ET.SubElement(robot, "joint", name=f"{side}_finger_{name}_joint", type="revolute")
        ET.SubElement(fj, "origin", xyz=f"{g.hinge_x} {sign * g.hinge_y} 0", rpy="0 0 0")
        ET.SubElement(fj, "parent", link=palm.get("name"))
        ET.SubElement(fj, "child", link=finger.get("name"))
        # q > 0 closes: finger a (at +y) turns about -z, finger b (at -y) about +z.
        ET.SubElement(fj, "axis", xyz=f"0 0 {-sign}")
        ET.SubElement(fj, "limit", lower=str(g.finger_lower), upper=str(g.finger_upper),
                      effort=str(g.finger_effort), velocity="10")
        ET.SubElement(fj, "dynamics", damping="0.01")

    tcp = ET.SubElement(robot, "link", name=f"{side}_hand")
    tj = ET.SubElement(robot, "joint", name=f"{side}_hand_joint", type="fixed")
    ET.SubElement(tj, "origin", xyz=f"{g.tcp_x} 0 0", rpy="0 0 0")
    ET.SubElement(tj, "parent", link=palm.get("name"))
    ET.SubElement(tj, "child", link=tcp.get("name"))


def build(cfg: G1StationConfig) -> Path:
    src = source_dir()
    ET.register_namespace("drake", DRAKE_NS)
    tree = ET.parse(src / "urdf" / cfg.source_urdf)
    robot = tree.getroot()
    robot.set("name", "g1_station")

    for mesh in robot.iter("mesh"):
        stem = Path(mesh.get("filename")).stem
        mesh.set("filename", f"meshes/{stem}.obj")

    locked = tuple(cfg.locked_joint_prefixes)
    for joint in robot.findall("joint"):
        if joint.get("name").startswith(locked) and joint.get("type") != "fixed":
            joint.set("type", "fixed")
            for tag in ("axis", "limit"):
                for el in joint.findall(tag):
                    joint.remove(el)

    no_coll = tuple(cfg.no_collision_link_prefixes)
    for link in robot.findall("link"):
        if link.get("name").startswith(no_coll):
            for c in link.findall("collision"):
                link.remove(c)

    mat = ET.SubElement(robot, "material", name="finger")
    ET.SubElement(mat, "color", rgba="0.15 0.15 0.18 1")
    for side in ("left", "right"):
        palm_joint = robot.find(f"joint[@name='{side}_hand_palm_joint']")
        add_gripper(robot, side, copy.deepcopy(palm_joint), cfg.gripper)
        robot.remove(palm_joint)
        robot.remove(robot.find(f"link[@name='{side}_rubber_hand']"))

    stems = {Path(m.get("filename")).stem for m in robot.iter("mesh")}
    convert_meshes(src / "meshes", OUT / "meshes", int(cfg.max_mesh_faces), stems)
    OUT.mkdir(exist_ok=True)
    path = OUT / "g1_station.urdf"
    ET.indent(tree)
    tree.write(path, xml_declaration=True, encoding="utf-8")
    return path


def main() -> int:
    cfg = load_station_config()
    path = build(cfg)
    (OUT / ".built").touch()
    print(f"wrote {path.relative_to(HERE.parent.parent)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
