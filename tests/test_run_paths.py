"""`app.py run` and `app.py eval` go through one run function per robot: the same scenario
and seed give the same summary (timing aside), and the typed specs round-trip through their
report form."""
import json

import pytest

import app
from cli.options import G1_OPTIONS, FETCH_OPTIONS
from common.errors import UserError
from common.evaluation import comparable, split_timing
from diagrams.fetch.spec import FetchRunSpec
from diagrams.g1.spec import G1RunSpec
from diagrams.runs import row_of, spec_from_dict


def _same_summary(tmp_path, argv_run, argv_eval):
    assert app.main(argv_run + ["--record", str(tmp_path / "run")]) in (0, 1)
    ran = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert app.main(argv_eval + ["--out", str(tmp_path / "eval.json")]) == 0
    row = json.loads((tmp_path / "eval.json").read_text())["runs"][0]
    from_eval = comparable({k: v for k, v in split_timing(row).items() if k not in ("spec", "scenario", "seed")})
    # summary.json names its non-finite fields in "non_finite" (common/jsonio.py); a report row does not.
    from_run = comparable({k: v for k, v in split_timing(row_of(ran)).items()
                           if k not in ("scenario", "seed", "non_finite")})
    assert from_run == from_eval
    assert row["seed"] == ran["seed"]


def test_g1_run_and_eval_of_one_seed_give_the_same_summary(tmp_path):
    opts = ["--duration", "0.3", "--label", "grasp and lift a wooden block with the right hand"]
    _same_summary(tmp_path, ["run", "g1/grasp_lift", "--seed", "11", *opts],
                  ["eval", "g1/grasp_lift", "--seeds", "11", *opts])


def test_fetch_run_and_eval_of_one_seed_give_the_same_summary(tmp_path):
    opts = ["--agent", "expert", "--max-steps", "2"]
    _same_summary(tmp_path, ["run", "fetch/pick_place", "--seed", "5", *opts],
                  ["eval", "fetch/pick_place", "--seeds", "5", *opts])


def test_run_and_eval_share_one_option_table():
    parser = app.build_parser()
    dests = {o.dest for o in G1_OPTIONS + FETCH_OPTIONS}
    run = vars(parser.parse_args(["run", "g1/grasp_lift"]))
    ev = vars(parser.parse_args(["eval", "g1/grasp_lift", "--seeds", "0", "--out", "r.json"]))
    assert dests <= run.keys() and dests <= ev.keys()
    assert {d: run[d] for d in dests} == {d: ev[d] for d in dests}  # the same defaults


@pytest.mark.parametrize("spec", [
    G1RunSpec(scenario="g1/grasp_lift", seed=3),
    G1RunSpec(scenario="g1/apply_pressure", seed=0, pin_label=True, gains=["right:2,1"], perturb=["obstacle"],
              duration=2.0),
    FetchRunSpec(scenario="fetch/pick_place", seed=900001, agent="expert", max_steps=40),
])
def test_a_spec_round_trips_through_its_report_form(spec):
    assert spec_from_dict(json.loads(json.dumps(spec.as_dict()))) == spec


def test_a_report_spec_with_an_unknown_field_or_robot_is_one_line():
    with pytest.raises(UserError, match="unknown field 'wheels'"):
        spec_from_dict({"robot": "g1", "scenario": "g1/grasp_lift", "seed": 1, "wheels": 4})
    with pytest.raises(UserError, match="robot"):
        spec_from_dict({"robot": "spot", "scenario": "x", "seed": 1})


def test_a_pinned_label_and_a_vlm_exclude_each_other_in_run_and_eval(tmp_path, capsys):
    assert app.main(["run", "g1/grasp_lift", "--label", "x", "--vlm", "embedded"]) == 2
    assert app.main(["eval", "g1/grasp_lift", "--seeds", "0:2", "--label", "x", "--vlm", "embedded",
                     "--out", str(tmp_path / "r.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all("--label and --vlm exclude each other" in line for line in err)
    assert not (tmp_path / "r.json").exists()
