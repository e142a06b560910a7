#!/usr/bin/env python3
"""Retrieval benchmark: accuracy on held-out phrasing styles,
calibrated abstention, latency, scale.

    python benchmarks/retrieval.py [--out FILE.json] [--scale-n 100000] [--skip-scale]

Protocol (tests/data/README.md): whole phrasing styles are held out. The databases' aliases
are written in rag.schema.ALIAS_STYLES; the abstention thresholds are fitted on
rag.abstention.CALIBRATION_STYLES only (tests/data/retrieval_phrasings_calib.jsonl); the
test styles rag.abstention.TEST_STYLES (tests/data/retrieval_phrasings_test.jsonl) were
seen by neither; nor were rag.abstention.TEST2_STYLES (tests/data/retrieval_phrasings_test2.jsonl),
a second set written after the first had been evaluated once.

1. Per held-out style, two-stage and one-stage (ablation): top-1 accuracy (both ids, no
   abstention), then with the calibrated abstention the share of in-scope queries answered
   correctly, abstained in-scope, accepted but wrong (in-scope answers with a wrong id, of
   the accepted in-scope answers; and, as the calibration counts it, wrong in-scope plus
   accepted out-of-scope, of all accepted) and out-of-scope rejected (by kind: other
   robot tasks, near misses, nonsense); each as k/n with its Wilson 95 % interval, the
   accepted-but-wrong rate also with its exact one-sided 95 % upper bound, and two-stage
   against one-stage paired per query (exact McNemar). The calibration styles and the template generator's
   paraphrases (tests/data/retrieval_paraphrases_test.jsonl, styles not held out) follow
   for reference.
2. Latency on this CPU, one query at a time: FAISS search after embedding (both stages),
   embedding of a label and of a stage-2 query, and the whole two-stage retrieval.
   Image -> K, D, angle with the perception model: benchmarks/latency.py.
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

import numpy as np

from common.jsonio import write_json
from common.stats import mcnemar, rate, upper_bound, wilson
from rag.abstention import (
    CALIBRATION_STYLES,
    MODES,
    TEST2_STYLES,
    TEST_STYLES,
    Thresholds,
)
from rag.calibration import (
    CALIBRATION_SPLIT,
    LEGACY_SPLIT,
    TEST2_SPLIT,
    TEST_SPLIT,
    calibrate,
    load_paraphrases,
    observe,
)
from rag.index import IndexConfig, VectorIndex
from rag.retrieval import Retriever
from rag.schema import ALIAS_STYLES, load_gripper, load_impedance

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
# The goals on held-out styles (benchmarks/README.md).
GOALS = {"top1": 0.95, "abstained_in_scope": 0.05, "accepted_wrong": 0.02, "oos_rejected": 0.95}
OOS_KINDS = ("other_task", "near_miss", "nonsense")


def pct(x: float | None) -> str:
    return "-" if x is None else f"{100.0 * x:.1f}%"


def cell(r: dict, key: str) -> str:
    """One figure of `score` as k/n, percentage and Wilson 95 % interval ("-" without queries)."""
    k, n = r["counts"][key]
    return "-" if n == 0 else rate(k, n)


def wrong_bound(r: dict) -> str:
    """The exact one-sided 95 % upper bound of the accepted-but-wrong rate (all, of accepted)."""
    k, n = r["counts"]["accepted_wrong_all"]
    return "-" if n == 0 else f"<= {100.0 * upper_bound(k, n):.1f} %"


def ms(values) -> tuple[float, float]:
    a = np.asarray(values) * 1e3
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


# ------------------------------------------------------------------ 1. accuracy


def _ratio(a: int, b: int) -> float | None:
    return a / b if b else None


def score(pairs) -> dict:
    """The figures of one group of (row, result) pairs."""
    ins = [(r, x) for r, x in pairs if r.impedance_id is not None]
    oos = [(r, x) for r, x in pairs if r.impedance_id is None]

    def right(r, x, stage_ids):
        return stage_ids(x) == (r.impedance_id, r.gripper_id)

    raw = sum(right(r, x, lambda x: (x.impedance_stage.top.id, x.gripper_stage.top.id)) for r, x in ins)
    acc_in = [(r, x) for r, x in ins if not x.abstained]
    wrong_in = [(r, x) for r, x in acc_in if (x.impedance.id, x.gripper.id) != (r.impedance_id, r.gripper_id)]
    acc_oos = [(r, x) for r, x in oos if not x.abstained]
    by_kind = {k: [x for r, x in oos if r.kind == k] for k in OOS_KINDS}
    n_right = len(acc_in) - len(wrong_in)
    counts = {"top1": [raw, len(ins)],
              "answered_correctly": [n_right, len(ins)],
              "abstained_in_scope": [len(ins) - len(acc_in), len(ins)],
              "accepted_wrong_in_scope": [len(wrong_in), len(acc_in)],
              "accepted_wrong_all": [len(wrong_in) + len(acc_oos), len(acc_in) + len(acc_oos)],
              "oos_rejected": [len(oos) - len(acc_oos), len(oos)]}
    return {
        "counts": counts,
        # Per in-scope query, in row order (for paired comparisons of two modes on the same queries).
        "in_scope_flags": {"top1": [right(r, x, lambda x: (x.impedance_stage.top.id, x.gripper_stage.top.id))
                                    for r, x in ins],
                           "answered_correctly": [not x.abstained
                                                  and right(r, x, lambda x: (x.impedance.id, x.gripper.id))
                                                  for r, x in ins]},
        "oos_rejected_by_kind_counts": {k: [sum(x.abstained for x in v), len(v)] for k, v in by_kind.items() if v},
        "in_scope": len(ins), "out_of_scope": len(oos),
        "top1": _ratio(raw, len(ins)),
        "top1_impedance": _ratio(sum(x.impedance_stage.top.id == r.impedance_id for r, x in ins), len(ins)),
        "answered_correctly": _ratio(len(acc_in) - len(wrong_in), len(ins)),
        "abstained_in_scope": _ratio(len(ins) - len(acc_in), len(ins)),
        "accepted_wrong_in_scope": _ratio(len(wrong_in), len(acc_in)),
        "accepted_wrong_all": _ratio(len(wrong_in) + len(acc_oos), len(acc_in) + len(acc_oos)),
        "accepted": len(acc_in) + len(acc_oos), "accepted_wrong": len(wrong_in) + len(acc_oos),
        "oos_rejected": _ratio(len(oos) - len(acc_oos), len(oos)),
        "oos_rejected_by_kind": {k: _ratio(sum(x.abstained for x in v), len(v)) for k, v in by_kind.items() if v},
        "wrong_examples": [{"text": r.text, "style": r.style, "expected": [r.impedance_id, r.gripper_id],
                            "got": [x.impedance.id, x.gripper.id]} for r, x in wrong_in + acc_oos],
        "abstained_examples": [{"text": r.text, "style": r.style, "reason": x.reason} for r, x in ins if x.abstained],
    }


def evaluate(retriever: Retriever, rows, mode: str, styles) -> dict:
    results = [retriever.retrieve(r.text, mode=mode) for r in rows]
    pairs = list(zip(rows, results))
    out = {style: score([(r, x) for r, x in pairs if r.style == style]) for style in styles}
    out["all"] = score(pairs)
    return out


def style_table(res: dict, styles, title: str) -> str:
    out = [title, "",
           ("| style | mode | in-scope / out-of-scope | top-1 (no abstention) | answered correctly "
            "| abstained in-scope "
            "| accepted but wrong, in-scope (of accepted) "
            "| accepted but wrong, all (of accepted; one-sided 95 % bound) "
            "| out-of-scope rejected |"),
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for style in list(styles) + ["all"]:
        for mode in MODES:
            r = res[mode][style]
            out.append(f"| {style if mode == MODES[0] else ''} | {mode.replace('_', '-')} | {r['in_scope']} / "
                       f"{r['out_of_scope']} | {cell(r, 'top1')} | {cell(r, 'answered_correctly')} | "
                       f"{cell(r, 'abstained_in_scope')} | {cell(r, 'accepted_wrong_in_scope')} | "
                       f"{cell(r, 'accepted_wrong_all')}; {wrong_bound(r)} | {cell(r, 'oos_rejected')} |")
    a = res["two_stage"]["all"]
    kinds = ", ".join(f"{k} {rate(*c)}" for k, c in a["oos_rejected_by_kind_counts"].items())
    out.append(f"\nOut-of-scope rejected by kind (two-stage, all styles above): {kinds}.")
    out.append("\n" + paired_line(res))
    return "\n".join(out)


def paired_line(res: dict) -> str:
    """Two-stage against one-stage on the same in-scope queries (all styles): exact McNemar."""
    a, b = res["two_stage"]["all"].get("in_scope_flags"), res["one_stage"]["all"].get("in_scope_flags")
    if a is None or b is None:  # a report written before the flags were kept
        return "Two-stage vs one-stage, paired: not in this report."
    parts = []
    for key, name in (("top1", "top-1"), ("answered_correctly", "answered correctly")):
        m = mcnemar(a[key], b[key])
        parts.append(f"{name}: {m.only_a} only two-stage, {m.only_b} only one-stage, p = {m.p_value:.2g}")
    return "Two-stage vs one-stage, paired on the same in-scope queries (exact McNemar): " + "; ".join(parts) + "."


def goals_line(res: dict, title: str = "all held-out styles") -> str:
    """Each goal against the Wilson 95 % interval of its figure: "met" when the whole interval
    is on the goal's side, "MISSED" when the whole interval is on the other side, "within
    noise" otherwise."""
    a = res["two_stage"]["all"]
    checks = [("top-1", "top1", ">=", GOALS["top1"]),
              ("abstained in-scope", "abstained_in_scope", "<=", GOALS["abstained_in_scope"]),
              ("accepted but wrong (all, of accepted)", "accepted_wrong_all", "<=", GOALS["accepted_wrong"]),
              ("out-of-scope rejected", "oos_rejected", ">=", GOALS["oos_rejected"])]
    parts = []
    for name, key, op, goal in checks:
        k, n = a["counts"][key]
        parts.append(f"{name} {cell(a, key)} (goal {op} {pct(goal)}: {goal_verdict(k, n, op, goal)})")
    return f"Goals, two-stage, {title}: " + "; ".join(parts) + "."


