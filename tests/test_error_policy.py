"""The top-level error policy (app.py; DESIGN.md "Fail clearly") and valid JSON everywhere
(common/jsonio.py): one line on stderr per failure, the traceback of an unexpected one in a
log file, clean interrupts (Ctrl-C, SIGTERM) that keep what was recorded."""
from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import app
from common.errors import UserError
from common.jsonio import dumps, to_jsonable, write_json
from common.paths import REPO

ONE_LINE_UNEXPECTED = re.compile(r"^error: (\w+): (.*) \(traceback in (.+)\)$")


def strict_loads(text: str):
    """json.loads that refuses NaN / Infinity (what RFC 8259 and other readers do)."""
    def refuse(name):
        raise ValueError(f"non-standard JSON constant {name}")
    return json.loads(text, parse_constant=refuse)


def stderr_lines(capsys) -> list[str]:
    return [line for line in capsys.readouterr().err.splitlines() if line.strip()]


@pytest.fixture
def log_dir(tmp_path, monkeypatch):
    d = tmp_path / "logs"
    monkeypatch.setattr(app, "LOG_DIR", d)
    return d


# ---------------------------------------------------------------- one line, exit codes

def test_unexpected_exception_prints_one_line_and_writes_the_traceback_to_a_log_file(monkeypatch, capsys, log_dir):
    import cli.scenarios

    def broken_list(args):
        raise RuntimeError("boom in the list command\nsecond line of the message")

    monkeypatch.setattr(cli.scenarios, "cmd_list", broken_list)
    assert app.main(["list"]) == 1
    lines = stderr_lines(capsys)
    assert len(lines) == 1, lines
    m = ONE_LINE_UNEXPECTED.match(lines[0])
    assert m, lines[0]
    assert m.group(1) == "RuntimeError" and m.group(2) == "boom in the list command"
    log = m.group(3)
    assert os.path.dirname(log) == str(log_dir)
    assert re.fullmatch(r"app-\d{8}T\d{6}Z-\d+\.log", os.path.basename(log))
    with open(log) as fh:
        text = fh.read()
    assert "Traceback (most recent call last)" in text and "broken_list" in text
    assert "second line of the message" in text


def test_unexpected_exception_in_a_recorded_run_puts_the_traceback_in_the_record_dir(monkeypatch, capsys, tmp_path,
                                                                                      log_dir):
    import cli.scenarios

    def broken_run(args):
        raise ValueError("bad state")

    monkeypatch.setattr(cli.scenarios, "cmd_run", broken_run)
    record = tmp_path / "rec"
    assert app.main(["run", "g1/grasp_lift", "--record", str(record)]) == 1
    lines = stderr_lines(capsys)
    assert len(lines) == 1 and lines[0] == f"error: ValueError: bad state (traceback in {record / 'traceback.log'})"
    assert "broken_run" in (record / "traceback.log").read_text()
    assert not log_dir.exists()


def test_user_error_is_one_line_and_exit_2_without_a_log_file(monkeypatch, capsys, log_dir):
    import cli.scenarios

    def refusing_list(args):
        raise UserError("scenarios/g1/x.yaml: field 'duration' must be > 0")

    monkeypatch.setattr(cli.scenarios, "cmd_list", refusing_list)
    assert app.main(["list"]) == 2
    assert stderr_lines(capsys) == ["error: scenarios/g1/x.yaml: field 'duration' must be > 0"]
    assert not log_dir.exists()


def test_invalid_utf8_argument_is_one_line_and_exit_2(capsys):
    # How Python hands over the bytes b"g1/\xff" of the command line (surrogate escape).
    assert app.main(["run", os.fsdecode(b"g1/\xff")]) == 2
    lines = stderr_lines(capsys)
    assert len(lines) == 1 and "argument 2 is not valid UTF-8" in lines[0] and r"\xff" in lines[0]


