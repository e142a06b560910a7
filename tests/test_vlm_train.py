"""Training the embedded G1 model (vlm/train.py, `app.py train`) on a tiny synthetic dataset:
`--init WEIGHTS` starts from those weights (checked like the loader checks them), records
them in the metadata and the card, defaults to the lower fine-tuning learning rate, and
refuses a bad file or an --out that would overwrite it."""
from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

import app
from vlm.image import MODEL_SIZE
from vlm.tree import load_tree

W, H = MODEL_SIZE


def _dataset(path, first_seed: int, n: int):
    """n random 160 x 120 images in the labels.jsonl format, every second one with a tomato."""
    tree = load_tree()
    rng = np.random.default_rng(first_seed)
    (path / "images").mkdir(parents=True)
    with open(path / "labels.jsonl", "w") as f:
        for i in range(n):
            seed = first_seed + i
            visible = ["tomato"] if i % 2 else []
            name = f"images/{seed:07d}.png"
            Image.fromarray(rng.integers(0, 256, (H, W, 3), dtype=np.uint8)).save(path / name)
            f.write(json.dumps({"file": name, "seed": seed, "kind": "task" if visible else "empty",
                                "leaf": tree.leaf_for(set(visible)), "occluder": "", "visible_fraction": 1.0,
                                "answers": dict(zip(tree.nodes, tree.answers_for(visible)))}) + "\n")
    return path


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("g1train")
    return _dataset(root / "train", 1_000_000, 12), _dataset(root / "val", 2_000_000, 6), root


def _train(data, name: str, *extra: str):
    train, val, root = data
    out, card = root / f"{name}.safetensors", root / f"{name}.md"
    assert app.main(["train", "--data", str(train), "--val", str(val), "--epochs", "1", "--batch", "6",
                     "--threads", "1", "--out", str(out), "--card", str(card), *extra]) == 0
    return out, card


def _load(path):
    from safetensors import safe_open

    with safe_open(str(path), framework="np") as f:
        return {k: f.get_tensor(k) for k in f.keys()}, json.loads(f.metadata()["meta"])  # noqa: SIM118


@pytest.fixture(scope="module")
def base(data):
    # Trained hard enough to be far from its random start: a run that ignored --init would show it.
    return _train(data, "base", "--epochs", "3", "--lr", "0.01")


def test_init_starts_from_the_given_weights(data, base):
    tuned, card = _train(data, "tuned", "--init", str(base[0]), "--lr", "1e-9")
    fresh, _ = _train(data, "fresh", "--lr", "1e-9")  # the same seed, from random weights
    w0, _ = _load(base[0])
    w1, meta = _load(tuned)
    w2, _ = _load(fresh)
    weights = [k for k in w0 if k.endswith(".weight")]
    assert max(float(np.abs(w1[k] - w0[k]).max()) for k in weights) < 1e-6
    assert max(float(np.abs(w2[k] - w0[k]).max()) for k in weights) > 1e-3
    assert meta["init"]["file"] == str(base[0]) and meta["init"]["n_train"] == 12
    assert meta["init"]["val"]["all"]["n"] == 6 and meta["lr"] == 1e-9
    text = card.read_text()
    assert "**Fine-tuning**" in text and f"--init {base[0]}" in text


def test_init_defaults_to_the_lower_fine_tuning_rate(data, base):
    from vlm.train import FINE_TUNE_LR, LR

    assert FINE_TUNE_LR < LR
    _, meta = _load(_train(data, "default_lr", "--init", str(base[0]))[0])
    assert meta["lr"] == FINE_TUNE_LR
    assert "init" not in _load(base[0])[1]
    assert _load(_train(data, "default", "--epochs", "1")[0])[1]["lr"] == LR


def test_init_refuses_a_bad_file_and_its_own_output(data, base, tmp_path, capsys):
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a safetensors file")
    train, val, _ = data
    args = ["train", "--data", str(train), "--val", str(val), "--epochs", "1", "--threads", "1",
            "--card", str(tmp_path / "card.md")]
    for init, out, message in ((bad, tmp_path / "x.safetensors", "not a valid embedded VLM weights file"),
                               (tmp_path / "none.safetensors", tmp_path / "x.safetensors", "weights missing"),
                               (base[0], base[0], "is the --init file")):
        capsys.readouterr()
        assert app.main([*args, "--init", str(init), "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.safetensors").exists()