def goal_verdict(k: int, n: int, op: str, goal: float) -> str:
    """"met", "MISSED" or "within noise" (the Wilson 95 % interval straddles the goal)."""
    if n == 0:
        return "no data"
    low, high = wilson(k, n)
    good, bad = (low >= goal, high < goal) if op == ">=" else (high <= goal, low > goal)
    return "met" if good else "MISSED" if bad else "within noise"


def protocol() -> str:
    return ("Protocol: whole phrasing styles are held out. Database aliases: " + ", ".join(ALIAS_STYLES)
            + f". Thresholds fitted on: {', '.join(CALIBRATION_STYLES)} ({CALIBRATION_SPLIT.name}). "
            f"Tested on: {', '.join(TEST_STYLES)} ({TEST_SPLIT.name}), seen by neither; and on a second set, "
            f"{', '.join(TEST2_STYLES)} ({TEST2_SPLIT.name}), written after the first had been evaluated once.")


# ------------------------------------------------------------------ 1b. how far thresholds can go

# Which phrasing sets the thresholds are refitted on, and which are then scored (all three
# sets' styles are disjoint from the databases' aliases).
CEILING_FOLDS = ((("calibration",), ("held_out", "held_out_2")),
                 (("calibration", "held_out"), ("held_out_2",)),
                 (("calibration", "held_out_2"), ("held_out",)),
                 (("calibration", "held_out", "held_out_2"), ("calibration", "held_out", "held_out_2")))