def test_invalid_utf8_on_a_real_command_line_is_one_line_and_exit_2():
    proc = subprocess.run([sys.executable, str(REPO / "app.py"), "run", b"g1/\xff\xfe"], cwd=REPO,
                          capture_output=True, timeout=60, check=False)
    err = proc.stderr.decode("utf-8", "backslashreplace").strip().splitlines()
    assert proc.returncode == 2 and len(err) == 1 and "not valid UTF-8" in err[0], err


@pytest.mark.parametrize("sub", ["", "inner"])
def test_record_path_that_is_a_file_is_one_line_exit_2_before_building_and_leaves_the_file(
        monkeypatch, capsys, tmp_path, sub):
    import diagrams.g1.run

    def must_not_build(*a, **k):
        raise AssertionError("built although --record is a file")

    monkeypatch.setattr(diagrams.g1.run, "build_g1_pipeline", must_not_build)
    existing = tmp_path / "notes.txt"
    existing.write_text("keep me\n")
    record = existing / sub if sub else existing
    assert app.main(["run", "g1/grasp_lift", "--duration", "0.2", "--record", str(record)]) == 2
    lines = stderr_lines(capsys)
    assert len(lines) == 1 and lines[0].startswith(f"error: --record {record}: ") and "file" in lines[0], lines
    assert existing.read_text() == "keep me\n"


def test_sigterm_raises_in_the_main_thread_and_exits_130_with_one_line(monkeypatch, capsys):
    import cli.scenarios

    def long_list(args):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the handler interrupts this
        raise AssertionError("SIGTERM did not interrupt")

    monkeypatch.setattr(cli.scenarios, "cmd_list", long_list)
    before = signal.getsignal(signal.SIGTERM)
    assert app.main(["list"]) == 130
    assert stderr_lines(capsys) == ["error: interrupted by SIGTERM"]
    assert signal.getsignal(signal.SIGTERM) == before  # main() restores the previous handler


# ---------------------------------------------------------------- the JSON writer

def test_json_writer_turns_nan_and_inf_into_null_and_names_the_fields(tmp_path):
    obj = {"tracking": {"right": {"max_error": float("nan"), "mean_error": 0.01},
                        "left": {"max_error": np.float64("inf")}},
           "rows": [{"force": 1.0}, {"force": -math.inf}],
           "array": np.array([[1.0, np.nan], [np.float32(2.0), 3.0]]),
           "count": np.int64(7), "flag": np.bool_(True), "pair": (np.float32(0.5), 2)}
    _, found = to_jsonable(obj)
    assert found == ["tracking.right.max_error", "tracking.left.max_error", "rows[1].force", "array[0][1]"]
    path = write_json(tmp_path / "sub" / "out.json", obj)
    data = strict_loads(path.read_text())
    assert data["tracking"]["right"] == {"max_error": None, "mean_error": 0.01}
    assert data["tracking"]["left"]["max_error"] is None and data["rows"][1]["force"] is None
    assert data["array"] == [[1.0, None], [2.0, 3.0]]
    assert data["count"] == 7 and data["flag"] is True and data["pair"] == [0.5, 2]
    assert data["non_finite"] == found
    assert path.read_text().endswith("}\n")


def test_json_writer_leaves_finite_values_alone_and_adds_no_note():
    obj = {"a": 1.5, "b": [1, 2, {"c": "NaN"}], "d": None}
    assert strict_loads(dumps(obj)) == obj


def test_json_writer_notes_non_finite_in_top_level_lists_and_scalars():
    assert strict_loads(dumps([1.0, float("nan")])) == [1.0, None]
    assert strict_loads(dumps(np.float64("-inf"))) is None
    with pytest.raises(TypeError, match="object"):
        dumps({"x": object()})
    assert strict_loads(dumps({"x": object()}, default=lambda o: "obj")) == {"x": "obj"}


# ---------------------------------------------------------------- G1: interrupts and NaN

