"""`app.py calibrate` (diagrams/g1/calibrate.py): the sweep runs on eval's runner, ranks its
settings, and writes the winner (or, for a paper entry, its scores) into the database."""
import json

import pytest

from diagrams.g1.calibrate import gains_flags, scaled, write_database
from rag.schema import IMPEDANCE_PATH, format_database, load_impedance


def result_for(entry_id: str, results: list[dict]) -> dict:
    return {"scenario": f"g1/{entry_id}", "impedance_id": entry_id, "arms": ["right"],
            "grid": {"k_scales": [0.5, 1.0], "d_scales": [1.0], "around": {}}, "seeds": [0, 1, 2, 3, 4],
            "ranking": "test", "results": results, "winner": results[0]["gains"]}


def setting(k, d, success, force, K=2.0):
    return {"k_scale": k, "d_scale": d, "gains": {"right": {"K": [K] * 3, "D": [1.0] * 3}},
            "success_rate": success, "max_contact_force": force, "mean_abs_z_err": 0.01, "failures": []}


PAPER = {"follow_surface": {"right": (3.0, 2.0)}, "apply_pressure": {"right": (5.0, 3.0)},
         "dual_placement": {"right": (2.0, 1.0), "left": (6.0, 1.5)}, "tool_interaction": {"right": (2.0, 1.5)},
         "grasp_lift": {"right": (4.0, 1.5)}}


@pytest.fixture
def database(tmp_path):
    """The shipped entries as they were before any sweep: the paper's rows, the rest assumed."""
    path = tmp_path / "impedance.json"
    data = json.loads(IMPEDANCE_PATH.read_text())
    for e in data["entries"]:
        if e["id"] in PAPER:
            e["arms"] = {a: {"K": [k] * 3, "D": [d] * 3} for a, (k, d) in PAPER[e["id"]].items()}
            e["provenance"] = {"source": "paper table", "reference": "HumanoidVLM table"}
        else:
            e["provenance"] = {"source": "assumed, pending simulated calibration"}
    path.write_text(format_database(data))
    return path


def test_the_database_layout_survives_a_rewrite():
    text = IMPEDANCE_PATH.read_text()
    assert format_database(json.loads(text)) == text


def test_scaled_gains_become_gains_flags_that_run_parses():
    from diagrams.g1.spec import parse_pins
    from diagrams.g1.pipeline import default_control_parameters
    from models.g1.config import load_station_config
    gains = scaled({"right": {"K": [4.0, 4.0, 4.0], "D": [1.5, 1.5, 1.5]}}, ["right"], 0.5, 2.0)
    assert gains == {"right": {"K": [2.0, 2.0, 2.0], "D": [3.0, 3.0, 3.0]}}
    pinned = parse_pins(gains_flags(gains), None, default_control_parameters(load_station_config()))
    assert pinned.right.K == (2.0, 2.0, 2.0) and pinned.right.D == (3.0, 3.0, 3.0)


def test_an_assumed_entry_takes_the_winner_with_simulated_sweep_provenance(database):
    res = result_for("wipe_table", [setting(0.5, 1.0, 1.0, 3.0, K=1.75), setting(1.0, 1.0, 0.8, 5.0, K=3.5)])
    write_database(res, database, command=["app.py", "calibrate"])
    entry = next(e for e in load_impedance(database).entries if e.id == "wipe_table")
    assert entry.arms["right"].K == (1.75, 1.75, 1.75)
    assert entry.provenance["source"] == "simulated sweep"
    sweep = entry.provenance["simulated_sweep"]
    assert sweep["seeds"] == [0, 1, 2, 3, 4] and len(sweep["scores"]) == 2
    assert "assumed" in entry.provenance["before"]["provenance"]["source"]


def test_a_paper_entry_keeps_its_values_when_they_succeed_as_often_as_the_winner(database):
    res = result_for("grasp_lift", [setting(0.5, 1.0, 1.0, 1.0, K=2.0), setting(1.0, 1.0, 1.0, 2.0, K=4.0)])
    write_database(res, database)
    entry = next(e for e in load_impedance(database).entries if e.id == "grasp_lift")
    assert entry.arms["right"].K == (4.0, 4.0, 4.0)
    assert entry.provenance["source"] == "paper table"
    assert entry.provenance["simulated_sweep"]["decision"].startswith("kept the paper's values")


def test_a_paper_entry_that_fails_in_simulation_is_replaced_and_says_so(database):
    res = result_for("follow_surface", [setting(0.5, 2.0, 1.0, 9.0, K=1.5), setting(1.0, 1.0, 0.2, 15.3, K=3.0)])
    write_database(res, database)
    entry = next(e for e in load_impedance(database).entries if e.id == "follow_surface")
    assert entry.arms["right"].K == (1.5, 1.5, 1.5)
    assert entry.provenance["source"] == "simulated sweep"
    assert entry.provenance["paper_values"]["right"]["K"] == [3.0, 3.0, 3.0]


def test_calibrate_sweeps_through_eval_and_ranks_the_settings(tmp_path):
    import app
    out, report = tmp_path / "cal.json", tmp_path / "runs.json"
    code = app.main(["calibrate", "g1/grasp_lift", "--k-scales", "1,2", "--d-scales", "1", "--seeds", "1",
                     "--duration", "0.3", "--out", str(out), "--report", str(report)])
    assert code == 0
    result = json.loads(out.read_text())
    assert result["grid"]["k_scales"] == [1.0, 2.0] and result["seeds"] == [1] and len(result["results"]) == 2
    assert sorted(r["gains"]["right"]["K"][2] for r in result["results"]) == [4.0, 8.0]
    runs = json.loads(report.read_text())["runs"]
    assert [r["spec"]["gains"] for r in runs] == [["right:4/4/4,1.5/1.5/1.5"], ["right:8/8/8,1.5/1.5/1.5"]]


def test_writing_the_database_needs_five_seeds(capsys):
    import app
    assert app.main(["calibrate", "g1/grasp_lift", "--seeds", "0:2", "--write-database"]) == 2
    assert ">= 5 seeds" in capsys.readouterr().err


def test_calibrate_rejects_bad_scales():
    import app
    assert app.main(["calibrate", "g1/grasp_lift", "--k-scales", "0,-1"]) == 2


def test_a_setting_a_tenth_of_a_newton_gentler_does_not_move_the_entry():
    from diagrams.g1.calibrate import rank
    own, softer = setting(1.0, 1.0, 1.0, 4.4), setting(0.5, 1.0, 1.0, 4.3)
    assert rank([softer, own])[0] is own


def test_a_clearly_gentler_or_more_reliable_setting_wins():
    from diagrams.g1.calibrate import rank
    own, gentle, failing = setting(1.0, 1.0, 1.0, 12.6), setting(0.5, 2.0, 1.0, 7.0), setting(2.0, 1.0, 0.2, 3.0)
    assert rank([own, failing, gentle])[0] is gentle
    assert rank([failing, setting(1.0, 1.0, 0.2, 16.0)])[0]["success_rate"] == 0.2