def threshold_ceiling(retriever: Retriever, sets: dict, folds=CEILING_FOLDS) -> list[dict]:
    """The calibration method (rag.calibration.calibrate, two-stage) refitted on other groups
    of phrasing sets, each scored (retrieval with those thresholds, `score`) on the sets it
    did not see; the last fold is fitted and scored on all of them at once (in-sample): the
    least abstention any four thresholds on these statistics reach at the calibration's
    bound on wrong answers. Each row keeps the calibrator's own in-sample counts
    (`calibration`)."""
    obs = {name: observe(retriever, rows, mode="two_stage") for name, rows in sets.items()}

    def scored_on(rows, thresholds: Thresholds) -> dict:
        results = retriever.retrieve_many([r.text for r in rows], mode="two_stage", thresholds=thresholds)
        return score(list(zip(rows, results)))

    out = []
    for fit, scored in folds:
        fitted = calibrate([o for name in fit for o in obs[name]])
        thresholds = {k: v for k, v in fitted.items() if k != "calibration"}
        t = Thresholds(**thresholds)
        in_sample = set(scored) == set(fit)
        out.append({"fitted_on": list(fit), "thresholds": thresholds, "calibration": fitted["calibration"],
                    "scored": {"all": scored_on([r for name in fit for r in sets[name]], t)} if in_sample
                    else {name: scored_on(sets[name], t) for name in scored}})
    return out