def _interrupting_simulator(after: float):
    """A Simulator whose monitor raises KeyboardInterrupt (what Ctrl-C does) once the
    simulated time passes `after`: the interrupt comes from inside AdvanceTo."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import EventStatus

    class InterruptedSimulator(Simulator):
        def __init__(self, diagram, *a):
            super().__init__(diagram, *a)

            def monitor(context):
                if context.get_time() > after:
                    raise KeyboardInterrupt
                return EventStatus.Succeeded()

            self.set_monitor(monitor)

    return InterruptedSimulator


def _skip_perception_and_retrieval(monkeypatch):
    """Builds with the station's default gains pinned (no VLM, no retrieval model to load:
    seconds instead of tens of seconds); the run is otherwise the one `app.py run` makes."""
    import diagrams.g1.run
    from diagrams.g1.pipeline import default_control_parameters
    from models.g1.config import load_station_config

    real = diagrams.g1.run.build_g1_pipeline
    pinned = default_control_parameters(load_station_config())
    monkeypatch.setattr(diagrams.g1.run, "build_g1_pipeline",
                        lambda instance, **k: real(instance, **{**k, "source": None, "control_parameters": pinned}))


def test_g1_run_interrupted_during_simulation_exits_130_and_writes_an_interrupted_summary(
        monkeypatch, capsys, tmp_path):
    import diagrams.g1.run

    monkeypatch.setattr(diagrams.g1.run, "Simulator", _interrupting_simulator(0.1))
    _skip_perception_and_retrieval(monkeypatch)
    record = tmp_path / "rec"
    assert app.main(["run", "g1/grasp_lift", "--duration", "0.5", "--record", str(record)]) == 130
    assert stderr_lines(capsys)[-1] == f"error: interrupted by SIGINT; partial results in {record}"
    summary = strict_loads((record / "summary.json").read_text())
    assert summary["status"] == "interrupted" and "simulation" in summary["error"]
    assert summary["wall_time"] > 0 and 0.1 <= summary["sim_time"] < 0.5
    assert summary["success"] is False
    for f in ("recording.html", "timeseries.csv", "head_camera.png", "summary.json"):
        assert (record / f).stat().st_size > 0, f
    assert "meshcat" in (record / "recording.html").read_text()[:200000].lower()
    rows = (record / "timeseries.csv").read_text().splitlines()
    assert len(rows) > 2 and float(rows[-1].split(",")[0]) > 0.05


def test_g1_run_interrupted_during_the_build_writes_an_interrupted_summary(monkeypatch, capsys, tmp_path):
    import diagrams.g1.run

    def interrupted_build(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(diagrams.g1.run, "build_g1_pipeline", interrupted_build)
    record = tmp_path / "rec"
    assert app.main(["run", "g1/grasp_lift", "--duration", "0.5", "--record", str(record)]) == 130
    summary = strict_loads((record / "summary.json").read_text())
    assert summary["status"] == "interrupted" and "build" in summary["error"]
    assert summary["sim_time"] == 0 and summary["wall_time"] == 0 and summary["build_time"] >= 0
    assert summary["files"] == ["summary.json"]


def test_g1_summary_with_a_nan_is_valid_json_naming_the_field(monkeypatch, tmp_path):
    import diagrams.g1.run
    from scenarios.g1.schema import load_scenario, sample_instance

    def interrupted_build(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(diagrams.g1.run, "build_g1_pipeline", interrupted_build)
    monkeypatch.setattr(diagrams.g1.run, "tracking_summary",
                        lambda cols, rows: {"right": {"max_error": float("nan"), "mean_error": np.float64("inf")}})
    with pytest.raises(KeyboardInterrupt):
        diagrams.g1.run.run_instance(sample_instance(load_scenario("g1/grasp_lift")), record_dir=tmp_path)
    summary = strict_loads((tmp_path / "summary.json").read_text())
    assert summary["tracking"]["right"] == {"max_error": None, "mean_error": None}
    assert summary["non_finite"] == ["tracking.right.max_error", "tracking.right.mean_error"]


def _wait_for(path, proc, timeout: float) -> None:
    end = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, f"{path} did not appear"
        time.sleep(0.1)


@pytest.mark.slow
def test_sigterm_during_a_g1_run_exits_130_with_a_valid_interrupted_summary(tmp_path):
    record = tmp_path / "rec"
    proc = subprocess.Popen([sys.executable, str(REPO / "app.py"), "run", "g1/grasp_lift", "--duration", "60",
                             "--record", str(record)], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        _wait_for(record / "head_camera.png", proc, timeout=240)  # written just before the simulation
        time.sleep(2.0)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == f"error: interrupted by SIGTERM; partial results in {record}"
    summary = strict_loads((record / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["error"].startswith("Terminated during the simulation")
    assert summary["wall_time"] > 0 and 0 < summary["sim_time"] < 60  # (60 s: still running when the signal comes)
    assert (record / "recording.html").stat().st_size > 0 and (record / "timeseries.csv").exists()


# ---------------------------------------------------------------- Fetch: interrupts

def _quick_scenario():
    from scenarios.fetch.schema import load_scenario, scenario_path

    sc = load_scenario(scenario_path("fetch/quick"), overrides={"agent": "expert"})
    sc.camera.width, sc.camera.height = 64, 48
    return sc


def test_fetch_run_interrupted_during_simulation_writes_an_interrupted_summary(tmp_path):
    from diagrams.fetch.run import run_episode
    from scenarios.fetch.homes import single_table_episode

    decisions = []

    def ctrl_c_at_the_second_decision(obs, action):
        decisions.append(action.seq)
        if len(decisions) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as info:
        run_episode(episode=single_table_episode(), scenario=_quick_scenario(), out_dir=tmp_path, record=True,
                    on_decision=ctrl_c_at_the_second_decision)
    assert info.value.partial_results == tmp_path
    summary = strict_loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["done_reason"] == "interrupted"
    assert summary["stage"] == "simulation" and summary["error"] == "KeyboardInterrupt"
    assert summary["wall_time"] > 0 and summary["sim_time"] > 0 and not summary["success_strict"]
    steps = [strict_loads(line) for line in (tmp_path / "steps.jsonl").read_text().splitlines()]
    assert len(steps) == 1  # the first decision; the hook interrupted the second before it was logged
    assert len(strict_loads((tmp_path / "frames" / "frames.json").read_text())) == 8
    assert (tmp_path / "recording.html").stat().st_size > 10_000


def test_fetch_run_interrupted_during_the_build_writes_an_interrupted_summary(monkeypatch, tmp_path):
    import diagrams.fetch.run
    from scenarios.fetch.homes import single_table_episode

    def interrupted_build(**k):
        raise KeyboardInterrupt

    monkeypatch.setattr(diagrams.fetch.run, "build_fetch_pipeline", interrupted_build)
    with pytest.raises(KeyboardInterrupt):
        diagrams.fetch.run.run_episode(episode=single_table_episode(), scenario=_quick_scenario(),
                                       out_dir=tmp_path, record=True)
    summary = strict_loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["stage"] == "build"
    assert summary["steps"] == 0 and summary["sim_time"] == 0 and summary["wall_time"] == 0


def test_fetch_run_through_app_exits_130_on_interrupt_naming_the_run_directory(monkeypatch, capsys, tmp_path):
    import diagrams.fetch.run

    def interrupted_build(**k):
        raise KeyboardInterrupt

    monkeypatch.setattr(diagrams.fetch.run, "build_fetch_pipeline", interrupted_build)
    record = tmp_path / "run"
    assert app.main(["run", "fetch/quick", "--record", str(record)]) == 130
    assert stderr_lines(capsys)[-1] == f"error: interrupted by SIGINT; partial results in {record}"
    assert strict_loads((record / "summary.json").read_text())["status"] == "interrupted"
