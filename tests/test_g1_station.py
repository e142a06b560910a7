"""Whole-station tests: the model against an independent kinematics library, every scene
builds, simulates and shows its objects, the command line writes what it promises and
rejects bad input with one line."""
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from pydrake.math import RigidTransform

import app
from common.errors import UserError
from common.types import ArmParameters, ControlParameters
from diagrams.g1.pipeline import build_g1_pipeline, initialize_context, motion_plans
from diagrams.g1.run import head_camera_image, label_image, run_instance
from models.g1.config import load_station_config
from models.g1.robot import arm_joint_names, make_control_plant
from scenarios.g1.schema import (
    Scenario,
    list_scenarios,
    load_scenario,
    load_scenario_file,
    sample_instance,
    with_overrides,
)

SCENARIOS = list_scenarios()


def test_nine_g1_scenarios_exist():
    assert len(SCENARIOS) == 9


def _source_urdf():
    for base in map(Path, sys.path):
        p = base / "cmeel.prefix/share/example-robot-data/robots/g1_description/urdf/g1_29dof_rev_1_0.urdf"
        if p.exists():
            return p
    pytest.skip("example-robot-data not installed")


def test_wrist_forward_kinematics_matches_pinocchio_on_the_original_urdf():
    pin = pytest.importorskip("pinocchio")
    model = pin.buildModelFromUrdf(str(_source_urdf()))  # fixed base: pelvis at the origin
    data = model.createData()
    cfg = load_station_config()
    control = make_control_plant(cfg, {})
    plant = control.plant
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(0)
    X_W_pelvis = plant.GetFrameByName("pelvis").CalcPoseInWorld(context)
    worst = 0.0
    for _ in range(20):
        q_pin = pin.neutral(model)
        q_drake = np.zeros(plant.num_positions())
        for side in ("left", "right"):
            for name in arm_joint_names(side) + ["waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint"]:
                joint = plant.GetJointByName(name)
                lo, hi = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
                value = rng.uniform(max(lo, -1.2), min(hi, 1.2))
                q_drake[joint.position_start()] = value
                q_pin[model.joints[model.getJointId(name)].idx_q] = value
        plant.SetPositions(context, q_drake)
        pin.framesForwardKinematics(model, data, q_pin)
        for side in ("left", "right"):
            frame = f"{side}_wrist_yaw_link"
            X_PW = X_W_pelvis.inverse().multiply(plant.GetFrameByName(frame).CalcPoseInWorld(context))
            p_pin = data.oMf[model.getFrameId(frame)].translation
            worst = max(worst, float(np.linalg.norm(X_PW.translation() - p_pin)))
    assert worst < 1e-3


def _task_objects_visible(pipeline, context, min_pixels=80):
    labels = label_image(pipeline, context)
    return {name: int((labels == int(body.index())).sum()) >= min_pixels
            for name, body in pipeline.station.objects.items()}


@pytest.mark.parametrize("name", SCENARIOS)
def test_scenario_builds_simulates_and_head_camera_sees_its_objects(name):
    scenario = with_overrides(load_scenario(name), duration=0.2)
    result = run_instance(sample_instance(scenario), name=name)
    assert result.summary["status"] == "ok", result.summary.get("error")
    assert result.summary["sim_time"] == pytest.approx(0.2)
    context = result.pipeline.diagram.CreateDefaultContext()  # the plant's defaults: the initial state
    visible = _task_objects_visible(result.pipeline, context)
    assert all(visible.values()), visible


def test_camera_sees_the_simulated_state_through_the_render_world():
    pipeline = build_g1_pipeline(sample_instance(load_scenario("g1/grasp_lift"), nominal=True))
    context = pipeline.diagram.CreateDefaultContext()
    plant = pipeline.station.plant
    body = pipeline.station.objects["wooden_block"]
    before = np.argwhere(label_image(pipeline, context) == int(body.index())).mean(axis=0)
    plant_context = plant.GetMyMutableContextFromRoot(context)
    X = plant.GetFreeBodyPose(plant_context, body)
    plant.SetFreeBodyPose(plant_context, body, RigidTransform(X.rotation(), X.translation() + [0, 0.1, 0]))
    after = np.argwhere(label_image(pipeline, context) == int(body.index())).mean(axis=0)
    # +y in world is to the image's left (the camera looks along +x): the block's column falls.
    assert before[1] - after[1] > 40