def ceiling_table(rows: list[dict]) -> str:
    out = ["Thresholds refitted on other phrasing sets (two-stage; the last row is in-sample on all three, "
           "an upper bound for this scorer)", "",
           ("| fitted on | fit: accepted wrong, one-sided 95 % bound | scored on | abstained in-scope "
            "| accepted but wrong, all (of accepted; one-sided 95 % bound) | out-of-scope rejected |"),
           "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        c = r["calibration"]
        fit = (f"{c['accepted_wrong']}/{c['accepted']}, <= {100 * c['accepted_wrong_upper_bound']:.1f} % "
               f"({'certified' if c['certified'] else 'not certified'})")
        for name, v in r["scored"].items():
            out.append(f"| {' + '.join(r['fitted_on'])} | {fit} "
                       f"| {name if name != 'all' else 'the same (in-sample)'} | "
                       f"{cell(v, 'abstained_in_scope')} | {cell(v, 'accepted_wrong_all')}; {wrong_bound(v)} | "
                       f"{cell(v, 'oos_rejected')} |")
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
    s_imp, s_grip = retriever._stages["impedance"], retriever._stages["gripper"]
    t_search = []
    for i in range(SEARCH_REPEATS):
        j = i % len(vec1)
        t0 = time.perf_counter()
        s_imp.search(vec1[j])  # fetch the rows, merge them per entry
        s_grip.search(vec2[j])
        t_search.append(time.perf_counter() - t0)
    # The closed label set of a VLM, precomputed (Retriever.warm): embeddings skipped only.
    vlm_labels = [e.label for e in retriever.impedance_db.entries]
    retriever.warm(vlm_labels)
    t_warm = []
    for i in range(SEARCH_REPEATS // 4):
        t0 = time.perf_counter()
        retriever.retrieve(vlm_labels[i % len(vlm_labels)])
        t_warm.append(time.perf_counter() - t0)
    return {
        "vectors": [s_imp.index.ntotal, s_grip.index.ntotal],
        "rows_fetched": [s_imp.k, s_grip.k],
        "two_stage_precomputed_ms": ms(t_warm),
        "search_both_stages_ms": ms(t_search),
        "embed_label_ms": ms(t_label),
        "embed_stage2_query_ms": ms(t_stage2),
        "two_stage_total_ms": ms(t_total),
        "label_chars_median": float(np.median([len(t) for t in labels])),
    }


def latency_table(lat: dict) -> str:
    rows = [
        (f"FAISS search + merge per entry after embedding, both stages "
         f"(flat, {lat['vectors'][0]} + {lat['vectors'][1]} "
         f"vectors, {lat['rows_fetched'][0]} + {lat['rows_fetched'][1]} rows fetched)", lat["search_both_stages_ms"],
         "<= 1 ms p99"),
        (f"embedding, a label (median {lat['label_chars_median']:.0f} chars)", lat["embed_label_ms"], "<= 10 ms p50"),
        ("embedding, a stage-2 query (label + description)", lat["embed_stage2_query_ms"], "-"),
        ("whole two-stage retrieval (2 embeddings + 2 searches)", lat["two_stage_total_ms"], "-"),
        ("whole two-stage retrieval of a precomputed VLM label (2 searches, margins, abstention)",
         lat["two_stage_precomputed_ms"], "-"),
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
    report = {"load_average_at_start": list(os.getloadavg()), "protocol": protocol()}
    tables = [protocol()]
    suites = (("held_out", TEST_SPLIT, TEST_STYLES, "Held-out styles (never seen by the databases or the calibration)"),
              ("held_out_2", TEST2_SPLIT, TEST2_STYLES,
               "Second held-out set (written after the first was evaluated; seen by neither)"),
              ("calibration", CALIBRATION_SPLIT, CALIBRATION_STYLES, "Calibration styles (thresholds fitted here)"),
              ("legacy", LEGACY_SPLIT, None, "Template generator's paraphrases (styles not held out; for comparison)"))
    phrasings = {key: load_paraphrases(path, styles=styles) for key, path, styles, _ in suites}
    for key, _, styles, title in suites:
        rows = phrasings[key]
        styles = styles or tuple(sorted({r.style for r in rows}))
        res = {mode: evaluate(retriever, rows, mode, styles) for mode in MODES}
        report[key] = res
        tables.append(style_table(res, styles, title))
        if key == "held_out":
            tables.append(goals_line(res))
            report["latency"] = latency(retriever, rows)
            tables.append(latency_table(report["latency"]))
        if key == "held_out_2":
            tables.append(goals_line(res, "second held-out set"))
            report["threshold_ceiling"] = threshold_ceiling(
                retriever, {k: phrasings[k] for k in ("calibration", "held_out", "held_out_2")})
            tables.append(ceiling_table(report["threshold_ceiling"]))
    if not args.skip_scale:
        report["scale"] = scale(args.scale_n)
        tables.append(scale_table(report["scale"]))
    report["thresholds"] = {m: vars(t) for m, t in retriever.thresholds.items()}
    report["load_average_at_end"] = list(os.getloadavg())
    tables.append(f"Machine: {os.cpu_count()} CPU cores, shared; 1-min load average "
                  f"{report['load_average_at_start'][0]:.2f} at start, {report['load_average_at_end'][0]:.2f} at end "
                  f"(p99 values include interference from other processes).")
    print("\n\n".join(tables))
    for key, mode in ((k, m) for k in ("held_out", "held_out_2") for m in MODES):
        r = report[key][mode]["all"]
        print(f"\n{key}, {mode}: accepted but wrong ({len(r['wrong_examples'])}):")
        for ex in r["wrong_examples"]:
            print(f"  [{ex['style']}] {ex['text']!r}: expected {ex['expected']}, got {ex['got']}")
        print(f"{key}, {mode}: abstained in-scope ({len(r['abstained_examples'])}):")
        for ex in r["abstained_examples"]:
            print(f"  [{ex['style']}] {ex['text']!r}: {ex['reason']}")
    if args.out:
        write_json(args.out, report)
        print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    from common.paths import check_checkout

    check_checkout(__file__)
    sys.exit(main())
