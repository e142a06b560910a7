"""Randomized G1 head-camera images with the ground-truth answer to every tree question.

One image per seed. The seed chooses everything, in this order:

  scene      SCENES[seed % 10]: the nine scenes and "none" (robot and table, no task;
             only distractors), so any 10 consecutive seeds hold each class once;
  instance   scenarios.g1.schema.sample_instance(scenario, seed) with the scenario's
             Randomization ranges scaled by `spread` (camera pose, object placement,
             arm pose; the station's own draw when spread = 1);
  extras     numpy.random.default_rng([seed, 7]): light preset, 0-3 distractors
             (vlm.g1.render.DISTRACTORS) on free table space, and with probability
             `occlusion` an occluder (vlm.g1.render.OCCLUDERS) stood between the camera and
             one task object so that 25-85 % of that object's pixels stay visible
             (measured with label images).

`app.py dataset --n N --seed S --out DIR` writes DIR/images/NNNNNN.png (the model input,
160 x 120, made from the 640 x 480 render by vlm.image.to_model_input; `--full` also
keeps the 640 x 480 render in DIR/full/), DIR/labels.jsonl (one record per image:
scene, label, impedance and gripper ids, seed, split, light, distractors, occluder,
visible fraction, answers by tree node) and DIR/manifest.json.
"""
from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path

import numpy as np
from PIL import Image
from pydrake.math import RigidTransform, RollPitchYaw

from common.jsonio import dumps, write_json
from scenarios.g1.schema import Randomization, Scenario, sample_instance
from vlm.g1.render import (
    DISTRACTORS,
    LIGHT_PRESETS,
    OCCLUDERS,
    Placement,
    SceneRenderer,
    SceneSample,
)
from vlm.g1.seeds import split_of
from vlm.image import to_model_input
from vlm.tree import NONE_SCENE, load_tree

log = logging.getLogger(__name__)

SCENES = [f"g1/{k}" for k in load_tree().labels] + [NONE_SCENE]
# Objects an occluder may be aimed at, per scene (the task's primary objects).
PRIMARY = {
    "g1/follow_surface": ["wavy_board"],
    "g1/apply_pressure": ["massage_ball"],
    "g1/dual_placement": ["egg", "sauce_bottle"],
    "g1/tool_interaction": ["fork", "cheese_block"],
    "g1/grasp_lift": ["wooden_block"],
    "g1/wipe_table": ["sponge", "spill"],
    "g1/lift_paper_cup": ["paper_cup"],
    "g1/pick_tomato": ["tomato"],
    "g1/lift_plush_toy": ["plush_toy"],
}
VISIBLE_RANGE = (0.25, 0.85)
# Distractors stand in this region of the table frame [m] (what the head camera sees).
DISTRACTOR_X = (-0.30, 0.08)
DISTRACTOR_Y = (-0.30, 0.30)
MIN_CLEARANCE = 0.10  # m, distractor centre to any task object / other distractor (xy)


def scene_of(seed: int) -> str:
    return SCENES[seed % len(SCENES)]


def key_of(scene: str) -> str:
    return scene.split("/", 1)[-1]


def scaled(r: Randomization, spread: float) -> Randomization:
    return dataclasses.replace(
        r, camera_xyz=r.camera_xyz * spread, camera_rpy=r.camera_rpy * spread,
        object_xy=r.object_xy * spread, object_yaw=r.object_yaw * spread, arm_joints=r.arm_joints * spread)


def _none_scenario(renderer: SceneRenderer, rng) -> Scenario:
    # An empty table; sometimes with a raised right arm (the tool scenes' posture, empty
    # hand), so that a raised arm alone never means "holding a tool".
    posture = {}
    if rng.uniform() < 0.3:
        posture = {k: v for k, v in renderer.scenarios["g1/tool_interaction"].initial_posture.items()
                   if "finger" not in k}
    return Scenario(description="no known task", objects=[], initial_posture=posture, seed=0)


def sample_scene(renderer: SceneRenderer, seed: int, *, spread: float = 1.5, occlusion: float = 0.3,
                 distractors: bool = True, scene: str | None = None) -> SceneSample:
    """Draws the sample for `seed` (see the module docstring) and leaves the renderer
    posed for it. `scene` overrides the seed's scene (for tests)."""
    scene = scene or scene_of(seed)
    rng = np.random.default_rng([seed, 7])
    if scene == NONE_SCENE:
        scenario = _none_scenario(renderer, rng)
    else:
        scenario = renderer.scenarios[scene]
    scenario = dataclasses.replace(scenario, randomization=scaled(scenario.randomization, spread))
    instance = sample_instance(scenario, seed)
    light = int(rng.integers(len(LIGHT_PRESETS)))
    base = SceneSample(scene=scene, seed=seed, instance=instance, light=light)
    poses = renderer.pose(base)

    placed = []
    n_distractors = int(rng.choice([0, 1, 2, 3], p=[0.3, 0.3, 0.25, 0.15])) if distractors else 0
    if scene == NONE_SCENE and distractors:
        n_distractors = int(rng.choice([0, 1, 2, 3, 4], p=[0.2, 0.2, 0.25, 0.2, 0.15]))
    taken = [np.asarray(X.translation()[:2]) for X in poses.values()]
    X_WT = renderer.X_WT
    for name in rng.permutation([p.name for p in DISTRACTORS])[:n_distractors]:
        prop = renderer.props[name][0]
        for _ in range(20):
            xy_T = np.array([rng.uniform(*DISTRACTOR_X), rng.uniform(*DISTRACTOR_Y)])
            p_W = X_WT.multiply(np.array([xy_T[0], xy_T[1], prop.rest_z]))
            if all(np.linalg.norm(p_W[:2] - t) >= MIN_CLEARANCE for t in taken):
                break
        else:
            continue
        taken.append(p_W[:2])
        placed.append(Placement(prop=name, X_WP=RigidTransform(RollPitchYaw(0, 0, rng.uniform(-np.pi, np.pi)), p_W)))
    sample = dataclasses.replace(base, distractors=tuple(placed))

    visible = 1.0
    if rng.uniform() < occlusion:
        targets = PRIMARY.get(scene) or []
        if targets:
            target = str(rng.choice(targets))
            occ_sample, visible = _place_occluder(renderer, sample, poses, target, rng)
            if occ_sample is not None:
                sample = occ_sample
    renderer.pose(sample)
    sample.extra["visible_fraction"] = float(visible)
    return sample


