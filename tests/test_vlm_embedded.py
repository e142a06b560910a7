"""The committed embedded model reads rendered head-camera images it has never seen (test
seeds, vlm/g1/seeds.py) and classifies them; other sizes and aspects work; `perceive` prints
one JSON line per image in order and names a corrupt file in one line."""
import json
import statistics
import time

import numpy as np
import pytest
from PIL import Image

import app
from common.errors import UserError
from vlm.embedded import WEIGHTS
from vlm.image import crop_to_aspect, load_image, to_model_input

pytestmark = pytest.mark.skipif(not WEIGHTS.is_file(), reason="models/vlm/g1_embedded.safetensors not trained")

# One image per class (seed mod 10 = class), from the test range: never trained on.
HELD_OUT = range(3_900_000, 3_900_010)


@pytest.fixture(scope="module")
def rendered():
    from vlm.g1.dataset import record_of, sample_scene
    from vlm.g1.render import SceneRenderer

    renderer = SceneRenderer()
    out = []
    for seed in HELD_OUT:
        s = sample_scene(renderer, seed, spread=1.0, occlusion=0.0)
        out.append((renderer.render_current(s), record_of(s)))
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
            wrong.append((rec["scene"], out.key, out.confidence))
        if rec["scene"] == "none":
            assert out.confidence < 0.5
        else:
            assert len(out.trace) >= 2
    assert not wrong, wrong


def test_whole_classification_is_fast(rendered, classifier):
    rgb = rendered[0][0]
    times = []
    for _ in range(15):
        t0 = time.perf_counter()
        classifier.classify(rgb)
        times.append(1e3 * (time.perf_counter() - t0))
    # Goal 20 ms on a quiet CPU (benchmarks/perception.py measures it); shared CI cores get slack.
    assert statistics.median(times) < 60.0


def test_other_sizes_and_aspects_are_cropped_to_4_3_and_resized(rendered, classifier):
    rgb, rec = rendered[4]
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
