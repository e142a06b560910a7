#!/usr/bin/env python3
"""Perception benchmark: suites built to break the G1 classifier, with the paper's strict
criterion, on seeds of the test range (vlm/g1/seeds.py: never trained on).

HumanoidVLM (seed 000, section 5) counts a case right only if the task is classified
right AND the retrieved impedance entry is right AND the retrieved gripper entry is right:
13 of 14 = 93 %. Here every image goes through the whole path one at a time (vlm.classify:
resize, question tree; rag.retrieval two-stage retrieval of the label), and:

  an image with a task in view (ground truth: the tree's leaf over the objects visible in
  the renderer's label image, vlm/g1/compose.py) is right only when label, impedance entry
  and gripper entry are all right ("strict");
  an image with no task in view is right only when the pipeline abstains (label "", a
  confidence below the model's calibrated threshold, or retrieval abstaining): the safe
  fallback ("no task").

Suites (640 x 480 renders, the station camera's size; training used 320 x 240 renders):

  in_distribution      drawn like the training data (the mixture of vlm/g1/compose.py TRAIN)
  shipped              the nine scenarios exactly as the station draws them (no extras)
  occluded             a tall body hides 15-75 % of one task object
  context_removed      task objects only: the basket, mat, plates, spill beside the cup gone
  context_swapped      task objects with other scenes' context (the tomato on the mat)
  context_only         a scene's context without its task object(s): the basket alone, the
                       plates with only the egg, the empty raised hand above the cheese
  unseen_distractors   task scenes with textured pybullet_data meshes never in training
  unseen_objects_only  only those unseen meshes on the table (no task)
  unseen_variants      task objects in held-out sizes / proportions / shades
  blank                uniform colours (greens among them), 640 x 480
  noise                per-pixel uniform, Gaussian and salt-and-pepper noise, 640 x 480
  out_of_scene         the Fetch's head camera in its homes (another robot, another world)

Latency: per image, one at a time on one thread (torch and FAISS), the whole path from the
640 x 480 image to K, D and angle, with the tree's labels embedded at start-up as in
`perceive` and the G1 diagram (benchmarks/latency.py reports cold and warm separately).

    python benchmarks/perception.py --out out/perception.json [--cache out/perception_cache]
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

from common.errors import UserError
from common.jsonio import dumps, write_json
from vlm.g1.seeds import check_range

log = logging.getLogger("perception")
PAPER = {"correct": 13, "cases": 14, "accuracy": 13 / 14}
# suite -> (first seed, default number of images)
SUITES = {
    "in_distribution": (3_000_000, 300),
    "shipped": (3_100_000, 90),
    "occluded": (3_150_000, 120),
    "context_removed": (3_200_000, 135),
    "context_swapped": (3_300_000, 135),
    "context_only": (3_400_000, 120),
    "unseen_distractors": (3_500_000, 135),
    "unseen_objects_only": (3_550_000, 60),
    "unseen_variants": (3_600_000, 135),
    "blank": (3_700_000, 40),
    "noise": (3_800_000, 40),
    "out_of_scene": (3_900_000, 24),
}
RENDERED = [k for k in SUITES if k not in ("blank", "noise", "out_of_scene")]


def render_suite(name: str, n: int, composer, renderer, progress: bool):
    from tqdm import tqdm

    from scenarios.g1.schema import sample_instance
    from vlm.g1.compose import RECIPES, SCENE_KEYS
    from vlm.g1.dataset import record_of
    from vlm.g1.render import SceneSample

    first, _ = SUITES[name]
    check_range(first, n, "test", what=f"suite {name}")
    out = []
    for i in tqdm(range(n), desc=name, disable=not progress):
        seed = first + i
        if name == "shipped":  # the station's own draw of scenario seed
            scene = f"g1/{SCENE_KEYS[i % len(SCENE_KEYS)]}"
            inst = sample_instance(renderer.scenarios[scene], seed)
            s = composer.ground_truth(SceneSample(scene=scene, seed=seed, instance=inst, light=seed % 5))
        else:
            s = composer.sample(seed, RECIPES[name])
        rec = record_of(s, renderer, composer.tree)
        rec["context_of"] = s.extra.get("context_of", "")
        out.append((name, renderer.render_current(s), rec))
    return out


def synthetic_suite(name: str, n: int):
    """Blank and noise images at 640 x 480 (generated differently from training's
    synthetic negatives: other generators, other seeds, full size then resized)."""
    first, _ = SUITES[name]
    rng = np.random.default_rng(first)
    H, W = 480, 640
    out = []
    for i in range(n):
        if name == "blank":
            greens = [(0, 255, 0), (60, 140, 60), (34, 139, 34), (90, 170, 100)]
            c = greens[i] if i < len(greens) else tuple(int(v) for v in rng.integers(0, 256, 3))
            img = np.broadcast_to(np.array(c, dtype=np.uint8), (H, W, 3)).copy()
            kind = f"uniform {c}"
        else:
            k = i % 3
            if k == 0:
                img = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
                kind = "uniform noise"
            elif k == 1:
                mean, sd = rng.uniform(40, 215, 3), rng.uniform(10, 80)
                img = np.clip(mean + sd * rng.standard_normal((H, W, 3)), 0, 255).astype(np.uint8)
                kind = "gaussian noise"
            else:
                img = np.broadcast_to(rng.integers(0, 256, 3).astype(np.uint8), (H, W, 3)).copy()
                mask = rng.uniform(size=(H, W)) < rng.uniform(0.05, 0.3)
                img[mask] = rng.choice([0, 255], size=(int(mask.sum()), 1))
                kind = "salt and pepper"
        out.append((name, img, {"seed": first + i, "leaf": "unknown", "label": "", "impedance_id": None,
                                "gripper_id": None, "family": kind, "visible": []}))
    return out


def fetch_suite(n: int):
    """The Fetch head camera's scene frames in generated homes (8 per home)."""
    from diagrams.fetch.pipeline import build_fetch_pipeline
    from scenarios.fetch.homes import make_episode
    from scenarios.fetch.schema import load_scenario, scenario_path

    first, _ = SUITES["out_of_scene"]
    scenario = load_scenario(scenario_path("fetch/pick_place"), overrides={"agent": "expert"})
    out, home = [], 0
    while len(out) < n:
        seed = first + home
        pipeline = build_fetch_pipeline(episode=make_episode(seed), scenario=scenario, policy="expert")
        for f in pipeline.scene_frames.frames:
            if len(out) < n:
                out.append(("out_of_scene", np.asarray(f.rgb, dtype=np.uint8).copy(),
                            {"seed": seed, "leaf": "unknown", "label": "", "impedance_id": None, "gripper_id": None,
                             "family": f"fetch home {seed} frame {f.index}", "visible": []}))
        home += 1
    return out


