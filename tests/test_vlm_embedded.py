"""The committed embedded model reads rendered head-camera images it has never seen (test
seeds, vlm/g1/seeds.py) and classifies them by the objects in view, not their context
(counterfactual probes); blank images are no task; other sizes and aspects
work; `perceive` prints one JSON line per image in order and names a corrupt file in one
line. Speed is measured by benchmarks/perception.py, not here."""
import json

import numpy as np
import pytest
from PIL import Image

import app
from common.errors import UserError
from vlm.embedded import WEIGHTS
from vlm.image import crop_to_aspect, load_image, to_model_input

pytestmark = pytest.mark.skipif(not WEIGHTS.is_file(), reason="models/vlm/g1_embedded.safetensors not trained")

# Test-range seeds (vlm/g1/seeds.py): never trained on.
HELD_OUT = 3_950_000


@pytest.fixture(scope="module")
def renderer():
    from vlm.g1.render import SceneRenderer

    return SceneRenderer()


@pytest.fixture(scope="module")
def rendered(renderer):
    """Each shipped scene as the station draws it (held-out seeds), and an empty table."""
    from scenarios.g1.schema import Scenario, sample_instance
    from vlm.g1.compose import SCENE_KEYS, Composer
    from vlm.g1.dataset import record_of
    from vlm.g1.render import SceneSample

    composer = Composer(renderer)
    out = []
    for i, key in enumerate(SCENE_KEYS):
        inst = sample_instance(renderer.scenarios[f"g1/{key}"], HELD_OUT + i)
        s = composer.ground_truth(SceneSample(scene=f"g1/{key}", seed=HELD_OUT + i, instance=inst, light=i % 5))
        out.append((renderer.render_current(s), record_of(s, renderer)))
    empty = Scenario(description="empty table", objects=[], seed=0)
    s = composer.ground_truth(SceneSample(scene="none", seed=HELD_OUT + 9, instance=sample_instance(empty, 1),
                                          light=0, items=()))
    out.append((renderer.render_current(s), record_of(s, renderer)))
    return out


@pytest.fixture(scope="module")
def classifier():
    from vlm.classify import make_classifier

    return make_classifier("embedded")


def test_classifies_held_out_renders_of_every_scene_and_an_empty_table(rendered, classifier):
    wrong = []
    for rgb, rec in rendered:
        out = classifier.classify(rgb)
        if out.label != rec["label"]:
            wrong.append((rec["family"], out.key, out.confidence))
        if rec["leaf"] == "unknown":
            assert out.label == ""
        else:
            assert len(out.trace) >= 2
    assert not wrong, wrong


def edited(renderer, scene, seed, *, drop=(), move=None):
    """The scene as the station draws it, with objects removed and one object moved
    (kind, dy in the table's y)."""
    import dataclasses

    from pydrake.math import RigidTransform

    from scenarios.g1.schema import sample_instance
    from vlm.g1.render import SceneSample

    inst = sample_instance(renderer.scenarios[scene], seed)
    items = []
    for it in renderer.instance_items(inst):
        if it.kind in drop:
            continue
        if move and it.kind == move[0]:
            p = it.X_WO.translation() + [0.0, move[1], 0.0]
            it = dataclasses.replace(it, X_WO=RigidTransform(it.X_WO.rotation(), p))
        items.append(it)
    return renderer.render(SceneSample(scene=scene, seed=seed, instance=inst, light=0, items=tuple(items)))


# Counterfactual probes: the context without the task object must not give the task;
# the task object without (or with other) context keeps it.
COUNTERFACTUALS = [
    ("g1/pick_tomato", {"drop": ("tomato",)}, "not", "pick_tomato"),
    ("g1/pick_tomato", {"drop": ("basket",)}, "is", "pick_tomato"),
    ("g1/apply_pressure", {"drop": ("massage_ball",)}, "not", "apply_pressure"),
    ("g1/apply_pressure", {"drop": ("exercise_mat",)}, "is", "apply_pressure"),
    ("g1/lift_paper_cup", {"drop": ("paper_cup",)}, "not", "lift_paper_cup"),
    ("g1/lift_paper_cup", {"move": ("paper_cup", -0.26)}, "is", "lift_paper_cup"),
    ("g1/dual_placement", {"drop": ("egg", "sauce_bottle")}, "not", "dual_placement"),
    ("g1/wipe_table", {"drop": ("sponge",)}, "not", "wipe_table"),
]


@pytest.mark.parametrize("scene,edit,relation,task", COUNTERFACTUALS,
                         ids=[f"{s.split('/')[1]}-{r}-{list(e.values())[0]}" for s, e, r, _ in COUNTERFACTUALS])
def test_a_scene_without_its_task_object_does_not_get_that_task(renderer, classifier, scene, edit, relation, task):
    out = classifier.classify(edited(renderer, scene, HELD_OUT + 20, **edit))
    if relation == "not":
        assert out.key != task, (out.key, out.confidence)
    else:
        assert out.key == task, (out.key, out.confidence)


def test_a_uniform_green_image_is_no_task(classifier):
    out = classifier.classify(np.full((480, 640, 3), (40, 160, 60), np.uint8))
    assert out.label == "" and out.confidence == 0.0


def test_other_sizes_and_aspects_are_cropped_to_4_3_and_resized(rendered, classifier):
    rgb, rec = rendered[4]  # grasp_lift
    wide = np.pad(rgb, ((0, 0), (160, 160), (0, 0)), mode="edge")   # 960 x 480: 2:1
    assert crop_to_aspect(wide, 4 / 3).shape[:2] == (480, 640)
    assert to_model_input(wide).shape == (120, 160, 3)
    big = np.asarray(Image.fromarray(rgb).resize((1280, 960), Image.BILINEAR))
    assert classifier.classify(big).label == rec["label"]
    assert classifier.classify(wide).label == rec["label"]
    with pytest.raises(UserError, match="8"):
        classifier.classify(np.zeros((4, 4, 3), np.uint8))


def test_perceive_prints_one_json_line_per_image_in_order(rendered, tmp_path, capsys):
    files = []
    for i, (rgb, rec) in enumerate(rendered[:3]):
        path = tmp_path / (f"{i}.png" if i != 1 else "1.jpg")
        Image.fromarray(rgb).save(path, quality=92)
        files.append((path, rec))
    assert app.main(["perceive", *[str(p) for p, _ in files]]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 3
    for line, (path, rec) in zip(lines, files):
        r = json.loads(line)
        assert set(r) >= {"image", "label", "trace", "confidence", "impedance", "gripper", "latency_ms"}
        assert r["image"] == str(path)
        assert r["label"] == rec["label"]
        assert r["impedance"]["id"] == rec["impedance_id"] and r["gripper"]["id"] == rec["gripper_id"]


def test_perceive_names_a_corrupt_image_in_one_line(tmp_path, capsys):
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 40)
    assert app.main(["perceive", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "broken.png" in err
    with pytest.raises(UserError, match="no such image"):
        load_image(tmp_path / "missing.jpg")
