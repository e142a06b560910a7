"""Randomized G1 head-camera images with the ground-truth answer to every tree question.

One image per seed, drawn by vlm.g1.compose (Composer.sample with a named Recipe; the
seed fixes the scene family, the randomized instance, variants, placements, clutter, the
occluder and the light). The ground truth comes from what is visible in the renderer's
label image, not from the scene's name (vlm/g1/compose.py).

`app.py dataset --n N --seed S --out DIR [--recipe NAME]` writes DIR/images/NNNNNNN.png
(the model input, 160 x 120, made from the 640 x 480 render by vlm.image.to_model_input;
`--full` also keeps the 640 x 480 render in DIR/full/), DIR/labels.jsonl (one record per
image: family, leaf, label, impedance and gripper ids of the leaf, seed, split, light,
items with kind / variant / pixels, visible kinds, distractors, occluder, visible
fraction, answers by tree node) and DIR/manifest.json.
"""
from __future__ import annotations

import logging
import time
from pathlib import Path

from PIL import Image

from common.jsonio import dumps, write_json
from vlm.g1.compose import RECIPES, SCENES, Composer
from vlm.g1.render import SceneRenderer, SceneSample, mesh_props
from vlm.g1.seeds import split_of
from vlm.image import to_model_input
from vlm.tree import load_tree

log = logging.getLogger(__name__)


def make_renderer(*, unseen: bool = False, image_scale: float = 1.0) -> SceneRenderer:
    """The renderer with the textured training distractors (and the benchmark's unseen ones)."""
    from models.assets import train_distractors, unseen_distractors

    sets = {"train_meshes": mesh_props(train_distractors())}
    if unseen:
        sets["unseen_meshes"] = mesh_props(unseen_distractors())
    return SceneRenderer(prop_sets=sets, image_scale=image_scale)


def record_of(sample: SceneSample, renderer: SceneRenderer, tree=None) -> dict:
    """The ground truth of a composed sample (labels.jsonl row without the file name)."""
    tree = tree or load_tree()
    leaf = sample.extra["leaf"]
    gt = renderer.scenarios[f"g1/{leaf}"].ground_truth if leaf in tree.labels else None
    visible = sample.extra["visible"]
    return {
        "family": sample.scene, "kind": sample.extra.get("family", "task"), "leaf": leaf,
        "label": tree.labels.get(leaf, ""),
        "impedance_id": gt.impedance_id if gt else None, "gripper_id": gt.gripper_id if gt else None,
        "seed": sample.seed, "split": split_of(sample.seed), "light": sample.light,
        "items": [{"kind": it.kind, "variant": it.variant, "held": it.held,
                   "pixels": sample.extra["pixels"].get(f"{it.visible_kind}#{it.copy}", 0)}
                  for it in (sample.items or ())],
        "visible": visible,
        "distractors": [p.prop for p in sample.distractors],
        "occluder": sample.occluder.prop if sample.occluder else "",
        "occluded_object": sample.occluded_object,
        "visible_fraction": round(float(sample.extra.get("visible_fraction", 1.0)), 4),
        "answers": dict(zip(tree.nodes, tree.answers_for(visible))),
        **({"part": sample.extra["part"]} if sample.extra.get("part") else {}),  # a mixture's part
    }


def generate(*, n: int, seed: int, out: Path, recipe: str = "in_distribution", full: bool = False,
             progress: bool = True, image_scale: float = 1.0) -> dict:
    from tqdm import tqdm

    out = Path(out)
    (out / "images").mkdir(parents=True, exist_ok=True)
    if full:
        (out / "full").mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    renderer = make_renderer(image_scale=image_scale)
    composer = Composer(renderer)
    t_build = time.perf_counter() - t0
    tree = composer.tree
    rec = RECIPES[recipe]
    t1 = time.perf_counter()
    with open(out / "labels.jsonl", "w") as f:
        for i in tqdm(range(n), desc="rendering", disable=not progress, unit="img"):
            s = seed + i
            sample = composer.sample(s, rec)
            rgb = renderer.render_current(sample)
            name = f"{s:07d}.png"
            Image.fromarray(to_model_input(rgb)).save(out / "images" / name)
            if full:
                Image.fromarray(rgb).save(out / "full" / name)
            f.write(dumps({"file": f"images/{name}", **record_of(sample, renderer, tree)}) + "\n")
            f.flush()
    t_render = time.perf_counter() - t1
    manifest = {"n": n, "first_seed": seed, "last_seed": seed + n - 1, "split": split_of(seed),
                "recipe": recipe, "image_scale": image_scale,
                "image_size": [renderer.info.width(), renderer.info.height()], "scenes": SCENES,
                "questions": tree.questions,
                "nodes": list(tree.nodes), "renderer_build_s": round(t_build, 2),
                "render_s_per_image": round(t_render / max(n, 1), 4)}
    write_json(out / "manifest.json", manifest)
    return manifest
