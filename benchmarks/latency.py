#!/usr/bin/env python3
"""Image -> K, D, angle latency on one core, cold and warm.

    python benchmarks/latency.py IMAGE|DIR [...] [--repeats 10] [--cold-runs 3] [--out FILE.json]

The path timed is exactly what `app.py perceive` runs per image (cli/vlm.py,
`perception_json`; RagSelector runs the same retrieval): the embedded VLM's question tree
on the decoded image (vlm.classify, models/vlm/g1_embedded.safetensors) -> two-stage
retrieval of its label (both FAISS searches, the per-entry merge, margins, abstention) ->
per-arm K, D and gripper angle. An `unknown` leaf or a label below the confidence gate
skips retrieval and gets the fallback, as in `perceive`. Image decoding is excluded, as
in `perceive`'s latency_ms.

Two variants: `precomputed` (the shipped path: the tree's labels and their stage-2 queries
embedded once at start-up, `Retriever.warm`) and `live` (every label embedded per call,
for comparison).

- build: constructing the classifier, the retriever (model load + indexes) and `warm`,
  timed separately, in a fresh process;
- cold: the first image -> K, D, angle call after building everything, in that fresh
  process (--cold-runs processes per variant, one after another, never in parallel);
- warm: median and p99 over --repeats passes over the images, in one process.

One core: torch.set_num_threads(1) and faiss.omp_set_num_threads(1) before anything runs.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

VARIANTS = ("precomputed", "live")
GOAL_MS = 20.0  # one 50 Hz control tick


def one_core() -> None:
    import faiss
    import torch

    torch.set_num_threads(1)
    faiss.omp_set_num_threads(1)


def build(variant: str) -> tuple[object, object, dict]:
    """(classifier, retriever, build times in ms)."""
    from rag.retrieval import Retriever
    from rag.schema import load_gripper, load_impedance
    from vlm.classify import make_classifier

    times = {}
    t0 = time.perf_counter()
    classifier = make_classifier("embedded")
    times["classifier_ms"] = 1e3 * (time.perf_counter() - t0)
    t0 = time.perf_counter()
    retriever = Retriever(impedance=load_impedance(), gripper=load_gripper())
    times["retriever_ms"] = 1e3 * (time.perf_counter() - t0)
    t0 = time.perf_counter()
    n = retriever.warm(classifier.tree.labels.values()) if variant == "precomputed" else 0
    times["warm_ms"] = 1e3 * (time.perf_counter() - t0)
    times["warmed_texts"] = n
    return classifier, retriever, times


def image_to_parameters(classifier, retriever, name: str, rgb) -> tuple[float, dict]:
    """(wall ms, the perceive record + "classify_ms") for one image: classification +
    retrieval + K, D, angle."""
    from vlm.classify import MIN_CONFIDENCE, perception_json

    t0 = time.perf_counter()
    outcome = classifier.classify(rgb)
    perceive_ms = 1e3 * (time.perf_counter() - t0)
    record = perception_json(name, outcome, retriever, min_confidence=MIN_CONFIDENCE, perceive_ms=perceive_ms)
    return 1e3 * (time.perf_counter() - t0), {**record, "classify_ms": perceive_ms}


def load_images(paths: list[str]) -> list[tuple[str, np.ndarray]]:
    from vlm.image import load_image

    files = []
    for p in map(Path, paths):
        files += sorted(p.glob("*.png")) if p.is_dir() else [p]
    if not files:
        raise SystemExit("no images: give PNG files or a directory of them "
                         "(python app.py dataset --n 20 --seed 3000000 --out /tmp/lat --full)")
    return [(str(f), load_image(f)) for f in files]


def child_cold(variant: str, image: str) -> dict:
    """In a fresh process: build everything, then time the first call."""
    one_core()
    (name, rgb), = load_images([image])
    classifier, retriever, times = build(variant)
    ms, record = image_to_parameters(classifier, retriever, name, rgb)
    second_ms, _ = image_to_parameters(classifier, retriever, name, rgb)
    return {**times, "first_call_ms": ms, "first_classify_ms": record["classify_ms"],
            "reported_latency_ms": record["latency_ms"], "label": record["label"], "second_call_ms": second_ms}


def warm(variant: str, images, repeats: int) -> dict:
    classifier, retriever, times = build(variant)
    image_to_parameters(classifier, retriever, *images[0])  # the cold call (measured separately)
    walls, reported, labelled = [], [], 0
    for _ in range(repeats):
        for name, rgb in images:
            ms, record = image_to_parameters(classifier, retriever, name, rgb)
            walls.append(ms)
            reported.append(record["latency_ms"])
            labelled += bool(record["label"])
    return {"calls": len(walls), "with_a_label": labelled,
            "p50_ms": float(np.percentile(walls, 50)), "p99_ms": float(np.percentile(walls, 99)),
            "reported_latency_ms_p50": float(np.percentile(reported, 50)), **times}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("images", nargs="+", metavar="IMAGE|DIR")
    parser.add_argument("--repeats", type=int, default=10, help="passes over the images for the warm figures")
    parser.add_argument("--cold-runs", type=int, default=3, help="fresh processes per variant for the cold figures")
    parser.add_argument("--out", metavar="FILE.json")
    parser.add_argument("--child-cold", choices=VARIANTS, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    if args.child_cold:
        print(json.dumps(child_cold(args.child_cold, args.images[0])))
        return 0

    one_core()
    images = load_images(args.images)
    report = {"images": len(images), "load_average_at_start": list(os.getloadavg()), "variants": {}}
    for variant in VARIANTS:
        cold = []
        for i in range(args.cold_runs):
            out = subprocess.run([sys.executable, __file__, images[i % len(images)][0], "--child-cold", variant],
                                 capture_output=True, text=True, check=True)
            cold.append(json.loads(out.stdout.strip().splitlines()[-1]))
        report["variants"][variant] = {"cold": cold, "warm": warm(variant, images, args.repeats)}
        print(f"  {variant}: done", file=sys.stderr)
    report["load_average_at_end"] = list(os.getloadavg())

    def med(rows, key):
        return float(np.median([r[key] for r in rows]))

    lines = [f"Image -> K, D, angle on one core (torch and FAISS 1 thread), {len(images)} images "
             f"({images[0][1].shape[1]} x {images[0][1].shape[0]}), embedded VLM + two-stage retrieval "
             f"(goal: median <= {GOAL_MS:.0f} ms warm)", "",
             "| variant | build: classifier / retriever / warm(labels) [ms] | cold: first call [ms] "
             "| of which classification [ms] | cold: second call [ms] | warm: p50 [ms] | warm: p99 [ms] "
             "| perceive's latency_ms p50 [ms] |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for variant in VARIANTS:
        v = report["variants"][variant]
        c, w = v["cold"], v["warm"]
        lines.append(f"| {variant} | {med(c, 'classifier_ms'):.0f} / {med(c, 'retriever_ms'):.0f} / "
                     f"{med(c, 'warm_ms'):.0f} | {med(c, 'first_call_ms'):.1f} (median of {len(c)}, max "
                     f"{max(r['first_call_ms'] for r in c):.1f}) | {med(c, 'first_classify_ms'):.1f} | "
                     f"{med(c, 'second_call_ms'):.1f} | {w['p50_ms']:.2f} | {w['p99_ms']:.2f} | "
                     f"{w['reported_latency_ms_p50']:.2f} |")
    w = report["variants"]["precomputed"]["warm"]
    lines += ["", f"Warm calls: {w['calls']} ({w['with_a_label']} with a task label, the rest `unknown`, which "
              "skips retrieval). Cold = the first call in a fresh process after building everything; build "
              "times are from the same processes.",
              f"Machine: {os.cpu_count()} cores shared with other jobs; 1-min load average "
              f"{report['load_average_at_start'][0]:.2f} at start, {report['load_average_at_end'][0]:.2f} at end."]
    print("\n".join(lines))
    if args.out:
        from common.jsonio import write_json

        write_json(args.out, report)
    return 0


if __name__ == "__main__":
    from common.paths import check_checkout

    check_checkout(__file__)
    sys.exit(main())