@pytest.mark.parametrize("name", SCENARIOS)
def test_idle_hands_start_clear_of_the_table(name):
    scenario = load_scenario(name)
    idle = [side for side in ("left", "right") if not scenario.arm(side).waypoints]
    for seed in (scenario.seed, scenario.seed + 1):
        pipeline = build_g1_pipeline(sample_instance(scenario, seed), camera=False)
        context = pipeline.diagram.CreateDefaultContext()
        query = pipeline.diagram.GetOutputPort("query_object").Eval(context)
        inspector = query.inspector()
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(0.03):
            names = [pipeline.station.plant.GetBodyFromFrameId(inspector.GetFrameId(g)).name()
                     for g in (pair.id_A, pair.id_B)]
            if "table" in names:
                other = next(n for n in names if n != "table")
                assert other.split("_")[0] not in idle, \
                    f"{name} seed {seed}: {other} {pair.distance:.3f} m above the table"


def test_waypoints_that_turn_with_the_frame_follow_the_objects_yaw():
    from pydrake.math import RollPitchYaw
    scenario = load_scenario("g1/grasp_lift")
    instance = sample_instance(scenario, 4)
    yaw = instance.object_offsets["wooden_block"][1][2]
    assert abs(yaw) > 0.1
    station = build_g1_pipeline(instance, camera=False).station
    plan = motion_plans(instance, X_WT=RigidTransform(load_station_config().table_xyz), X_WO=station.X_WO,
                        X_WH=station.X_WH)["right"]
    X_WO = station.X_WO["wooden_block"]
    grasp = plan.poses[3]  # t = 2.5: the hand point at the block's centre + 1.2 cm
    assert RollPitchYaw(grasp.rotation()).yaw_angle() == pytest.approx(yaw, abs=1e-9)
    assert np.allclose(grasp.translation(), X_WO.translation() + [0, 0, 0.012], atol=1e-9)
    approach = plan.poses[1]  # 7 cm behind the block along its own x axis
    offset = approach.translation() - X_WO.translation()
    assert np.allclose(offset[:2], -0.07 * np.array([np.cos(yaw), np.sin(yaw)]), atol=1e-9)


def test_head_camera_image_differs_between_scenes():
    images = []
    for name in ("g1/grasp_lift", "g1/apply_pressure"):
        pipeline = build_g1_pipeline(sample_instance(load_scenario(name), nominal=True))
        context = pipeline.diagram.CreateDefaultContext()
        images.append(head_camera_image(pipeline, context).astype(float))
    assert images[0].shape == (480, 640, 3)
    assert np.abs(images[0] - images[1]).mean() > 5.0


def test_same_seed_same_instance_and_other_seed_differs():
    s = load_scenario("g1/dual_placement")
    a, b, c = sample_instance(s, 11), sample_instance(s, 11), sample_instance(s, 12)
    assert a.object_offsets == b.object_offsets and a.camera_offset == b.camera_offset
    assert a.initial_posture == b.initial_posture and a.light_intensity == b.light_intensity
    assert a.object_offsets != c.object_offsets


def test_nominal_instance_has_no_randomization():
    inst = sample_instance(load_scenario("g1/grasp_lift"), 5, nominal=True)
    assert all(np.allclose(d[0], 0) and np.allclose(d[1], 0) for d in inst.object_offsets.values())
    assert np.allclose(inst.camera_offset[0], 0) and inst.light_intensity == 1.0