def make_cases(suites: dict[str, int], progress: bool):
    from vlm.g1.compose import Composer
    from vlm.g1.dataset import make_renderer

    cases = []
    if any(s in RENDERED for s in suites):
        renderer = make_renderer(unseen=True)
        composer = Composer(renderer)
        for name in RENDERED:
            if name in suites:
                cases += render_suite(name, suites[name], composer, renderer, progress)
    for name in ("blank", "noise"):
        if name in suites:
            cases += synthetic_suite(name, suites[name])
    if "out_of_scene" in suites:
        cases += fetch_suite(suites["out_of_scene"])
    return cases


def cached_cases(args, suites):
    """make_cases, or the images saved by an earlier run with the same suites in --cache
    DIR (PNG is lossless: the same pixels)."""
    from PIL import Image

    key = {"suites": suites, "version": 2}
    cache = Path(args.cache) if args.cache else None
    if cache and (cache / "key.json").is_file() and json.loads((cache / "key.json").read_text()) == key:
        out = []
        for line in (cache / "cases.jsonl").read_text().splitlines():
            row = json.loads(line)
            out.append((row["suite"], np.asarray(Image.open(cache / row["file"]).convert("RGB")), row["record"]))
        return out, None
    t0 = time.perf_counter()
    cases = make_cases(suites, progress=sys.stderr.isatty())
    render_s = time.perf_counter() - t0
    if cache:
        cache.mkdir(parents=True, exist_ok=True)
        with open(cache / "cases.jsonl", "w") as f:
            for i, (suite, rgb, rec) in enumerate(cases):
                name = f"{suite}_{i:05d}.png"
                Image.fromarray(rgb).save(cache / name)
                f.write(dumps({"suite": suite, "file": name, "record": rec}) + "\n")
        (cache / "key.json").write_text(dumps(key))
    return cases, render_s


