"""Model-error perturbations: the typed block and its errors (file and field), the
`--perturb` spelling, and that the world moves while the plan does not."""
import numpy as np
import pytest
from pydrake.math import RigidTransform

from common.errors import UserError
from cli.options import G1_ONLY, check_robot_options
from diagrams.g1.pipeline import motion_plans
from diagrams.g1.station import build_g1_station
from models.g1.config import load_station_config
from scenarios.g1.perturbation import (
    OBSTACLE_NAME,
    Perturbation,
    obstacle_pose,
    parse_perturb_options,
    shift_direction,
)
from scenarios.g1.schema import (
    SCENARIO_DIR,
    load_scenario,
    load_scenario_file,
    sample_instance,
    with_perturbation,
)


def _write(tmp_path, block: str):
    text = (SCENARIO_DIR / "g1" / "grasp_lift.yaml").read_text() + block
    path = tmp_path / "perturbed.yaml"
    path.write_text(text)
    return path


def test_a_perturbation_block_loads_typed(tmp_path):
    s = load_scenario_file(_write(tmp_path, "perturbation: {height: 0.02, shift: 0.01, obstacle: true}\n"))
    assert s.perturbation == Perturbation(height=0.02, shift=0.01, obstacle=True)
    assert not load_scenario("g1/grasp_lift").perturbation.any()


@pytest.mark.parametrize("block, field", [
    ("perturbation: {height: 0.2}\n", "perturbation.height"),
    ("perturbation: {shift: -0.01}\n", "perturbation.shift"),
    ("perturbation: {height: .nan}\n", "perturbation.height"),
    ("perturbation: {obstacle: 3}\n", "perturbation.obstacle"),
    ("perturbation: {tilt: 1}\n", "perturbation.tilt"),
])
def test_bad_perturbation_block_names_file_and_field(tmp_path, block, field):
    with pytest.raises(UserError) as e:
        load_scenario_file(_write(tmp_path, block))
    text = str(e.value)
    assert "perturbed.yaml" in text and field in text and "\n" not in text


def test_perturb_options_parse_combine_and_refuse_bad_text():
    p = parse_perturb_options(["height=0.02", "shift=0.03", "obstacle"])
    assert p == Perturbation(height=0.02, shift=0.03, obstacle=True)
    assert parse_perturb_options(["height=-0.01"], Perturbation(shift=0.02)) == Perturbation(height=-0.01, shift=0.02)
    for bad, what in (["height"], "needs a value"), (["height=abc"], "number"), (["tilt=1"], "unknown"), \
                     (["shift=0.2"], "perturbation.shift"), (["height=0.01", "height=0.02"], "twice"), \
                     (["obstacle=maybe"], "obstacle"):
        with pytest.raises(UserError, match=what) as e:
            parse_perturb_options(bad)
        assert "\n" not in str(e.value)


def test_perturb_is_a_g1_only_run_option():
    assert "--perturb" in G1_ONLY

    class Args:
        name, seed, duration, max_steps, agent = "fetch/x", None, None, None, None
        perturb = ["obstacle"]
    with pytest.raises(UserError, match="--perturb"):
        check_robot_options(Args(), "fetch", Args.name)


def test_shift_direction_is_deterministic_per_seed_and_leaves_the_nominal_draw_alone():
    assert shift_direction(3) == shift_direction(3) != shift_direction(4)
    assert np.linalg.norm(shift_direction(3)) == pytest.approx(1.0)
    s = load_scenario("g1/pick_tomato")
    nominal = sample_instance(s, 5)
    shifted = sample_instance(with_perturbation(s, ["shift=0.03"]), 5)
    assert shifted.object_offsets == nominal.object_offsets  # the plan's instance is unchanged
    assert shifted.perturbation.shifted == ("tomato",)  # free objects move, the basket stays
    assert shifted.perturbation.shift_direction == shift_direction(5)
    # A scene without free objects on the table moves its fixtures.
    tool = sample_instance(with_perturbation(load_scenario("g1/tool_interaction"), ["shift=0.02"]))
    assert tool.perturbation.shifted == ("cheese_block",)