def _place_occluder(renderer: SceneRenderer, sample: SceneSample, poses: dict, target: str, rng):
    renderer.pose(sample)
    body = renderer.bodies[(sample.scene, target)]
    label = renderer.body_label(body)
    full = int(np.count_nonzero(renderer.render_labels(sample) == label))
    if full < 30:
        return None, 1.0
    prop_name = str(rng.choice([p.name for p in OCCLUDERS]))
    prop = renderer.props[prop_name][0]
    p_C = renderer.X_WC(sample.instance).translation()
    p_O = poses[target].translation()
    ray = p_O - p_C
    side = np.array([-ray[1], ray[0], 0.0])
    side /= np.linalg.norm(side)
    best = None
    for _ in range(8):
        t = rng.uniform(0.45, 0.75)
        p = p_C + t * ray + side * rng.uniform(-0.06, 0.06)
        top = p[2] + rng.uniform(-0.01, 0.03)
        height = prop.size[-1]
        X = RigidTransform(RollPitchYaw(0, 0, np.arctan2(ray[1], ray[0]) + rng.uniform(-0.4, 0.4)),
                           [p[0], p[1], top - height / 2])
        s = dataclasses.replace(sample, occluder=Placement(prop=prop_name, X_WP=X), occluded_object=target)
        renderer.pose(s)
        seen = int(np.count_nonzero(renderer.render_labels(s) == label)) / full
        if VISIBLE_RANGE[0] <= seen <= VISIBLE_RANGE[1]:
            return s, seen
        if best is None or abs(seen - 0.55) < abs(best[1] - 0.55):
            best = (s, seen)
    return best if best[1] < 1.0 else (None, 1.0)


def record_of(sample: SceneSample, tree=None) -> dict:
    """The ground truth of a sample (labels.jsonl row without the file name)."""
    tree = tree or load_tree()
    key = key_of(sample.scene)
    gt = sample.instance.scenario.ground_truth
    answers = dict(zip(tree.nodes, tree.answers_for(key)))
    return {
        "scene": sample.scene, "label": tree.labels.get(key, ""),
        "impedance_id": gt.impedance_id, "gripper_id": gt.gripper_id,
        "seed": sample.seed, "split": split_of(sample.seed), "light": sample.light,
        "distractors": [p.prop for p in sample.distractors],
        "occluder": sample.occluder.prop if sample.occluder else "",
        "occluded_object": sample.occluded_object,
        "visible_fraction": round(float(sample.extra.get("visible_fraction", 1.0)), 4),
        "answers": answers,
    }


def generate(*, n: int, seed: int, out: Path, spread: float = 1.5, occlusion: float = 0.3,
             full: bool = False, progress: bool = True) -> dict:
    from tqdm import tqdm

    out = Path(out)
    (out / "images").mkdir(parents=True, exist_ok=True)
    if full:
        (out / "full").mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    renderer = SceneRenderer()
    t_build = time.perf_counter() - t0
    tree = load_tree()
    t1 = time.perf_counter()
    with open(out / "labels.jsonl", "w") as f:
        for i in tqdm(range(n), desc="rendering", disable=not progress, unit="img"):
            s = seed + i
            sample = sample_scene(renderer, s, spread=spread, occlusion=occlusion)
            rgb = renderer.render_current(sample)
            name = f"{s:07d}.png"
            Image.fromarray(to_model_input(rgb)).save(out / "images" / name)
            if full:
                Image.fromarray(rgb).save(out / "full" / name)
            f.write(dumps({"file": f"images/{name}", **record_of(sample, tree)}) + "\n")
    t_render = time.perf_counter() - t1
    manifest = {"n": n, "first_seed": seed, "last_seed": seed + n - 1, "split": split_of(seed),
                "spread": spread, "occlusion": occlusion, "scenes": SCENES, "questions": tree.questions,
                "nodes": list(tree.nodes), "renderer_build_s": round(t_build, 2),
                "render_s_per_image": round(t_render / max(n, 1), 4)}
    write_json(out / "manifest.json", manifest)
    return manifest
