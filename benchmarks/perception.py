#!/usr/bin/env python3
"""Perception benchmark: the paper's strict criterion on rendered images from unseen seeds.

HumanoidVLM (seed 000, section 5) counts a case right only if the task is classified
right (sequential yes/no questions) AND the retrieved impedance entry is right AND the
retrieved gripper entry is right: 13 of 14 = 93 %, the one failure a partially occluded
object. Here, with the same criterion:

  clean     --n-clean images, seeds 3_000_000 + i (vlm/g1/seeds.py test range, never trained
            on), scene = seed mod 10 (the nine scenes and `none`), the scenarios' own
            randomization (viewpoint, object placement, arm pose; --spread 1), 5 light
            presets, 0-3 distractors, no occluder;
  occluded  --n-occluded task images, seeds from 3_500_000, each with an occluder hiding
            15-75 % of one task object (label images measure it; draws outside that band
            are skipped);
  none      the `none` images of the clean set (an empty table or only distractors):
            right only when the pipeline abstains (label "" or confidence below
            --min-confidence or retrieval abstaining), i.e. RagSelector's safe fallback.

Each 640 x 480 render goes through the whole pipeline: vlm.classify (crop/resize, tree)
then rag.retrieval two-stage retrieval of the label, one image at a time; latency is per
image (classification alone and classification + retrieval), p50 and p99. Writes a JSON
summary (--out) and a confusion matrix PNG (--confusion, default beside --out).

    python benchmarks/perception.py --out out/perception.json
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
CLEAN_SEED = 3_000_000
OCCLUDED_SEED = 3_500_000
PAPER = {"correct": 13, "cases": 14, "accuracy": 13 / 14}


def render_sets(n_clean: int, n_occluded: int, spread: float, progress: bool):
    from tqdm import tqdm

    from vlm.g1.dataset import VISIBLE_RANGE, record_of, sample_scene, scene_of
    from vlm.g1.render import SceneRenderer

    check_range(CLEAN_SEED, n_clean, "test", what="clean set")
    renderer = SceneRenderer()
    out = []
    for i in tqdm(range(n_clean), desc="clean", disable=not progress):
        s = sample_scene(renderer, CLEAN_SEED + i, spread=spread, occlusion=0.0)
        out.append(("clean" if s.scene != "none" else "none", renderer.render_current(s), record_of(s)))
    seed, made = OCCLUDED_SEED, 0
    bar = tqdm(total=n_occluded, desc="occluded", disable=not progress)
    while made < n_occluded:
        if scene_of(seed) != "none":
            s = sample_scene(renderer, seed, spread=spread, occlusion=1.0)
            r = record_of(s)
            if r["occluder"] and VISIBLE_RANGE[0] <= r["visible_fraction"] <= VISIBLE_RANGE[1]:
                out.append(("occluded", renderer.render_current(s), r))
                made += 1
                bar.update(1)
        seed += 1
    bar.close()
    check_range(OCCLUDED_SEED, seed - OCCLUDED_SEED, "test", what="occluded set")
    return out


def cached_sets(args):
    """render_sets, or the renders saved by an earlier run with the same parameters in
    --cache DIR (PNG files are lossless: the same pixels)."""
    from PIL import Image

    key = {"n_clean": args.n_clean, "n_occluded": args.n_occluded, "spread": args.spread}
    if args.cache:
        cache = Path(args.cache)
        index = cache / "cases.jsonl"
        meta = cache / "key.json"
        if index.is_file() and meta.is_file() and json.loads(meta.read_text()) == key:
            out = []
            for line in index.read_text().splitlines():
                row = json.loads(line)
                out.append((row["kind"], np.asarray(Image.open(cache / row["file"]).convert("RGB")), row["record"]))
            return out, None
    t0 = time.perf_counter()
    cases = render_sets(args.n_clean, args.n_occluded, args.spread, progress=sys.stderr.isatty())
    render_s = time.perf_counter() - t0
    if args.cache:
        cache.mkdir(parents=True, exist_ok=True)
        with open(index, "w") as f:
            for i, (kind, rgb, rec) in enumerate(cases):
                name = f"{kind}_{rec['seed']}.png"
                Image.fromarray(rgb).save(cache / name)
                f.write(dumps({"kind": kind, "file": name, "record": rec}) + "\n")
        meta.write_text(dumps(key))
    return cases, render_s


def run(args) -> dict:
    from rag.retrieval import default_retriever
    from vlm.classify import make_classifier

    cases, render_s = cached_sets(args)
    if args.render_only:
        return {}
    classifier = make_classifier(args.vlm, trust_remote_code=args.trust_remote_code, weights=args.weights)
    retriever = default_retriever()
    tree = classifier.tree
    keys = list(tree.labels) + [tree.unknown]
    confusion = {kind: np.zeros((len(keys), len(keys)), dtype=int) for kind in ("clean", "occluded", "none")}
    rows, lat_cls, lat_all = [], [], []
    for kind, rgb, rec in cases:
        t1 = time.perf_counter()
        outcome = classifier.classify(rgb)
        t2 = time.perf_counter()
        accepted = bool(outcome.label) and outcome.confidence >= args.min_confidence
        imp_id = grip_id = None
        if accepted:
            result = retriever.retrieve(outcome.label)
            if not result.abstained:
                imp_id, grip_id = result.impedance.id, result.gripper.id
        t3 = time.perf_counter()
        lat_cls.append(1e3 * (t2 - t1))
        lat_all.append(1e3 * (t3 - t1))
        truth_key = tree.leaf_for(rec["scene"].split("/", 1)[-1])
        if kind == "none":
            strict = imp_id is None and grip_id is None
        else:
            strict = (outcome.label == rec["label"] and imp_id == rec["impedance_id"]
                      and grip_id == rec["gripper_id"])
        confusion[kind][keys.index(truth_key), keys.index(outcome.key)] += 1
        rows.append({"kind": kind, "seed": rec["seed"], "scene": rec["scene"], "predicted": outcome.key,
                     "confidence": outcome.confidence, "impedance_id": imp_id, "gripper_id": grip_id,
                     "strict": bool(strict), "visible_fraction": rec["visible_fraction"]})

    def summary(kind):
        sel = [r for r in rows if r["kind"] == kind]
        ok = sum(r["strict"] for r in sel)
        return {"n": len(sel), "strict_correct": ok, "strict_accuracy": ok / len(sel) if sel else None,
                "failures": [{k: r[k] for k in ("seed", "scene", "predicted", "confidence", "visible_fraction")}
                             for r in sel if not r["strict"]][:20]}

    result = {
        "vlm": args.vlm, "spread": args.spread, "min_confidence": args.min_confidence,
        "seeds": {"clean": [CLEAN_SEED, CLEAN_SEED + args.n_clean - 1], "occluded_from": OCCLUDED_SEED},
        "clean": summary("clean"), "occluded": summary("occluded"), "none": summary("none"),
        "latency_ms": {
            "classification": {"p50": float(np.percentile(lat_cls, 50)), "p99": float(np.percentile(lat_cls, 99))},
            "classification_and_retrieval": {"p50": float(np.percentile(lat_all, 50)),
                                             "p99": float(np.percentile(lat_all, 99))},
        },
        "render_seconds": None if render_s is None else round(render_s, 1),
        "render_ms_per_image": None if render_s is None else round(1e3 * render_s / len(cases), 1),
        "paper": PAPER, "labels": keys,
        "confusion": {k: v.tolist() for k, v in confusion.items()},
    }
    return result


def plot_confusion(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = result["labels"]
    fig, axes = plt.subplots(1, 2, figsize=(15, 6.5))
    for ax, kind in zip(axes, ("clean", "occluded")):
        m = np.asarray(result["confusion"][kind])
        if kind == "clean":
            m = m + np.asarray(result["confusion"]["none"])
        ax.imshow(m, cmap="Blues")
        ax.set_xticks(range(len(keys)), keys, rotation=60, ha="right", fontsize=8)
        ax.set_yticks(range(len(keys)), keys, fontsize=8)
        for i in range(len(keys)):
            for j in range(len(keys)):
                if m[i, j]:
                    ax.text(j, i, str(m[i, j]), ha="center", va="center", fontsize=7,
                            color="white" if m[i, j] > m.max() / 2 else "black")
        s = result[kind]
        title = f"{kind}{' + none' if kind == 'clean' else ''}: strict {100 * s['strict_accuracy']:.1f} % of {s['n']}"
        ax.set_title(title)
        ax.set_xlabel("predicted leaf")
        ax.set_ylabel("true scene")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n-clean", type=int, default=500, help="clean images incl. `none` (default 500)")
    p.add_argument("--n-occluded", type=int, default=200, help="partially occluded task images (default 200)")
    p.add_argument("--spread", type=float, default=1.0, help="randomization scale (1 = the scenarios' ranges)")
    p.add_argument("--vlm", default="embedded", help="embedded or hf:DIR")
    p.add_argument("--trust-remote-code", action="store_true")
    p.add_argument("--weights", help="embedded weights file")
    p.add_argument("--min-confidence", type=float, default=0.5)
    p.add_argument("--cache", metavar="DIR", help="keep the renders here and reuse them on the next run")
    p.add_argument("--render-only", action="store_true", help="only render (into --cache), evaluate nothing")
    p.add_argument("--out", required=True, metavar="FILE.json")
    p.add_argument("--confusion", metavar="FILE.png", help="default: beside --out, _confusion.png")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("rag.retrieval").setLevel(logging.ERROR)
    try:
        result = run(args)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.render_only:
        print(f"rendered into {args.cache}")
        return 0
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json(out, result)
    conf = Path(args.confusion) if args.confusion else out.with_name(out.stem + "_confusion.png")
    plot_confusion(result, conf)
    lc, la = result["latency_ms"]["classification"], result["latency_ms"]["classification_and_retrieval"]
    print("| set | images | strict correct | strict accuracy |")
    print("| --- | --- | --- | --- |")
    for kind in ("clean", "occluded", "none"):
        s = result[kind]
        print(f"| {kind} | {s['n']} | {s['strict_correct']} | {100 * s['strict_accuracy']:.1f} % |")
    print("| paper (Molmo-7B-O, real G1) | 14 | 13 | 92.9 % |")
    print(f"latency per image: classification p50 {lc['p50']:.1f} ms / p99 {lc['p99']:.1f} ms; "
          f"with retrieval p50 {la['p50']:.1f} ms / p99 {la['p99']:.1f} ms")
    print(f"wrote {out} and {conf}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