@pytest.fixture(scope="module")
def grasp_stations():
    cfg = load_station_config()
    s = load_scenario("g1/grasp_lift")
    nominal = sample_instance(s)
    perturbed = sample_instance(with_perturbation(s, ["height=0.02", "shift=0.03", "obstacle"]))
    return cfg, (nominal, build_g1_station(nominal, cfg=cfg, camera=False)), \
        (perturbed, build_g1_station(perturbed, cfg=cfg, camera=False))


def test_height_and_shift_move_the_world_but_not_the_waypoints(grasp_stations):
    cfg, (nominal, st0), (perturbed, st1) = grasp_stations
    p = perturbed.perturbation
    moved = st1.X_WO["wooden_block"].translation() - st0.X_WO["wooden_block"].translation()
    np.testing.assert_allclose(moved, [0.03 * p.shift_direction[0], 0.03 * p.shift_direction[1], 0.02], atol=1e-12)
    table = st1.plant.GetFrameByName("table")
    X_WT = table.CalcPoseInWorld(st1.plant.CreateDefaultContext())
    np.testing.assert_allclose(X_WT.translation(), np.add(cfg.table_xyz, [0, 0, 0.02]), atol=1e-12)
    # The plan: resolved against the unperturbed poses, identical waypoints.
    for st, inst in ((st0, nominal), (st1, perturbed)):
        assert st.X_WT_plan.IsExactlyEqualTo(RigidTransform(cfg.table_xyz))
    plans = [motion_plans(inst, X_WT=st.X_WT_plan, X_WO=st.X_WO_plan, X_WH=st.X_WH)
             for inst, st in ((nominal, st0), (perturbed, st1))]
    for a, b in zip(plans[0]["right"].poses, plans[1]["right"].poses):
        assert a.IsNearlyEqualTo(b, 1e-12)


def test_the_obstacle_is_in_the_plant_welded_on_the_raised_table(grasp_stations):
    cfg, (_, st0), (perturbed, st1) = grasp_stations
    assert st0.obstacle is None and not st0.plant.HasModelInstanceNamed(OBSTACLE_NAME)
    body = st1.obstacle
    assert body is not None and body.name() == OBSTACLE_NAME and st1.plant.HasModelInstanceNamed(OBSTACLE_NAME)
    X = body.EvalPoseInWorld(st1.plant.CreateDefaultContext())
    np.testing.assert_allclose(X.translation(), perturbed.perturbation.obstacle_world_xyz(), atol=1e-12)
    assert X.translation()[2] == pytest.approx(cfg.table_xyz[2] + 0.02)
    assert st1.plant.GetCollisionGeometriesForBody(body)  # it has contact geometry
    summary = perturbed.perturbation.summary()
    assert summary["obstacle"]["rule"] == "approach" and summary["shift"] == 0.03


def test_obstacle_rule_sweep_middle_or_before_the_target():
    z = 0.78
    # A sweep 3.5 cm above the table: in its middle, turned along it.
    xyz, yaw, rule = obstacle_pose([[0.3, -0.2, z + 0.07], [0.3, -0.2, z + 0.035], [0.3, 0.1, z + 0.035]],
                                   table_top_z=z)
    assert rule == "sweep" and xyz == pytest.approx((0.3, -0.05, z)) and yaw == pytest.approx(np.pi / 2)
    # A reach down to a target: before it, on the approach line.
    xyz, yaw, rule = obstacle_pose([[0.25, 0.0, z + 0.15], [0.28, 0.0, z + 0.09], [0.32, 0.0, z + 0.03]],
                                   table_top_z=z)
    assert rule == "approach" and xyz == pytest.approx((0.26, 0.0, z)) and yaw == pytest.approx(0.0)
