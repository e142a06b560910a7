#!/usr/bin/env python3
"""Retrieval benchmark (issue 4 §6): accuracy, calibrated abstention, latency, scale.

    python benchmarks/retrieval.py [--out FILE.json] [--scale-n 100000] [--skip-scale]

1. Accuracy on the test split of paraphrases (tests/data/retrieval_paraphrases_test.jsonl;
   the thresholds were calibrated on the separate calibration split), two-stage vs
   one-stage side by side: raw top-1 accuracy, then with the calibrated abstention the
   share of in-scope queries answered correctly, the abstention rate and the rate of
   accepted-but-wrong answers (out-of-scope queries count as wrong when accepted).
2. Latency on this CPU, one query at a time: FAISS search after embedding (both stages),
   embedding of a label and of a stage-2 query, and the whole two-stage retrieval.
3. Scale: SCALE_N synthetic unit vectors (384-d, clustered: entries drawn around random
   centres, queries are noisy copies of random entries, like paraphrases of a stored
   label), approximate indexes (HNSW, IVF) against exact search: build time, memory
   (serialised index size), single-query p50/p99, recall@1 against exact search.
Seeds are fixed; FAISS searches run single-threaded (builds use every core).
"""
from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from collections import defaultdict

import numpy as np

from common.jsonio import write_json
from rag.abstention import MODES
from rag.calibration import CALIBRATION_SPLIT, TEST_SPLIT, load_paraphrases
from rag.index import IndexConfig, VectorIndex
from rag.retrieval import Retriever
from rag.schema import load_gripper, load_impedance

SEED = 20260121
# Scale test: entries, clusters, per-entry spread around its centre, query noise, queries.
# Chosen so that a query's cosine to its nearest entry (~0.7) and the top-1/top-2 gap (~0.2)
# are like those of real paraphrases against the databases (see the calibration split).
SCALE_N = 100_000
SCALE_CLUSTERS = 2_000
SCALE_ENTRY_SPREAD = 0.7
SCALE_QUERY_NOISE = 1.0
SCALE_QUERIES = 1_000
# Latency: repetitions for the search-only timing.
SEARCH_REPEATS = 2_000


def pct(x: float) -> str:
    return f"{100.0 * x:.1f}%"


def ms(values) -> tuple[float, float]:
    a = np.asarray(values) * 1e3
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


# ------------------------------------------------------------------ 1. accuracy


def evaluate(retriever: Retriever, rows, mode: str) -> dict:
    results = [retriever.retrieve(r.text, mode=mode) for r in rows]
    in_scope = [(r, x) for r, x in zip(rows, results) if r.impedance_id is not None]
    oos = [(r, x) for r, x in zip(rows, results) if r.impedance_id is None]
    raw_imp = sum(x.impedance_stage.top.id == r.impedance_id for r, x in in_scope)
    raw_grip = sum(x.gripper_stage.top.id == r.gripper_id for r, x in in_scope)
    raw_both = sum(x.impedance_stage.top.id == r.impedance_id and x.gripper_stage.top.id == r.gripper_id
                   for r, x in in_scope)
    accepted = [(r, x) for r, x in zip(rows, results) if not x.abstained]
    wrong = [(r, x) for r, x in accepted
             if r.impedance_id is None or (x.impedance.id, x.gripper.id) != (r.impedance_id, r.gripper_id)]
    correct_accepted = len(accepted) - len(wrong)
    by_style = defaultdict(lambda: [0, 0])
    for r, x in in_scope:
        ok = x.impedance_stage.top.id == r.impedance_id and x.gripper_stage.top.id == r.gripper_id
        by_style[r.style or "-"][0] += ok
        by_style[r.style or "-"][1] += 1
    return {
        "queries": len(rows), "in_scope": len(in_scope), "out_of_scope": len(oos),
        "raw_accuracy_impedance": raw_imp / len(in_scope),
        "raw_accuracy_gripper": raw_grip / len(in_scope),
        "raw_accuracy_both": raw_both / len(in_scope),
        "accepted": len(accepted),
        "answered_correctly_in_scope": correct_accepted / len(in_scope),
        "abstention_rate_in_scope": sum(x.abstained for _, x in in_scope) / len(in_scope),
        "out_of_scope_rejected": sum(x.abstained for _, x in oos) / max(len(oos), 1),
        "accepted_wrong": len(wrong),
        "accepted_wrong_rate": len(wrong) / max(len(accepted), 1),
        "accepted_wrong_examples": [
            {"text": r.text, "expected": [r.impedance_id, r.gripper_id], "got": [x.impedance.id, x.gripper.id]}
            for r, x in wrong],
        "raw_accuracy_by_style": {k: v[0] / v[1] for k, v in sorted(by_style.items())},
        "style_counts": {k: v[1] for k, v in sorted(by_style.items())},
    }


