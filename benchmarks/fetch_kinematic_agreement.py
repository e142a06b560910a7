#!/usr/bin/env python3
"""The kinematic expert (diagrams/fetch/kinematic_episode.py) against the physics expert
(diagrams/fetch/run.run_episode): on each seed both run the scripted expert, and the table
compares their decisions step by step up to the first different action: the action
sequences, the frame ids of the searches, the IoU of the boxes, and the image a box refers
to. Long: about one minute of physics per episode on one core.

    python benchmarks/fetch_kinematic_agreement.py --seeds 0 1 2 3 4 [--out out/kinematic_validation]
    python benchmarks/fetch_kinematic_agreement.py --table-only   # the table of the rows written before

Rows (one JSON line per seed) are appended to OUT/rows.jsonl as they finish.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from common.jsonio import append_jsonl
from common.paths import REPO


def _step(parsed, ref) -> dict:
    ok = parsed is not None and parsed.ok
    return {"action": parsed.action if ok else "invalid", "frame": parsed.frame if ok else None,
            "box": list(parsed.box) if ok and parsed.box is not None else None, "ref": int(ref)}


def run_seed(seed: int, scenario) -> dict:
    from diagrams.fetch.kinematic_episode import run_kinematic_episode
    from diagrams.fetch.run import run_episode
    from scenarios.fetch.homes import make_episode

    episode = make_episode(seed)
    c = time.process_time()
    kin = run_kinematic_episode(episode=episode, scenario=scenario)
    kin_cpu = time.process_time() - c
    physics = []
    c = time.process_time()
    summary = run_episode(episode=episode, scenario=scenario,
                          on_decision=lambda obs, a: physics.append(
                              dict(_step(a.parsed, obs.status.reference_frame), reply=a.reply)))
    return {"seed": seed,
            "kinematic": {"completed": kin.completed, "reason": kin.reason, "cpu": kin_cpu,
                          "steps": [dict(_step(d.parsed, d.box_image), reply=d.reply, outcome=d.status_after.outcome)
                                    for d in kin.decisions]},
            "physics": {"strict": summary["success_strict"], "history": summary["history"],
                        "cpu": time.process_time() - c, "steps": physics}}


def iou(a, b) -> float:
    w = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    h = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - w * h
    return w * h / union if union > 0 else 0.0


def table(rows: list[dict]) -> str:
    from common.stats import rate

    lines = ["| seed | kinematic | physics | decisions (kin / phys) | agreement | CPU s (kin / phys) |",
             "| --- | --- | --- | --- | --- | --- |"]
    same_seq = compared = same = frames = frames_same = refs = refs_same = 0
    boxes: dict[str, list[float]] = {}
    for r in rows:
        k, p = r["kinematic"]["steps"], r["physics"]["steps"]
        diverge = None
        for i in range(min(len(k), len(p))):
            compared += 1
            if k[i]["action"] != p[i]["action"]:
                diverge = i + 1
                break
            same += 1
            if k[i]["action"] == "search_scene_frame":
                frames += 1
                frames_same += k[i]["frame"] == p[i]["frame"]
            if k[i]["box"] and p[i]["box"]:
                boxes.setdefault(k[i]["action"], []).append(iou(k[i]["box"], p[i]["box"]))
                refs += 1
                phys_ref = p[i]["ref"] if k[i]["action"] == "nav_to_point" else 0
                refs_same += k[i]["ref"] == phys_ref
        equal = [s["action"] for s in k] == [s["action"] for s in p]
        same_seq += equal
        lines.append(f"| {r['seed']} | {'completed' if r['kinematic']['completed'] else r['kinematic']['reason']} | "
                     f"{'strict success' if r['physics']['strict'] else 'failed'} | {len(k)} / {len(p)} | "
                     f"{'same actions' if equal else f'first different action at step {diverge}'} | "
                     f"{r['kinematic']['cpu']:.1f} / {r['physics']['cpu']:.1f} |")
    all_boxes = [v for vs in boxes.values() for v in vs]
    lines.append("")
    lines.append(f"{len(rows)} episodes: {rate(same_seq, len(rows))} with the same action sequence; up to the first "
                 f"different action {rate(same, compared)} steps agree; search frame ids {rate(frames_same, frames)}; "
                 f"box image {rate(refs_same, refs)} (Wilson 95 % intervals); "
                 f"box IoU mean {sum(all_boxes) / max(1, len(all_boxes)):.3f}")
    for action, vs in sorted(boxes.items()):
        lines.append(f"  {action}: {len(vs)} boxes, IoU mean {sum(vs) / len(vs):.3f}, min {min(vs):.3f}")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2, 3, 4], help="episode seeds (default train 0..4)")
    ap.add_argument("--out", default=str(REPO / "out" / "kinematic_validation"))
    ap.add_argument("--table-only", action="store_true", help="print the table of OUT/rows.jsonl, run nothing")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows_file = out / "rows.jsonl"
    if not args.table_only:
        from scenarios.fetch.schema import load_scenario, scenario_path

        scenario = load_scenario(scenario_path("pick_place"), overrides={"agent": "expert"})
        for seed in args.seeds:
            row = run_seed(seed, scenario)
            with open(rows_file, "a") as fh:
                append_jsonl(fh, row)
            print(f"seed {seed}: done", flush=True)
    rows = [json.loads(line) for line in rows_file.read_text().splitlines() if line.strip()]
    text = table(rows)
    (out / "table.md").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    from common.paths import check_checkout

    check_checkout(__file__)
    raise SystemExit(main())
