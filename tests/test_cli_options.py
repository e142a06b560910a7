"""`app.py run / render / calibrate / export-owmm / dataset`: a scenario by name or by path;
options of the other robot and out-of-range numbers are one-line errors, exit 2, before
anything is built."""
import shutil

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app import build_parser, main
from common.errors import UserError
from common.options import SEED_MAX, check_duration, check_seed
from common.paths import REPO
from cli.options import spec_from_args
from scenarios.catalog import resolve


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("argv, words", [
    (["run", "fetch/quick", "--gains", "2,1"], ["Fetch scenario", "--gains"]),
    (["run", "fetch/quick", "--duration", "5"], ["--duration"]),
    (["run", "fetch/quick", "--label", "grasp"], ["--label"]),
    (["run", "fetch/quick", "--vlm", "embedded", "--trust-remote-code"], ["--vlm", "--trust-remote-code"]),
    (["run", "g1/grasp_lift", "--agent", "expert"], ["G1 scenario", "--agent"]),
    (["run", "g1/grasp_lift", "--max-steps", "3"], ["--max-steps"]),
])
def test_options_of_the_other_robot_are_an_error(argv, words, capsys):
    assert main(argv) == 2
    err = one_line_error(capsys)
    for w in words:
        assert w in err


@pytest.mark.parametrize("argv, flag", [
    (["run", "g1/grasp_lift", "--duration", "inf"], "--duration"),
    (["run", "g1/grasp_lift", "--duration", "nan"], "--duration"),
    (["run", "g1/grasp_lift", "--duration", "-1"], "--duration"),
    (["run", "g1/grasp_lift", "--duration", "1e9"], "--duration"),
    (["run", "g1/grasp_lift", "--seed", "-1"], "--seed"),
    (["run", "g1/grasp_lift", "--seed", str(2**40)], "--seed"),
    (["run", "fetch/pick_place", "--max-steps", "0"], "--max-steps"),
    (["run", "fetch/pick_place", "--max-steps", "-1"], "--max-steps"),
    (["render", "g1/grasp_lift", "--seed", "-3", "--out", "x.png"], "--seed"),
    (["calibrate", "g1/grasp_lift", "--seeds", "5:5"], "--seeds"),
    (["calibrate", "g1/grasp_lift", "--k-scales", "1,nan"], "--k-scales"),
    (["export-owmm", "--split", "test", "--offset", "-5", "--out", "unused"], "--offset"),
    (["export-owmm", "--split", "test", "--episodes", "0", "--out", "unused"], "--episodes"),
    (["dataset", "--n", "2", "--seed", "-4", "--out", "unused"], "--seed"),
    (["dataset", "--n", "2", "--seed", "1000000", "--recipe", "nope", "--out", "unused"], "--recipe"),
    (["dataset", "--n", "2", "--seed", "1000000", "--render-scale", "2", "--out", "unused"], "--render-scale"),
    (["diagram", "g1", "--out", "x.svg", "--depth", "0"], "--depth"),
])
def test_numeric_options_out_of_range_are_one_line_errors(argv, flag, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert flag in one_line_error(capsys)
    assert not any(tmp_path.iterdir())  # nothing was written


def test_a_fixed_layout_fetch_scenario_refuses_a_seed(capsys):
    assert main(["run", "fetch/quick", "--seed", "3"]) == 2
    assert "--seed does not apply" in one_line_error(capsys)


def test_a_scenario_file_outside_the_repository_is_found_by_path_and_its_robot_by_its_fields(tmp_path):
    g1 = shutil.copy(REPO / "scenarios/g1/grasp_lift.yaml", tmp_path / "my_lift.yaml")
    fetch = shutil.copy(REPO / "scenarios/fetch/quick.yaml", tmp_path / "my_room.yaml")
    assert resolve(str(g1)).robot == "g1" and resolve(str(fetch)).robot == "fetch"
    assert resolve("g1/grasp_lift").path == REPO / "scenarios/g1/grasp_lift.yaml"


def test_a_scenario_path_that_is_not_a_scenario_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(b"\xff\xfe not utf-8")
    assert main(["run", str(bad)]) == 2
    assert "not UTF-8" in one_line_error(capsys)
    other = tmp_path / "other.yaml"
    other.write_text("flavour: vanilla\n")
    assert main(["run", str(other)]) == 2
    assert "neither a G1 scenario" in one_line_error(capsys)
    assert main(["run", str(tmp_path / "missing.yaml")]) == 2
    assert "no such scenario file" in one_line_error(capsys)


def test_a_users_g1_scenario_file_runs_by_path(tmp_path, capsys):
    path = shutil.copy(REPO / "scenarios/g1/grasp_lift.yaml", tmp_path / "my_lift.yaml")
    record = tmp_path / "rec"
    assert main(["run", str(path), "--duration", "0.1", "--label", "grasp and lift a wooden block",
                 "--record", str(record)]) == 0
    assert (record / "summary.json").exists()
    assert str(path) in capsys.readouterr().out


NUMBER_TEXT = st.one_of(st.integers(-2**70, 2**70).map(str), st.floats(allow_nan=True, allow_infinity=True).map(repr),
                        st.sampled_from(["nan", "inf", "-inf", "1e400", "0", "-0.0"]))


@settings(max_examples=300, derandomize=True, deadline=None)
@given(seed=st.one_of(st.none(), st.integers(-2**70, 2**70)), duration=st.one_of(st.none(), NUMBER_TEXT),
       max_steps=st.one_of(st.none(), st.integers(-2**40, 2**40)), robot=st.sampled_from(["g1", "fetch"]))
def test_run_option_checks_accept_only_values_in_range_and_fail_in_one_line(seed, duration, max_steps, robot):
    argv = ["run", "g1/grasp_lift" if robot == "g1" else "fetch/pick_place"]
    argv += [] if seed is None else [f"--seed={seed}"]
    argv += [] if duration is None or robot == "fetch" else [f"--duration={duration}"]
    argv += [] if max_steps is None or robot == "g1" else [f"--max-steps={max_steps}"]
    args = build_parser().parse_args(argv)
    try:
        spec_from_args(args, args.name, robot, args.seed).check_options()
    except UserError as e:
        assert "\n" not in str(e)
        return
    assert args.seed is None or 0 <= args.seed <= SEED_MAX
    assert args.duration is None or 0 < args.duration <= 3600
    assert args.max_steps is None or 1 <= args.max_steps <= 1000


@settings(max_examples=200, derandomize=True, deadline=None)
@given(st.one_of(st.integers(), st.floats(allow_nan=True, allow_infinity=True), st.booleans(), st.text(max_size=5)))
def test_seed_and_duration_checks_never_coerce(value):
    for check in (check_seed, check_duration):
        try:
            out = check(value)
        except UserError as e:
            assert "\n" not in str(e)
            continue
        assert not isinstance(value, (bool, str))
        assert out == value