def accuracy_table(res: dict, split_name: str) -> str:
    a, b = res["two_stage"], res["one_stage"]
    rows = [
        ("in-scope paraphrases / out-of-scope queries", f"{a['in_scope']} / {a['out_of_scope']}",
         f"{b['in_scope']} / {b['out_of_scope']}"),
        ("top-1 accuracy, impedance (no abstention)", pct(a["raw_accuracy_impedance"]), pct(b["raw_accuracy_impedance"])),
        ("top-1 accuracy, gripper (no abstention)", pct(a["raw_accuracy_gripper"]), pct(b["raw_accuracy_gripper"])),
        ("top-1 accuracy, both (no abstention)", pct(a["raw_accuracy_both"]), pct(b["raw_accuracy_both"])),
        ("answered correctly, in-scope (calibrated)", pct(a["answered_correctly_in_scope"]),
         pct(b["answered_correctly_in_scope"])),
        ("abstained, in-scope", pct(a["abstention_rate_in_scope"]), pct(b["abstention_rate_in_scope"])),
        ("out-of-scope rejected", pct(a["out_of_scope_rejected"]), pct(b["out_of_scope_rejected"])),
        ("accepted but wrong (of accepted)", f"{pct(a['accepted_wrong_rate'])} ({a['accepted_wrong']}/{a['accepted']})",
         f"{pct(b['accepted_wrong_rate'])} ({b['accepted_wrong']}/{b['accepted']})"),
    ]
    out = [f"Accuracy, {split_name}", "", "| metric | two-stage | one-stage |", "| --- | --- | --- |"]
    out += [f"| {m} | {x} | {y} |" for m, x, y in rows]
    out += ["", "Top-1 accuracy (both ids, no abstention) by paraphrase style", "",
            "| style | n | two-stage | one-stage |", "| --- | --- | --- | --- |"]
    for style, n in a["style_counts"].items():
        out.append(f"| {style} | {n} | {pct(a['raw_accuracy_by_style'][style])} | {pct(b['raw_accuracy_by_style'][style])} |")
    return "\n".join(out)


# ------------------------------------------------------------------ 2. latency


def latency(retriever: Retriever, rows) -> dict:
    import faiss

    labels = [r.text for r in rows]
    e = retriever.embedder
    for t in labels[:10]:  # warm-up
        retriever.retrieve(t)
    # Interleaved per query, so that all three see the same machine load.
    t_label, t_stage2, t_total, vec1, vec2 = [], [], [], [], []
    for text in labels:
        t0 = time.perf_counter()
        result = retriever.retrieve(text)
        t_total.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        vec1.append(e.encode_one(text))
        t_label.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        vec2.append(e.encode_one(result.gripper_stage.query))
        t_stage2.append(time.perf_counter() - t0)
    faiss.omp_set_num_threads(1)
    s_imp, s_grip = retriever._stages["impedance"].index, retriever._stages["gripper"].index
    t_search = []
    for i in range(SEARCH_REPEATS):
        j = i % len(vec1)
        t0 = time.perf_counter()
        s_imp.search(vec1[j], 3)
        s_grip.search(vec2[j], 3)
        t_search.append(time.perf_counter() - t0)
    return {
        "search_both_stages_ms": ms(t_search),
        "embed_label_ms": ms(t_label),
        "embed_stage2_query_ms": ms(t_stage2),
        "two_stage_total_ms": ms(t_total),
        "label_chars_median": float(np.median([len(t) for t in labels])),
    }


def latency_table(lat: dict) -> str:
    rows = [
        ("FAISS search after embedding, both stages (flat, 9 + 9 entries)", lat["search_both_stages_ms"], "<= 1 ms p99"),
        (f"embedding, a label (median {lat['label_chars_median']:.0f} chars)", lat["embed_label_ms"], "<= 10 ms p50"),
        ("embedding, a stage-2 query (label + description)", lat["embed_stage2_query_ms"], "-"),
        ("whole two-stage retrieval (2 embeddings + 2 searches)", lat["two_stage_total_ms"], "-"),
    ]
    out = ["Latency, one query at a time (ms)", "", "| what | p50 | p99 | goal |", "| --- | --- | --- | --- |"]
    out += [f"| {w} | {p50:.3f} | {p99:.3f} | {g} |" for w, (p50, p99), g in rows]
    return "\n".join(out)


# ------------------------------------------------------------------ 3. scale


