"""Validation at the boundary: scenario files (G1 and Fetch), the
G1 station config, the databases, the weights file and images are checked for type (no
coercion), finiteness, range and shape before anything is built, and every bad input ends in
ONE UserError line naming the file and the field. Loaders only: nothing is simulated.

The property tests mutate shipped files at random (a number becomes NaN, inf, a string, a
bool, huge or negative; a key is dropped; a list grows or shrinks) and require that the
loader either loads or raises a single-line UserError, never another exception.
"""
from __future__ import annotations

import copy
import json
import math
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import app
from common.errors import UserError
from common.paths import REPO
from common.validation import load_yaml
from models.g1.config import STATION_CONFIG, load_station_config
from rag.schema import GRIPPER_PATH, IMPEDANCE_PATH, load_gripper, load_impedance
from scenarios.fetch.schema import load_scenario as load_fetch
from scenarios.g1.schema import (
    ArmMotion,
    Randomization,
    Scenario,
    SceneObject,
    Waypoint,
    arm_reach,
    load_scenario_file,
    sample_instance,
    waypoint_positions,
)

G1_DIR = REPO / "scenarios" / "g1"
FETCH_DIR = REPO / "scenarios" / "fetch"


def one_line(excinfo, *needles) -> str:
    """The UserError's message: one line, containing every needle."""
    msg = str(excinfo.value)
    assert "\n" not in msg, msg
    for needle in needles:
        assert needle in msg, (needle, msg)
    return msg


def write(tmp_path: Path, text: str | bytes, name: str) -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


def edited(source: Path, old: str, new: str) -> str:
    text = source.read_text()
    assert old in text, old
    return text.replace(old, new, 1)


# ------------------------------------------------------------------ G1 scenarios


APPLY = G1_DIR / "apply_pressure.yaml"


def test_nan_in_an_object_pose_is_one_line_naming_the_object_field(tmp_path):
    for old, new, field in [
        ("xyz: [-0.18, -0.13, 0.04]", "xyz: [.nan, -0.13, 0.04]", "objects[1].xyz[0]"),
        ("xyz: [-0.17, -0.10, 0.0], fixed", "xyz: [-0.17, -0.10, 0.0], rpy: [0, .inf, 0], fixed", "objects[0].rpy[1]"),
        ("xyz: [-0.18, -0.13, 0.04]", "xyz: [-0.18, -0.13]", "objects[1].xyz"),
    ]:
        path = write(tmp_path, edited(APPLY, old, new), "pose.yaml")
        with pytest.raises(UserError) as e:
            load_scenario_file(path)
        one_line(e, "pose.yaml", field)


def test_nan_in_a_waypoint_is_one_line_naming_the_waypoint(tmp_path):
    for old, new, field in [
        ("{t: 1.0, xyz: [-0.07, 0.0, 0.14]", "{t: 1.0, xyz: [-0.07, 0.0, .nan]", "right.waypoints[0].xyz[2]"),
        ("{t: 1.7,", "{t: .inf,", "right.waypoints[1].t"),
        ("{t: 1.7, xyz: [-0.045, 0.0, 0.064]", "{t: 1.7, xyz: [-0.045, 0.0, 0.064], rpy: [0, nan, 0]",
         "right.waypoints[1].rpy[1]"),
        ("close_at: [2.6]", "close_at: [.nan]", "right.close_at[0]"),
    ]:
        path = write(tmp_path, edited(APPLY, old, new), "wp.yaml")
        with pytest.raises(UserError) as e:
            load_scenario_file(path)
        one_line(e, "wp.yaml", field)


@pytest.mark.parametrize("text, field", [
    ("randomization: {camera_xyz: .nan}\n", "randomization.camera_xyz"),
    ("randomization: {object_yaw: .inf}\n", "randomization.object_yaw"),
    ("randomization: {arm_joints: -0.05}\n", "randomization.arm_joints"),
    ("randomization: {light_intensity: [0.7]}\n", "randomization.light_intensity"),
    ("randomization: {light_intensity: [1.3, 0.7]}\n", "randomization.light_intensity"),
    ("randomization: {light_intensity: [0.7, .nan]}\n", "randomization.light_intensity[1]"),
    ("randomization: {light_direction: 1.0}\n", "randomization.light_direction"),
    ("randomization: {camera_rpy: '0.03'}\n", "randomization.camera_rpy"),
    # absurd ranges: an object jittered by metres, a camera by half a metre
    ("randomization: {object_xy: 5.0}\n", "randomization.object_xy"),
    ("randomization: {camera_xyz: 0.5}\n", "randomization.camera_xyz"),
])
def test_bad_randomization_is_one_line_naming_the_field(tmp_path, text, field):
    path = write(tmp_path, APPLY.read_text() + text, "rand.yaml")
    with pytest.raises(UserError) as e:
        load_scenario_file(path)
    one_line(e, "rand.yaml", field)