def test_robot_at_rest_holds_its_posture_with_gravity_feed_forward():
    scenario = Scenario(duration=1.0, randomization=load_scenario("g1/grasp_lift").randomization)
    result = run_instance(sample_instance(scenario, nominal=True))
    assert result.summary["status"] == "ok"
    for side in ("left", "right"):
        assert result.summary["tracking"][side]["max_error"] < 0.005


def test_record_writes_recording_image_summary_and_timeseries(tmp_path, capsys):
    out = tmp_path / "rec"
    code = app.main(["run", "g1/grasp_lift", "--record", str(out), "--duration", "0.3", "--seed", "4"])
    assert code == 0
    for f in ("recording.html", "head_camera.png", "summary.json", "timeseries.csv"):
        assert (out / f).stat().st_size > 0, f
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == "g1/grasp_lift" and summary["seed"] == 4
    assert summary["real_time_factor"] > 0 and summary["sim_time"] == pytest.approx(0.3)
    assert set(summary["tracking"]) == {"left", "right"}
    assert "meshcat" in (out / "recording.html").read_text()[:200000].lower()
    assert Image.open(out / "head_camera.png").size == (640, 480)
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "time" and "right_act_z" in header and "wooden_block_force" in header


def test_failed_run_still_writes_what_was_recorded(tmp_path):
    bad = ArmParameters(K=(3, 3, 3), D=(2, 2, 2), gripper_angle=5.0)  # outside the finger limits
    scenario = with_overrides(load_scenario("g1/grasp_lift"), duration=0.5)
    result = run_instance(sample_instance(scenario), record_dir=tmp_path,
                          control_parameters=ControlParameters(left=bad, right=bad))
    assert result.summary["status"] == "failed"
    assert "gripper angle" in result.summary["error"]
    for f in ("recording.html", "head_camera.png", "summary.json", "timeseries.csv"):
        assert (tmp_path / f).exists(), f
    assert json.loads((tmp_path / "summary.json").read_text())["status"] == "failed"


def test_list_prints_one_g1_name_per_line(capsys):
    assert app.main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line for line in lines if line.startswith("g1/")] == SCENARIOS