def synthetic(n: int, d: int, rng) -> tuple[np.ndarray, np.ndarray]:
    def unit(x):
        return (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(np.float32)

    centres = unit(rng.standard_normal((SCALE_CLUSTERS, d)))
    labels = rng.integers(SCALE_CLUSTERS, size=n)
    x = unit(centres[labels] + SCALE_ENTRY_SPREAD * rng.standard_normal((n, d)) / np.sqrt(d))
    src = rng.choice(n, size=SCALE_QUERIES, replace=False)
    q = unit(x[src] + SCALE_QUERY_NOISE * rng.standard_normal((SCALE_QUERIES, d)) / np.sqrt(d))
    return x, q


def scale(n: int) -> dict:
    import faiss

    rng = np.random.default_rng(SEED)
    x, q = synthetic(n, 384, rng)
    out = {"n": n, "dim": 384, "clusters": SCALE_CLUSTERS, "queries": SCALE_QUERIES}
    exact_ids = None
    build_threads = faiss.omp_get_max_threads()
    out["build_threads"] = build_threads
    for kind in ("flat", "hnsw", "ivf"):
        faiss.omp_set_num_threads(build_threads)
        t0 = time.perf_counter()
        index = VectorIndex(vectors=x, config=IndexConfig(kind=kind))
        build_s = time.perf_counter() - t0
        faiss.omp_set_num_threads(1)
        ids1, times = [], []
        for i in range(SCALE_QUERIES):
            t0 = time.perf_counter()
            _, ids = index.search(q[i], 1)
            times.append(time.perf_counter() - t0)
            ids1.append(int(ids[0, 0]))
        ids1 = np.asarray(ids1)
        if kind == "flat":
            exact_ids = ids1
            scores, _ = index.search(q, 2)
            out["query_to_nearest_cosine_mean"] = float(scores[:, 0].mean())
            out["top1_top2_gap_mean"] = float((scores[:, 0] - scores[:, 1]).mean())
        p50, p99 = ms(times)
        cfg = index.config
        if kind == "flat":
            params = "exact"
        elif kind == "hnsw":
            params = f"M={cfg.hnsw_m}, efConstruction={cfg.hnsw_ef_construction}, efSearch={cfg.hnsw_ef_search}"
        else:
            params = f"nlist={index._inner.nlist}, nprobe={index._inner.nprobe}"
        out[kind] = {"params": params, "build_s": build_s, "memory_mb": index.memory_bytes() / 1e6,
                     "p50_ms": p50, "p99_ms": p99, "recall_at_1": float(np.mean(ids1 == exact_ids))}
        print(f"  scale {kind}: built in {build_s:.1f} s, p99 {p99:.3f} ms", file=sys.stderr)
        del index
    return out


def scale_table(s: dict) -> str:
    out = [f"Scale: {s['n']:,} synthetic entries, {s['dim']}-d, {s['queries']} queries "
           f"(mean cosine to nearest {s['query_to_nearest_cosine_mean']:.2f}, top-1/top-2 gap "
           f"{s['top1_top2_gap_mean']:.2f})", "",
           "| index | parameters | build [s] | memory [MB] | p50 [ms] | p99 [ms] | recall@1 vs exact |",
           "| --- | --- | --- | --- | --- | --- | --- |"]
    for kind in ("flat", "hnsw", "ivf"):
        r = s[kind]
        out.append(f"| {kind} | {r['params']} | {r['build_s']:.1f} | {r['memory_mb']:.0f} | {r['p50_ms']:.3f} | "
                   f"{r['p99_ms']:.3f} | {r['recall_at_1']:.3f} |")
    out.append("\nGoals (approximate index): p99 <= 5 ms, recall@1 >= 0.99.")
    return "\n".join(out)


# ------------------------------------------------------------------ main


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", metavar="FILE.json", help="also write every number as JSON")
    parser.add_argument("--scale-n", type=int, default=SCALE_N, help=f"entries of the scale test (default {SCALE_N})")
    parser.add_argument("--skip-scale", action="store_true", help="skip the scale test")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)  # abstentions are expected here; counted, not logged

    retriever = Retriever(impedance=load_impedance(), gripper=load_gripper())
    for text in ("warm up", "wipe the table with a sponge", "pick up the ripe tomato"):  # lazy initialisation
        retriever.retrieve(text)
    report = {"load_average_at_start": list(os.getloadavg())}
    tables = []
    for split_name, path in (("test split", TEST_SPLIT), ("calibration split (thresholds fitted here)", CALIBRATION_SPLIT)):
        rows = load_paraphrases(path)
        res = {mode: evaluate(retriever, rows, mode) for mode in MODES}
        tables.append(accuracy_table(res, split_name))
        report[split_name.split(" (")[0]] = res
        if path == TEST_SPLIT:
            report["latency"] = latency(retriever, rows)
    tables.insert(1, latency_table(report["latency"]))
    if not args.skip_scale:
        report["scale"] = scale(args.scale_n)
        tables.append(scale_table(report["scale"]))
    report["thresholds"] = {m: vars(t) for m, t in retriever.thresholds.items()}
    report["load_average_at_end"] = list(os.getloadavg())
    tables.append(f"Machine: {os.cpu_count()} CPU cores, shared; 1-min load average "
                  f"{report['load_average_at_start'][0]:.2f} at start, {report['load_average_at_end'][0]:.2f} at end "
                  f"(p99 values include interference from other processes).")
    print("\n\n".join(tables))
    print("\nAccepted-but-wrong answers on the test split:")
    for mode in MODES:
        for ex in report["test split"][mode]["accepted_wrong_examples"]:
            print(f"  [{mode}] {ex['text']!r}: expected {ex['expected']}, got {ex['got']}")
    if args.out:
        write_json(args.out, report)
        print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