@pytest.mark.parametrize("text, field", [
    ("seed: -1", "seed"),
    ("seed: 1.5", "seed"),
    ("seed: '6'", "seed"),
    ("seed: true", "seed"),
    ("seed: 99999999999999999999", "seed"),
    ("duration: 1.0e9", "duration"),
    ("duration: .nan", "duration"),
])
def test_bad_seed_or_duration_in_yaml_is_one_line(tmp_path, text, field):
    key = text.split(":")[0]
    original = {"seed": "seed: 6", "duration": "duration: 7.2"}[key]
    path = write(tmp_path, edited(APPLY, original, text), "seed.yaml")
    with pytest.raises(UserError) as e:
        load_scenario_file(path)
    one_line(e, "seed.yaml", field)


def test_negative_seed_on_the_command_line_exits_2_before_building(capsys):
    assert app.main(["run", "g1/grasp_lift", "--seed", "-1", "--label", "grasp the wooden block and lift it"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "seed" in err[0] and "-1" in err[0], err


@pytest.mark.parametrize("old, new", [
    ("  - {kind: force_band, arm: right, window: [4.7, 6.0], min: 2.0, max: 10.0, fraction: 0.8}",
     "  - {kind: force_band, arm: right, window: [4.7, 6.0], min: 2.0, max: 10.0, fraction: 1.8}",
     ),
    ("  - {kind: force_band, arm: right, window: [4.7, 6.0], min: 2.0, max: 10.0, fraction: 0.8}",
     "  - {kind: force_band, arm: right, window: [4.7, .nan], min: 2.0, max: 10.0, fraction: 0.8}",
     ),
    ("  - {kind: force_band, arm: right, window: [4.7, 6.0], min: 2.0, max: 10.0, fraction: 0.8}",
     "  - {kind: force_band, arm: right, window: [4.7, 6.0], min: -2.0, max: 10.0, fraction: 0.8}",
     ),
])
def test_bad_outcome_check_is_one_line_naming_it(tmp_path, old, new):
    path = write(tmp_path, edited(APPLY, old, new), "outcome.yaml")
    with pytest.raises(UserError) as e:
        load_scenario_file(path)
    one_line(e, "outcome.yaml", "outcomes[0]")


def test_scenario_that_is_not_utf8_is_one_line_naming_the_file(tmp_path):
    path = write(tmp_path, APPLY.read_bytes().replace(b"massage ball (right", b"massage b\xe4ll (right"), "latin1.yaml")
    with pytest.raises(UserError) as e:
        load_scenario_file(path)
    one_line(e, "latin1.yaml", "not UTF-8")


def test_waypoint_metres_out_of_reach_names_file_arm_waypoint_and_distance(tmp_path):
    path = write(tmp_path, edited(APPLY, "{t: 2.5, xyz: [0.0, 0.0, 0.004]", "{t: 2.5, xyz: [2.0, 0.0, 0.004]"),
                 "far.yaml")
    with pytest.raises(UserError) as e:
        load_scenario_file(path)
    msg = one_line(e, "far.yaml", "right.waypoints[2]", "right shoulder", "reach")
    reported = float(msg.split("right.waypoints[2]: ")[1].split(" m")[0])
    assert 1.5 < reported < 3.0


def test_reach_is_the_g1_arms_link_lengths_and_shipped_waypoints_are_inside_it():
    reach = arm_reach("right")
    assert arm_reach("left") == pytest.approx(reach)
    assert 0.5 < reach < 0.6  # shoulder pitch -> hand point H of the G1 with its gripper
    cfg = load_station_config()
    for path in sorted(G1_DIR.glob("*.yaml")):
        s = load_scenario_file(path)
        inst = sample_instance(s, nominal=True)
        for side, (shoulder, points) in waypoint_positions(
                s, object_offsets=inst.object_offsets, posture=inst.initial_posture, cfg=cfg).items():
            assert all(np.linalg.norm(p - shoulder) < reach for p in points), (path.name, side)


def test_sampled_instance_out_of_reach_names_the_seed():
    cfg = load_station_config()
    # An object on the table with a waypoint 1 cm inside the right arm's reach in the
    # nominal instance; a 20 cm placement jitter carries it out of reach for some seeds.
    s = Scenario(objects=[SceneObject(name="block", model="wooden_block.sdf", xyz=[-0.1, -0.1, 0.02])],
                 randomization=Randomization(object_xy=0.2), seed=0)
    shoulder, _ = waypoint_positions(s, object_offsets={}, posture=cfg.default_posture, cfg=cfg)["right"]
    X_WO = np.add(cfg.table_xyz, [-0.1, -0.1, 0.02])
    direction = (X_WO - shoulder) / np.linalg.norm(X_WO - shoulder)
    target = shoulder + direction * (arm_reach("right") - 0.01)
    s.right = ArmMotion(waypoints=[Waypoint(t=1.0, xyz=list(target - X_WO), relative_to="block")])
    sample_instance(s, nominal=True)  # inside
    failures = []
    for seed in range(20):
        try:
            sample_instance(s, seed)
        except UserError as e:
            failures.append(str(e))
    assert failures, "a 20 cm jitter should carry the waypoint out of reach for some seed"
    assert all("right.waypoints[0]" in m and "instance of seed" in m and "\n" not in m for m in failures)


# ------------------------------------------------------------------ Fetch scenarios


QUICK = FETCH_DIR / "quick.yaml"


@pytest.mark.parametrize("text, field", [
    ("seed: -3\n", "seed"),
    ("seed: '3'\n", "seed"),
    ("plant: {time_step: .nan}\n", "plant.time_step"),
    ("control_period: 0.0\n", "control_period"),
    ("decision_period: -1\n", "decision_period"),
    ("gains: {base_kp: '2e4'}\n", "gains.base_kp"),
    ("gains: {arm_kp: [1, 2, 3]}\n", "gains.arm_kp"),
    ("gains: {yaw_kd: .inf}\n", "gains.yaw_kd"),
    ("max_steps: 0\n", "max_steps"),
    ("dead_loop_repeats: true\n", "dead_loop_repeats"),
    ("num_objects: 500\n", "num_objects"),
    ("nav_speed: 1.0e6\n", "nav_speed"),
])
def test_bad_fetch_scenario_is_one_line_naming_the_field(tmp_path, text, field):
    path = write(tmp_path, QUICK.read_text() + text, "fetch.yaml")
    with pytest.raises(UserError) as e:
        load_fetch(path)
    one_line(e, "fetch.yaml", field)


@pytest.mark.parametrize("old, new, field", [
    ("  width: 320", "  width: 0", "camera.width"),
    ("  width: 320", "  width: '320'", "camera.width"),
    ("    y: 50.0", "    y: 500.0", "camera.focal.y"),
])
def test_bad_fetch_camera_is_one_line(tmp_path, old, new, field):
    path = write(tmp_path, edited(QUICK, old, new), "cam.yaml")
    with pytest.raises(UserError) as e:
        load_fetch(path)
    one_line(e, "cam.yaml", field)


def test_fetch_scenario_not_utf8_and_bad_override(tmp_path):
    path = write(tmp_path, b"description: caf\xe9\n", "latin1.yaml")
    with pytest.raises(UserError) as e:
        load_fetch(path)
    one_line(e, "latin1.yaml", "not UTF-8")
    with pytest.raises(UserError) as e:
        load_fetch(QUICK, overrides={"seed": -1})
    one_line(e, "quick.yaml", "seed")


# ------------------------------------------------------------------ G1 station config


@pytest.mark.parametrize("old, new, field", [
    ("  - {prefix: waist, kp: 400.0, kd: 20.0}", "  - {prefix: waist, kp: .nan, kd: 20.0}", "pd_gains[0].kp"),
    ("  - {prefix: waist, kp: 400.0, kd: 20.0}", "  - {prefix: waist, kp: '400', kd: 20.0}", "pd_gains[0].kp"),
    ("  - {prefix: waist, kp: 400.0, kd: 20.0}", "  - {prefix: waist, kp: -400.0, kd: 20.0}", "pd_gains[0].kp"),
    ("diff_ik_period: 0.02", "diff_ik_period: -0.02", "control.diff_ik_period"),
    ("  period: 0.02 ", "  period: .inf ", "impedance.period"),
    ("  width: 640", "  width: 0", "camera.width"),
    ("palm_size: [0.035, 0.10, 0.04]", "palm_size: [0.035, 0.10]", "gripper.palm_size"),
    ("default_K: [3.0, 3.0, 3.0]", "default_K: [30.0, 3.0, 3.0]", "control.default_K"),
    ("default_gripper_angle: 0.30", "default_gripper_angle: true", "control.default_gripper_angle"),
    ("min_label_confidence: 0.5", "min_label_confidence: 1.5", "perception.min_label_confidence"),
    ("table_xyz: [0.55, 0.0, 0.78]", "table_xyz: [0.55, .nan, 0.78]", "table_xyz[1]"),
    ("  left_elbow_joint: 0.2", "  left_elbow_joint: .nan", "default_posture.left_elbow_joint"),
])
def test_bad_station_config_value_is_one_line_naming_the_field(tmp_path, old, new, field):
    path = write(tmp_path, edited(STATION_CONFIG, old, new), "station.yaml")
    with pytest.raises(UserError) as e:
        load_station_config(path)
    one_line(e, "station.yaml", field)


def test_station_config_not_utf8(tmp_path):
    path = write(tmp_path, STATION_CONFIG.read_bytes() + b"# \xff\n", "station.yaml")
    with pytest.raises(UserError) as e:
        load_station_config(path)
    one_line(e, "station.yaml", "not UTF-8")


# ------------------------------------------------------------------ databases


def _db(path: Path) -> dict:
    return json.loads(path.read_text())


@pytest.mark.parametrize("value, needle", [
    ("444", "K must be a list"),
    ([True, 4.0, 4.0], "Kx must be a number"),
    ([4.0, 4.0], "K must have 3 entries"),
    ([1e-300, 4.0, 4.0], "below the database minimum"),
    ([10**400, 4.0, 4.0], "Kx"),
])
def test_impedance_gain_types_are_not_coerced_and_must_be_plausible(tmp_path, value, needle):
    data = _db(IMPEDANCE_PATH)
    data["entries"][1]["arms"]["right"]["K"] = value
    path = write(tmp_path, json.dumps(data), "impedance.json")
    with pytest.raises(UserError) as e:
        load_impedance(path)
    one_line(e, str(path), "apply_pressure", needle)


def test_gripper_angle_true_or_string_is_refused(tmp_path):
    for value in (True, False, "0.2", [0.2]):
        data = _db(GRIPPER_PATH)
        data["entries"][1]["angle"]["right"] = value
        path = write(tmp_path, json.dumps(data), "gripper.json")
        with pytest.raises(UserError) as e:
            load_gripper(path)
        one_line(e, str(path), "angle.right")


def test_database_that_is_not_utf8_or_has_a_huge_integer(tmp_path):
    path = write(tmp_path, IMPEDANCE_PATH.read_bytes().replace(b"massage", b"m\xe4ssage", 1), "impedance.json")
    with pytest.raises(UserError) as e:
        load_impedance(path)
    one_line(e, str(path), "not UTF-8")
    path = write(tmp_path, IMPEDANCE_PATH.read_text().replace("[5.0, 5.0, 5.0]", "[" + "9" * 5000 + ", 5, 5]", 1),
                 "impedance.json")
    with pytest.raises(UserError) as e:
        load_impedance(path)
    one_line(e, str(path))


# ------------------------------------------------------------------ weights


@pytest.fixture(scope="module")
def weights():
    from safetensors import safe_open

    from vlm.embedded import WEIGHTS
    with safe_open(str(WEIGHTS), framework="pt") as f:
        return {k: f.get_tensor(k) for k in f.keys()}, dict(f.metadata())  # noqa: SIM118


def _save(tmp_path, tensors, metadata, name="w.safetensors") -> Path:
    from safetensors.torch import save_file
    path = tmp_path / name
    save_file({k: v.contiguous() for k, v in tensors.items()}, str(path), metadata=metadata)
    return path


def _mutations():
    def drop(t, m):
        t = dict(t)
        del t["net.head.2.weight"]
        return t, m

    def rename(t, m):
        t = dict(t)
        t["net.head.9.weight"] = t.pop("net.head.2.weight")
        return t, m

    def reshape(t, m):
        import torch
        t = dict(t)
        t["net.keys.weight"] = torch.zeros(16, 66, 1, 1)
        return t, m

    def dtype(t, m):
        t = dict(t)
        t["net.queries.weight"] = t["net.queries.weight"].double()
        return t, m

    def nan(t, m):
        t = dict(t)
        w = t["net.head.0.bias"].clone()
        w[0] = float("nan")
        t["net.head.0.bias"] = w
        return t, m

    def no_arch(t, m):
        return t, {k: v for k, v in m.items() if k != "arch"}

    def bad_arch(t, m):
        arch = json.loads(m["arch"])
        arch["heads"] = "four"
        return t, {**m, "arch": json.dumps(arch)}

    def arch_not_json(t, m):
        return t, {**m, "arch": "{widths: [32"}

    def fewer_questions(t, m):
        return t, {**m, "questions": json.dumps(json.loads(m["questions"])[:-1])}

    return {"missing tensor": (drop, "net.head.2.weight"), "renamed tensor": (rename, "net.head"),
            "wrong shape": (reshape, "net.keys.weight"), "wrong dtype": (dtype, "F64"),
            "NaN": (nan, "net.head.0.bias"), "missing metadata": (no_arch, "'arch' missing"),
            "bad arch": (bad_arch, "arch.heads"), "arch not JSON": (arch_not_json, "not JSON"),
            "questions and embeddings disagree": (fewer_questions, "question_embeddings")}


@pytest.mark.parametrize("case", list(_mutations()))
def test_weights_with_wrong_tensors_or_metadata_are_one_line_naming_the_file(tmp_path, weights, case):
    from vlm.embedded import EmbeddedBackend
    mutate, needle = _mutations()[case]
    tensors, metadata = mutate(*weights)
    path = _save(tmp_path, tensors, metadata)
    with pytest.raises(UserError) as e:
        EmbeddedBackend(weights=path)
    one_line(e, str(path), needle)


def test_weights_that_are_not_safetensors_are_one_line(tmp_path):
    from vlm.embedded import EmbeddedBackend
    path = write(tmp_path, b"\x10\x00\x00\x00\x00\x00\x00\x00{not a header}", "w.safetensors")
    with pytest.raises(UserError) as e:
        EmbeddedBackend(weights=path)
    one_line(e, str(path), "not a valid embedded VLM weights file")


# ------------------------------------------------------------------ images


def _png_header(width: int, height: int) -> bytes:
    """A tiny PNG file that declares a width x height RGB image (a decompression bomb)."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b"")


@pytest.mark.parametrize("size", [(100_000, 100_000), (9_000, 9_000), (1, 200_000_000)])
def test_decompression_bomb_image_is_one_line(tmp_path, size):
    from vlm.image import load_image
    path = write(tmp_path, _png_header(*size), "bomb.png")
    with pytest.raises(UserError) as e:
        load_image(path)
    one_line(e, "bomb.png")


def test_perceive_refuses_a_decompression_bomb_with_exit_2(tmp_path, capsys):
    path = write(tmp_path, _png_header(100_000, 100_000), "bomb.png")
    assert app.main(["perceive", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bomb.png" in err[0], err


# ------------------------------------------------------------------ property tests


class _TagDumper(yaml.SafeDumper):
    """Dumps a mapping with a "_tag" key as a tagged mapping (Drake's variants)."""


def _represent_dict(dumper, data):
    tag = data.get("_tag")
    if isinstance(tag, str) and tag.startswith("!"):
        return dumper.represent_mapping(tag, {k: v for k, v in data.items() if k != "_tag"})
    return dumper.represent_dict(data)


_TagDumper.add_representer(dict, _represent_dict)


def _paths(node, prefix=()):
    """Every path to a value inside nested dicts and lists (the root excluded)."""
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, value in items:
        yield prefix + (key,)
        yield from _paths(value, prefix + (key,))


def _get(node, path):
    for key in path:
        node = node[key]
    return node


REPLACEMENTS = [float("nan"), float("inf"), float("-inf"), "abc", "4", "nan", True, False, 1e300, -1e300,
                10**30, -1, -0.5, 0, None, [], {}, [1.0, 2.0]]


@st.composite
def mutation(draw, doc):
    """A copy of `doc` with one random change."""
    doc = copy.deepcopy(doc)
    paths = list(_paths(doc))
    path = draw(st.sampled_from(paths))
    parent, key = _get(doc, path[:-1]), path[-1]
    value = parent[key]
    kind = draw(st.sampled_from(["replace", "replace", "negate", "drop", "resize"]))
    if kind == "negate" and isinstance(value, (int, float)) and not isinstance(value, bool):
        parent[key] = -value - 1
    elif kind == "drop":
        del parent[key]
    elif kind == "resize" and isinstance(value, list):
        if value and draw(st.booleans()):
            value.pop()
        else:
            value.append(copy.deepcopy(value[-1]) if value else 1.0)
    else:
        parent[key] = draw(st.sampled_from(REPLACEMENTS))
    return doc


def _must_load_or_fail_clearly(load, path):
    try:
        load(path)
    except UserError as e:
        msg = str(e)
        assert "\n" not in msg, msg
        assert path.name in msg, msg


def _yaml_doc(path: Path):
    return load_yaml(path.read_text(), file=path.name)


G1_DOC = _yaml_doc(G1_DIR / "apply_pressure.yaml")
WIPE_DOC = _yaml_doc(G1_DIR / "wipe_table.yaml")
FETCH_DOC = _yaml_doc(FETCH_DIR / "pick_place.yaml")
IMPEDANCE_DOC = json.loads(IMPEDANCE_PATH.read_text())
GRIPPER_DOC = json.loads(GRIPPER_PATH.read_text())
PROPERTY = settings(derandomize=True, max_examples=80, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("mutations")


@PROPERTY
@given(doc=st.one_of(mutation(G1_DOC), mutation(WIPE_DOC)))
def test_mutated_g1_scenario_loads_or_fails_in_one_line(scratch, doc):
    path = scratch / "mutated_g1.yaml"
    path.write_text(yaml.dump(doc, Dumper=_TagDumper))
    _must_load_or_fail_clearly(lambda p: sample_instance(load_scenario_file(p), 1), path)


@PROPERTY
@given(doc=mutation(FETCH_DOC))
def test_mutated_fetch_scenario_loads_or_fails_in_one_line(scratch, doc):
    path = scratch / "mutated_fetch.yaml"
    path.write_text(yaml.dump(doc, Dumper=_TagDumper))
    _must_load_or_fail_clearly(load_fetch, path)


@PROPERTY
@given(doc=st.one_of(mutation(IMPEDANCE_DOC).map(lambda d: ("impedance", d)),
                     mutation(GRIPPER_DOC).map(lambda d: ("gripper", d))))
def test_mutated_database_loads_or_fails_in_one_line(scratch, doc):
    kind, data = doc
    path = scratch / f"mutated_{kind}.json"
    path.write_text(json.dumps(data))
    _must_load_or_fail_clearly(load_impedance if kind == "impedance" else load_gripper, path)


def test_shipped_files_load_unchanged_through_the_strict_yaml_reader():
    # The strict reader sees the same data as PyYAML's safe loader for every shipped file
    # (it differs only for 1e-3-style floats and tags, which these files use only in Fetch).
    for path in sorted(G1_DIR.glob("*.yaml")):
        assert load_yaml(path.read_text(), file=path.name) == yaml.safe_load(path.read_text())
    assert not math.isnan(load_yaml("x: 1e-3", file="f")["x"])
    assert load_yaml("x: 1e-3", file="f")["x"] == 0.001 and load_yaml("x: '1e-3'", file="f")["x"] == "1e-3"


def test_every_typed_loader_names_the_file_and_the_field_of_a_drake_conversion_error(tmp_path):
    # check_types passes a mapping for Drake's focal variant; Drake's loader rejects it,
    # and the line names the field it rejected, not just Drake's message.
    path = write(tmp_path, edited(QUICK, "    y: 50.0", "    y: 50.0\n    zz: 1"), "focal.yaml")
    with pytest.raises(UserError) as e:
        load_fetch(path)
    one_line(e, "focal.yaml: camera: ", "zz")


def test_root_keys_starting_with_an_underscore_are_yaml_templates_in_every_loader(tmp_path):
    path = write(tmp_path, "_anchors:\n  seed: &s 7\n" + APPLY.read_text().replace("seed: 6", "seed: *s"),
                 "anchored.yaml")
    assert load_scenario_file(path).seed == 7
    path = write(tmp_path, "_x: &n 4\n" + edited(QUICK, "max_steps: 12", "max_steps: *n"), "anchored_fetch.yaml")
    assert load_fetch(path).max_steps == 4


def test_database_that_is_not_utf8_is_one_line_naming_the_file(tmp_path):
    path = write(tmp_path, b'{"tasks": "caf\xe9"}', "impedance.json")
    with pytest.raises(UserError) as e:
        load_impedance(path)
    one_line(e, str(path), "not UTF-8", "byte 14")