def test_unknown_scenario_exits_2_with_one_line_listing_names(capsys):
    assert app.main(["run", "g1/no_such_task"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "g1/no_such_task" in err[0] and "g1/apply_pressure" in err[0]


@pytest.mark.parametrize("text, field", [
    ("duration: abc\n", "duration"),
    ("durashun: 2\n", "durashun"),
    ("objects:\n  - {name: egg, model: egg.sdf, xyz: [0, 0, zz]}\n", "objects[0].xyz[2]"),
    ("objects:\n  - {name: egg, model: no_such.sdf, xyz: [0, 0, 0]}\n", "objects[0].model"),
    ("right: {waypoints: [{t: 1, xyz: [0, 0, 0], relative_to: moon}]}\n", "right.waypoints[0].relative_to"),
    ("right: {waypoints: [{t: 2, xyz: [0, 0, 0]}, {t: 1, xyz: [0, 0, 0]}]}\n", "right.waypoints"),
    ("objects: [\n", "line"),
])
def test_malformed_scenario_gives_one_line_naming_file_and_field(tmp_path, text, field):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(UserError) as e:
        load_scenario_file(path)
    message = str(e.value)
    assert "\n" not in message and "bad.yaml" in message and field in message


def test_render_writes_png_and_ground_truth(tmp_path, capsys):
    out = tmp_path / "view.png"
    assert app.main(["render", "g1/dual_placement", "--seed", "3", "--out", str(out)]) == 0
    truth = json.loads(out.with_suffix(".json").read_text())
    assert truth["impedance_id"] == "dual_placement" and truth["gripper_id"] == "egg_and_sauce_bottle"
    assert truth["task_label"] and {o["name"] for o in truth["objects"]} >= {"egg", "sauce_bottle"}
    assert Image.open(out).size == (640, 480)


def test_render_with_other_seed_moves_the_objects(tmp_path):
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    app.main(["render", "g1/grasp_lift", "--seed", "1", "--out", str(a)])
    app.main(["render", "g1/grasp_lift", "--seed", "2", "--out", str(b)])
    pa = json.loads(a.with_suffix(".json").read_text())["objects"][0]["xyz"]
    pb = json.loads(b.with_suffix(".json").read_text())["objects"][0]["xyz"]
    assert not np.allclose(pa, pb)


def test_pinned_label_goes_through_retrieval_to_the_controller(tmp_path, capsys):
    out = tmp_path / "rec"
    code = app.main(["run", "g1/grasp_lift", "--label", "grasp the wooden block and lift it",
                     "--duration", "0.3", "--record", str(out)])
    assert code in (0, 1)  # a 0.3 s run cannot lift the block: success is False, the run itself is ok
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "ok"
    cp = summary["control_parameters"]
    assert cp["impedance_id"] == "grasp_lift" and cp["gripper_id"] == "wooden_block" and not cp["abstained"]
    assert summary["task_inference"]["source"] == "pinned"
    assert (out / "z_tracking.png").exists() and (out / "forces.png").exists()


def test_gains_override_retrieved_parameters_but_keep_the_gripper_angle(tmp_path):
    out = tmp_path / "rec"
    app.main(["run", "g1/grasp_lift", "--label", "grasp the wooden block from the table and lift it",
              "--gains", "right:9,2", "--duration", "0.2", "--record", str(out)])
    cp = json.loads((out / "summary.json").read_text())["control_parameters"]
    assert cp["right"]["K"] == [9.0, 9.0, 9.0] and cp["right"]["D"] == [2.0, 2.0, 2.0]
    assert cp["gripper_id"] == "wooden_block" and cp["right"]["gripper_angle"] == pytest.approx(0.24)


def test_run_reads_the_task_from_the_head_camera_by_default(tmp_path):
    out = tmp_path / "rec"
    app.main(["run", "g1/pick_tomato", "--seed", "3000123", "--duration", "0.3", "--record", str(out)])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["task_inference"]["source"] == "embedded"
    assert summary["task_inference"]["trace"], "the question trace is kept"
    assert summary["control_parameters"]["impedance_id"] == "pick_tomato"
    assert summary["control_parameters"]["gripper_id"] == "tomato"


def test_station_exports_the_ports_the_pipeline_uses_sized_from_the_plant():
    from diagrams.g1.station import build_g1_station
    cfg = load_station_config()
    station = build_g1_station(sample_instance(load_scenario("g1/grasp_lift"), nominal=True), cfg=cfg)
    diagram, plant, g1 = station.diagram, station.plant, station.g1
    assert diagram.get_name() == "g1_station"
    assert [diagram.get_input_port(i).get_name() for i in range(diagram.num_input_ports())] == ["desired_state"]
    assert diagram.GetInputPort("desired_state").size() == plant.get_desired_state_input_port(g1).size()
    assert diagram.GetInputPort("desired_state").size() == 2 * plant.num_actuators(g1)
    assert diagram.GetOutputPort("robot_state").size() == plant.num_positions(g1) + plant.num_velocities(g1)
    assert diagram.GetOutputPort("net_actuation").size() == plant.num_actuators(g1)
    for name in ("body_poses", "contact_results", "query_object", "head_camera_rgb", "head_camera_depth",
                 "perception_image", "perception_label_image"):
        assert diagram.HasOutputPort(name), name
    context = diagram.CreateDefaultContext()
    # A fresh context is the instance's initial state (the plant's defaults).
    assert np.array_equal(diagram.GetOutputPort("robot_state").Eval(context)[:plant.num_positions(g1)],
                          station.control.q0)
    poses = diagram.GetOutputPort("body_poses").Eval(context)
    X = poses[int(station.objects["wooden_block"].index())]
    assert np.allclose(X.GetAsMatrix4(), station.X_WO["wooden_block"].GetAsMatrix4(), atol=1e-12)
    image = diagram.GetOutputPort("perception_image").Eval(context)
    assert (image.width(), image.height()) == (cfg.camera.width, cfg.camera.height)
    without = build_g1_station(sample_instance(load_scenario("g1/grasp_lift"), nominal=True), cfg=cfg, camera=False)
    assert not without.diagram.HasOutputPort("head_camera_rgb")


def test_pipeline_outputs_evaluate_on_a_default_context():
    from diagrams.g1.pipeline import ParameterSource
    instance = sample_instance(load_scenario("g1/grasp_lift"))
    pipeline = build_g1_pipeline(instance, source=ParameterSource(label="grasp the wooden block and lift it"))
    diagram = pipeline.diagram
    assert diagram.get_name() == "g1_tabletop" and diagram.num_input_ports() == 0
    names = {diagram.get_output_port(i).get_name() for i in range(diagram.num_output_ports())}
    assert names == {"control_parameters", "task_inference", "telemetry", "robot_state", "body_poses",
                     "contact_results", "query_object", "head_camera_rgb", "perception_image",
                     "perception_label_image"}
    context = diagram.CreateDefaultContext()
    initialize_context(pipeline, context)
    assert diagram.GetOutputPort("task_inference").Eval(context).label == "grasp the wooden block and lift it"
    assert isinstance(diagram.GetOutputPort("control_parameters").Eval(context), ControlParameters)
    row = diagram.GetOutputPort("telemetry").Eval(context)
    assert len(row) == len(pipeline.telemetry_columns) and np.all(np.isfinite(row))
    c = dict(zip(pipeline.telemetry_columns, row))
    X_WH = pipeline.station.X_WH["right_hand"].translation()
    assert [c[f"right_act_{a}"] for a in "xyz"] == pytest.approx(X_WH, abs=1e-9)
    assert head_camera_image(pipeline, context).shape == (480, 640, 3)
    # Without a camera or retrieval: constant parameters, no camera ports, no task_inference.
    bare = build_g1_pipeline(instance, camera=False).diagram
    assert not bare.HasOutputPort("task_inference") and not bare.HasOutputPort("perception_image")
    params = bare.GetOutputPort("control_parameters").Eval(bare.CreateDefaultContext())
    assert params.right.K == tuple(load_station_config().control.default_K)


@pytest.mark.parametrize("old, new, field", [
    ("diff_ik_period: 0.02", "diff_ik_period: fast", "control.diff_ik_period"),
    ("  posture_gain: 0.05", "  posture_gian: 0.05", "control.posture_gian"),
    ("  - {prefix: waist, kp: 400.0, kd: 20.0}", "  - {prefix: waist, kp: x, kd: 20.0}", "pd_gains[0].kp"),
    ("  time_step: 0.01", "  time_step: [0.01]", "plant.time_step"),
    ("  fps: 1.0 ", "  fps: fast ", "camera.fps"),
    ("  time_step: 0.01", "  time_stepp: 0.01", "time_stepp"),
    ("  observer_gain: 50.0", "", "impedance.observer_gain"),
    ("table_xyz: [0.55, 0.0, 0.78]", "table_xyz: [0.55, 0.0, 0.78", "line"),
])
def test_bad_station_config_gives_one_line_naming_file_and_field(tmp_path, old, new, field):
    from models.g1.config import STATION_CONFIG
    text = STATION_CONFIG.read_text()
    assert old in text
    path = tmp_path / "bad_station.yaml"
    path.write_text(text.replace(old, new))
    with pytest.raises(UserError) as e:
        load_station_config(path)
    message = str(e.value)
    assert "\n" not in message and "bad_station.yaml" in message and field in message, message


@pytest.mark.slow
def test_example_diagram_is_the_default_perception_pipeline():
    from diagrams.g1.run import example_diagram
    diagram = example_diagram()
    assert diagram.get_name() == "g1_tabletop"
    dot = diagram.GetGraphvizString(max_depth=1)
    assert "g1_station" in dot and "diff_ik" in dot and "telemetry" in dot
