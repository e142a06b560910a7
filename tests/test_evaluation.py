"""The evaluation runner (common/evaluation.py) and `app.py eval` (cli/eval.py, diagrams/runs.py):
report format, resume, a failing run, same rows on every engine."""
import json
import os

import pytest

from common.errors import UserError
from common.evaluation import comparable, evaluate, spec_key
from diagrams.runs import parse_seeds


def toy_worker(spec: dict) -> dict:
    """A stand-in for a simulation: a deterministic function of the spec (and timing)."""
    if spec.get("fail"):
        raise RuntimeError(f"seed {spec['seed']} breaks\nsecond line")
    return {"scenario": spec["scenario"], "seed": spec["seed"], "success": spec["seed"] % 2 == 0,
            "max_contact_force": 1.5 * spec["seed"], "wall_time": 0.01 * os.getpid(), "nan": float("nan")}


def specs(n=4, **extra):
    return [{"robot": "toy", "scenario": "toy/a", "seed": s, **extra} for s in range(n)]


def test_report_has_engine_command_and_one_row_per_spec_in_order(tmp_path):
    out = tmp_path / "r.json"
    report = evaluate(specs(), toy_worker, out=out, command=["app.py", "eval"], progress=False, in_process=True)
    on_disk = json.loads(out.read_text())
    assert on_disk["engine"] == "process" and on_disk["command"] == ["app.py", "eval"]
    assert [r["seed"] for r in on_disk["runs"]] == [0, 1, 2, 3]
    row = on_disk["runs"][1]
    assert row["scenario"] == "toy/a" and row["spec"]["seed"] == 1 and row["success"] is False
    assert "wall_time" not in row and "wall_time" in row["timing"]  # machine-dependent: under timing
    assert row["nan"] is None and "runs[1].nan" in on_disk["non_finite"]  # valid JSON
    assert len(report["runs"]) == 4


def test_a_failing_run_is_a_row_with_its_error_and_the_batch_goes_on(tmp_path):
    batch = specs(3)
    batch[1]["fail"] = True
    report = evaluate(batch, toy_worker, out=tmp_path / "r.json", progress=False, in_process=True)
    rows = report["runs"]
    assert [r["seed"] for r in rows] == [0, 1, 2]
    assert rows[1]["success"] is False and rows[1]["runner_error"] == "RuntimeError: seed 1 breaks"
    assert "runner_error" not in rows[0] and "runner_error" not in rows[2]


def test_resume_skips_runs_already_in_the_report(tmp_path):
    out = tmp_path / "r.json"
    evaluate(specs(2), toy_worker, out=out, progress=False, in_process=True)
    calls = []

    def counting(spec):
        calls.append(spec["seed"])
        return toy_worker(spec)

    report = evaluate(specs(4), counting, out=out, resume=True, progress=False, in_process=True)
    assert calls == [2, 3]
    assert [r["seed"] for r in report["runs"]] == [0, 1, 2, 3]


def test_resume_refuses_a_file_that_is_not_a_report(tmp_path):
    out = tmp_path / "r.json"
    out.write_text("{\"rows\": 1}")
    with pytest.raises(UserError, match="not an eval report"):
        evaluate(specs(1), toy_worker, out=out, resume=True, progress=False, in_process=True)


def test_the_same_run_twice_in_a_batch_is_refused():
    with pytest.raises(UserError, match="same run twice"):
        evaluate(specs(2) + specs(1), toy_worker, progress=False, in_process=True)


def test_process_pool_gives_the_rows_of_the_serial_run():
    serial = evaluate(specs(4), toy_worker, in_process=True, progress=False)["runs"]
    pooled = evaluate(specs(4), toy_worker, workers=2, progress=False)["runs"]
    assert [comparable(r) for r in serial] == [comparable(r) for r in pooled]
    assert {r["timing"]["worker_pid"] for r in pooled} != {os.getpid()}  # really in other processes


@pytest.mark.slow
def test_ray_local_gives_the_rows_of_the_process_pool():
    pytest.importorskip("ray")
    pooled = evaluate(specs(3), toy_worker, workers=2, progress=False)["runs"]
    report = evaluate(specs(3), toy_worker, workers=2, engine="ray", progress=False)
    assert report["engine"] == "ray" and report["ray_version"]
    assert [comparable(r) for r in report["runs"]] == [comparable(r) for r in pooled]


def test_spec_key_ignores_key_order():
    assert spec_key({"a": 1, "b": [1, 2]}) == spec_key({"b": [1, 2], "a": 1})


