"""The fast renderer: same pixels as the station's head camera for the same instance and
light; seeded samples repeat; occluders hide part of their object; datasets carry the
ground-truth answer to every tree question, from what is visible."""
import json

import numpy as np
import pytest

from vlm.tree import load_tree


@pytest.mark.slow
def test_fast_render_matches_the_station_head_camera(tmp_path):
    from PIL import Image

    from diagrams.g1.run import render_instance
    from scenarios.g1.schema import load_scenario, sample_instance
    from vlm.g1.render import SceneRenderer, SceneSample

    renderer = SceneRenderer()
    for name in ("g1/dual_placement", "g1/tool_interaction", "g1/lift_plush_toy"):
        render_instance(name, 11, tmp_path / "s.png")
        station = np.asarray(Image.open(tmp_path / "s.png").convert("RGB")).astype(int)
        instance = sample_instance(load_scenario(name), 11)
        fast = renderer.render(SceneSample(scene=name, seed=11, instance=instance, light=0), exact_light=True)
        assert np.abs(station - fast.astype(int)).mean() < 1.0, name


@pytest.mark.slow
def test_samples_repeat_and_occluders_hide_part_of_their_object():
    from vlm.g1.compose import RECIPES, Composer
    from vlm.g1.dataset import record_of
    from vlm.g1.render import SceneRenderer

    renderer = SceneRenderer()
    composer = Composer(renderer)
    a = renderer.render_current(composer.sample(1_000_017, RECIPES["occluded"]))
    rec = record_of(composer.sample(1_000_017, RECIPES["occluded"]), renderer)
    b = renderer.render_current(composer.sample(1_000_017, RECIPES["occluded"]))
    assert np.array_equal(a, b)
    assert rec["occluder"] and 0.2 <= rec["visible_fraction"] <= 0.9


@pytest.mark.slow
def test_dataset_command_writes_images_and_every_answer(tmp_path):
    import app

    assert app.main(["dataset", "--n", "3", "--seed", "1000000", "--out", str(tmp_path)]) == 0
    rows = [json.loads(line) for line in (tmp_path / "labels.jsonl").read_text().splitlines()]
    tree = load_tree()
    assert len(rows) == 3
    for r in rows:
        assert (tmp_path / r["file"]).is_file()
        assert list(r["answers"]) == list(tree.nodes)
        assert list(r["answers"].values()) == tree.answers_for(r["visible"])
        assert r["leaf"] == tree.leaf_for(r["visible"])
