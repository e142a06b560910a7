"""`app.py diagram g1|fetch`: each robot's top-level Diagram drawn from GetGraphvizString."""
import pytest

from app import main


@pytest.mark.parametrize("robot, boxes", [
    ("g1", ["g1_station", "vlm_classifier", "rag_selector", "impedance_left", "impedance_right", "diff_ik",
            "joint_targets", "telemetry"]),
    ("fetch", ["fetch_station", "scene_frames", "agent", "dispatcher", "navigation", "arm", "command_mux",
               "monitor"]),
])
def test_diagram_draws_every_stage_of_the_robots_top_level_diagram(tmp_path, robot, boxes, capsys):
    pytest.importorskip("pydot", reason="SVG diagrams need the draw extra: pip install -e '.[draw]'")
    out = tmp_path / f"{robot}.svg"
    assert main(["diagram", robot, "--out", str(out)]) == 0
    svg = out.read_text()
    assert svg.lstrip().startswith("<?xml") and "</svg>" in svg
    for name in boxes:
        assert f"name={name}" in svg, name
    dot = tmp_path / f"{robot}.dot"
    assert main(["diagram", robot, "--out", str(dot)]) == 0
    assert dot.read_text().startswith("digraph")


def test_diagram_refuses_an_unknown_format_before_building(tmp_path, capsys):
    assert main(["diagram", "g1", "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "x.png" in err and ".svg" in err
    assert not (tmp_path / "x.png").exists()