@pytest.mark.parametrize("text,seeds", [("3:6", [3, 4, 5]), ("1,5,9", [1, 5, 9]), ("7", [7])])
def test_seed_ranges_exclude_their_end(text, seeds):
    assert parse_seeds(text) == seeds


def test_split_seeds_are_the_fetch_splits_first_episodes():
    from scenarios.fetch.homes import split_seeds
    assert parse_seeds("test:3") == split_seeds("test", 3)


@pytest.mark.parametrize("text", ["5:5", "a:b", "1,1", "-1", ""])
def test_bad_seed_text_is_one_line_error(text):
    with pytest.raises(UserError, match="--seeds"):
        parse_seeds(text)


def test_eval_refuses_options_of_the_other_robot(tmp_path, capsys):
    import app
    code = app.main(["eval", "fetch/pick_place", "--seeds", "0:1", "--pin-label", "--out", str(tmp_path / "r.json")])
    assert code == 2 and "--pin-label does not apply" in capsys.readouterr().err


def test_eval_refuses_to_overwrite_a_report_without_resume(tmp_path, capsys):
    import app
    out = tmp_path / "r.json"
    out.write_text("{}")
    code = app.main(["eval", "g1/grasp_lift", "--seeds", "0:1", "--out", str(out)])
    assert code == 2 and "--resume" in capsys.readouterr().err


def test_eval_checks_gains_before_any_run(tmp_path, capsys):
    import app
    code = app.main(["eval", "g1/grasp_lift", "--seeds", "0:1", "--gains", "right:1e9,1",
                     "--out", str(tmp_path / "r.json")])
    assert code == 2 and "--gains" in capsys.readouterr().err
    assert not (tmp_path / "r.json").exists()


def test_eval_of_a_short_g1_run_writes_its_summary_as_a_row(tmp_path):
    import app
    out = tmp_path / "r.json"
    code = app.main(["eval", "g1/grasp_lift", "--seeds", "1", "--pin-label", "--duration", "0.2", "--out", str(out)])
    row = json.loads(out.read_text())["runs"][0]
    assert code == 0 and row["scenario"] == "g1/grasp_lift" and row["seed"] == 1
    assert row["status"] == "ok" and row["sim_time"] == pytest.approx(0.2)
    assert row["control_parameters"]["impedance_id"] == "grasp_lift" and "success" in row
    assert row["timing"]["wall_time"] > 0


def test_one_worker_runs_in_a_replaceable_process_not_in_the_caller():
    from common.evaluation import TASKS_PER_WORKER
    rows = evaluate(specs(TASKS_PER_WORKER + 1), toy_worker, workers=1, progress=False)["runs"]
    pids = [r["timing"]["worker_pid"] for r in rows]
    assert os.getpid() not in pids
    assert len(set(pids)) == 2  # replaced after TASKS_PER_WORKER runs


def test_eval_keeps_every_other_row_when_one_runs_worker_dies_and_resume_reruns_it(tmp_path, monkeypatch):
    """The real `app.py eval` path (Fetch, one decision per episode): the run whose worker is
    killed on every attempt is the one row with a runner_error, and `--resume` runs it again."""
    import app
    from cli.eval import make_specs
    from common.pool import TEST_KILL_KEY

    out = tmp_path / "r.json"
    argv = ["eval", "fetch/pick_place", "--seeds", "0:3", "--agent", "expert", "--max-steps", "1", "--out", str(out)]
    killed = spec_key(make_specs(app.build_parser().parse_args(argv))[1].as_dict())
    monkeypatch.setenv(TEST_KILL_KEY, killed)
    assert app.main(argv) == 1  # one run has a runner error
    rows = json.loads(out.read_text())["runs"]
    assert [r["seed"] for r in rows] == [0, 1, 2]
    assert rows[1]["runner_error"] == "worker died (signal 9: SIGKILL), 2 attempts"
    assert "runner_error" not in rows[0] and "runner_error" not in rows[2] and rows[0]["decisions"] == 1
    monkeypatch.delenv(TEST_KILL_KEY)
    assert app.main(argv + ["--resume"]) == 0
    again = json.loads(out.read_text())["runs"]
    assert [comparable(r) for r in again[::2]] == [comparable(r) for r in rows[::2]]  # kept, not rerun
    assert [r["timing"]["worker_pid"] for r in again[::2]] == [r["timing"]["worker_pid"] for r in rows[::2]]
    assert "runner_error" not in again[1] and again[1]["seed"] == 1 and again[1]["decisions"] == 1
