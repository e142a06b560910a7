"""`app.py retrieve "TEXT"`: exactly one JSON object on stdout, and one-line
errors with exit code 2 for bad queries and bad databases."""
from __future__ import annotations

import json

import pytest

import app
from common.envelope import GRIPPER_OPEN
from rag.schema import IMPEDANCE_PATH, load_gripper

KEYS = {"impedance", "gripper", "abstained", "margin", "latency_ms"}


@pytest.fixture
def run(monkeypatch, capsys):
    # Only this command group: the test must not depend on the other groups importing.
    monkeypatch.setattr(app, "COMMAND_MODULES", ["cli.retrieve"])

    def _run(*argv):
        code = app.main(["retrieve", *argv])
        out, err = capsys.readouterr()
        return code, out, err

    return _run


def test_retrieve_prints_exactly_one_json_object_with_the_specified_keys(run):
    code, out, _ = run("apply pressure with the massage ball")
    assert code == 0
    assert out.count("\n") == 1
    obj = json.loads(out)
    assert set(obj) == KEYS
    assert set(obj["impedance"]) == {"id", "label", "score", "K", "D"}
    assert set(obj["gripper"]) == {"id", "label", "score", "angle"}
    assert obj["impedance"]["id"] == "apply_pressure" and obj["gripper"]["id"] == "massage_ball"
    assert obj["impedance"]["K"]["right"] == [5.0, 5.0, 5.0] and obj["impedance"]["D"]["right"] == [3.0, 3.0, 3.0]
    assert obj["gripper"]["angle"]["right"] == load_gripper().get("massage_ball").angle["right"]
    assert obj["gripper"]["angle"]["left"] == GRIPPER_OPEN  # inactive arm
    assert obj["abstained"] is False and obj["margin"] > 0.0 and obj["latency_ms"] > 0.0


def test_out_of_scope_text_prints_the_abstained_fallback(run, caplog):
    code, out, _ = run("play the piano")
    obj = json.loads(out)
    assert code == 0 and obj["abstained"] is True
    assert obj["impedance"]["id"] is None and obj["gripper"]["id"] is None
    assert obj["gripper"]["angle"] == {"left": GRIPPER_OPEN, "right": GRIPPER_OPEN}
    assert any("abstained" in r.getMessage() for r in caplog.records)  # logged (stderr under app.py)


def test_one_stage_mode_and_approximate_index_are_selectable(run):
    code, out, _ = run("wipe the table with a sponge", "--mode", "one-stage", "--index", "hnsw")
    obj = json.loads(out)
    assert code == 0 and obj["impedance"]["id"] == "wipe_table" and obj["gripper"]["id"] == "sponge"


@pytest.mark.parametrize("text, message", [("", "empty query"), ("x" * 10_240, "at most")])
def test_bad_query_is_one_line_on_stderr_with_exit_code_2(run, text, message):
    code, out, err = run(text)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("error: ") and message in err


def test_malformed_database_error_names_file_and_line(run, tmp_path):
    bad = tmp_path / "impedance.json"
    bad.write_text(IMPEDANCE_PATH.read_text().replace('"schema": "impedance/1",', '"schema": "impedance/1"', 1))
    code, out, err = run("wipe the table with a sponge", "--impedance-db", str(bad))
    assert code == 2 and out == ""
    assert err.startswith(f"error: {bad}:3:") and err.count("\n") == 1