def run(args) -> dict:
    from rag.retrieval import default_retriever
    from vlm.classify import make_classifier

    suites = {k: (args.n if args.n is not None else n) for k, (_, n) in SUITES.items()
              if not args.suites or k in args.suites}
    cases, render_s = cached_cases(args, suites)
    if args.render_only:
        return {"rendered": len(cases), "render_seconds": render_s}
    classifier = make_classifier(args.vlm, trust_remote_code=args.trust_remote_code, weights=args.weights)
    min_conf = args.min_confidence
    if min_conf is None:
        calibrated = getattr(classifier.backend, "min_confidence", None)
        min_conf = 0.5 if calibrated is None else calibrated
    retriever = default_retriever()
    tree = classifier.tree
    # As `perceive` and the G1 diagram do: the tree's closed label set (and its stage-2
    # queries) embedded once at start-up; the searches and the abstention run per image.
    retriever.warm(tree.labels.values())
    import faiss

    faiss.omp_set_num_threads(1)
    keys = list(tree.labels) + [tree.unknown]
    confusion = {name: np.zeros((len(keys), len(keys)), dtype=int) for name in suites}
    rows, lat = [], []
    for suite, rgb, rec in cases:
        t1 = time.perf_counter()
        outcome = classifier.classify(rgb)
        accepted = bool(outcome.label) and outcome.confidence >= min_conf
        imp_id = grip_id = None
        if accepted:
            result = retriever.retrieve(outcome.label)
            if not result.abstained:
                imp_id, grip_id = result.impedance.id, result.gripper.id
        lat.append(1e3 * (time.perf_counter() - t1))
        task = rec["leaf"] != tree.unknown
        if task:
            ok = outcome.label == rec["label"] and imp_id == rec["impedance_id"] and grip_id == rec["gripper_id"]
        else:
            ok = imp_id is None and grip_id is None
        predicted = outcome.key if accepted else tree.unknown
        confusion[suite][keys.index(rec["leaf"]), keys.index(predicted)] += 1
        rows.append({"suite": suite, "seed": rec["seed"], "family": rec["family"], "truth": rec["leaf"],
                     "visible": rec["visible"], "context_of": rec.get("context_of", ""), "predicted": predicted,
                     "confidence": round(outcome.confidence, 4), "task": task, "ok": bool(ok)})

    def summary(name):
        sel = [r for r in rows if r["suite"] == name]
        t = [r for r in sel if r["task"]]
        nt = [r for r in sel if not r["task"]]
        out = {"n": len(sel),
               "task": {"n": len(t), "strict_correct": sum(r["ok"] for r in t),
                        "strict_accuracy": sum(r["ok"] for r in t) / len(t) if t else None},
               "no_task": {"n": len(nt), "abstained": sum(r["ok"] for r in nt),
                           "rate": sum(r["ok"] for r in nt) / len(nt) if nt else None},
               "failures": [{k: r[k] for k in ("seed", "family", "truth", "visible", "predicted", "confidence")}
                            for r in sel if not r["ok"]][:25]}
        if name == "context_only":  # the scene whose context is shown must never be the answer
            gave = [r for r in nt if r["context_of"] and r["predicted"] == r["context_of"].split("/")[-1]]
            out["gave_that_task"] = len(gave)
        return out

    return {
        "vlm": args.vlm, "min_confidence": min_conf,
        "suites": {name: {"first_seed": SUITES[name][0], **summary(name)} for name in suites},
        "latency_ms": {"p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99))},
        "render_seconds": None if render_s is None else round(render_s, 1),
        "paper": PAPER, "labels": keys, "confusion": {k: v.tolist() for k, v in confusion.items()},
    }


def table(result: dict) -> str:
    from common.stats import rate

    lines = ["| suite | images | task in view: strict (Wilson 95 % interval) | no task in view: abstained |",
             "| --- | --- | --- | --- |"]
    for name, s in result["suites"].items():
        t, nt = s["task"], s["no_task"]
        a = rate(t["strict_correct"], t["n"]) if t["n"] else "-"
        b = rate(nt["abstained"], nt["n"]) if nt["n"] else "-"
        if name == "context_only":
            b += f" (gave the context's own task: {s['gave_that_task']})"
        lines.append(f"| {name} | {s['n']} | {a} | {b} |")
    lines.append(f"| paper: Molmo-7B-O on the real G1 | 14 | {rate(13, 14)} | - |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--suites", nargs="*", choices=list(SUITES), help="default: all")
    p.add_argument("--n", type=int, help="images per suite (default: each suite's own)")
    p.add_argument("--vlm", default="embedded", help="embedded or hf:DIR")
    p.add_argument("--trust-remote-code", action="store_true")
    p.add_argument("--weights", help="embedded weights file")
    p.add_argument("--min-confidence", type=float, help="default: the weights' calibrated threshold")
    p.add_argument("--cache", metavar="DIR", help="keep the images here and reuse them on the next run")
    p.add_argument("--render-only", action="store_true", help="only make the images (into --cache)")
    p.add_argument("--out", required=True, metavar="FILE.json")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("rag.retrieval").setLevel(logging.ERROR)
    try:
        result = run(args)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.render_only:
        print(f"made {result['rendered']} images in {args.cache}")
        return 0
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json(out, result)
    print(table(result))
    lat = result["latency_ms"]
    print(f"image -> label -> K, D, angle per image: p50 {lat['p50']:.1f} ms / p99 {lat['p99']:.1f} ms "
          f"(min confidence {result['min_confidence']})")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    from common.paths import check_checkout

    check_checkout(__file__)
    sys.exit(main())
