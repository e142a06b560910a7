#!/usr/bin/env python3
"""OWMM-Agent's single-step metrics of a Fetch agent on held-out decision datasets.

    python benchmarks/owmm_steps.py --data DIR [DIR ...] [--agent embedded[:WEIGHTS] | hf:DIR | openai:URL]
        [--limit N] [--perturb none|paraphrase|blank_frames|swap_frames|blank_ego] [--out out/owmm_steps.json]

DIR: datasets written by `app.py dataset fetch` (vlm/fetch/dataset.py), a split the agent
was not trained on (val or test). For every decision sample the agent gets the Observation
it would get at run time: the sample's Image-1..8 in its own frame order, the head view, the
instruction and the history (the sample's outcomes and summaries). The stored images are
160 x 120; they are upsampled to the head camera's 640 x 480 with PIL (nearest, an integer
factor of 4), so the agent runs its own downscale as at run time (for the embedded agent,
whose BOX downscale is the dataset's, it gets back exactly the stored pixels); the depth is
upsampled the same way. The reply is parsed with the strict parser (owmm_schema.parse_reply)
and scored against the gold fields (action, frame, box):

  decision accuracy   the decision is right (`decision_correct`): the reply parses, its action
                      is the gold action, and for search_scene_frame its frame is the gold
                      frame, for nav_to_point / pick / place its box has IoU >= 0.5 with the
                      gold box (OWMM-Agent's ego-centric decision accuracy)
  action accuracy     the reply parses and its action is the gold action
  frame retrieval     search_scene_frame samples: the reply is search_scene_frame with the gold frame
  affordance          box samples: 1 - |c_pred - c_gt| / (1000 sqrt 2) of the box centres
                      (0..1000 units), 0 when the action is wrong or the reply does not parse
  IoU                 box samples whose action is right: mean IoU of the predicted and gold box
  parse failures      replies the strict parser rejects
  ms per decision     median wall time of `decide` after the policy's `warm_up` if it has one
                      (the first decision of an episode encodes its scene frames; it is included)

Suites that try to break the agent (`--perturb NAME`; the gold stays the recorded one, so
a score that holds up under a perturbation that removes the information means the agent
answers from something else):

  none          the samples as recorded (default)
  paraphrase    the instruction rewritten with UNSEEN_TEMPLATES (phrasings no generator
                template uses, written for this benchmark) for the same object and receptacles
  blank_frames  the 8 scene frames replaced by uniform grey: frame retrieval should fall to
                chance (1/8) and nav_to_point boxes on a frame should fail
  swap_frames   the 8 scene frames of another home (the next episode in the shard)
  blank_ego     the head view (and its depth) replaced by uniform grey / no return: pick, place
                and nav boxes on the head view should fail

A sample the agent gave no reply to because its server did not answer within its retries
(common/http_retry.ServerUnavailable: an `openai:` agent) is not scored: it is kept in the
report's samples with `agent_unavailable` and counted apart (`agent_unavailable: n`), not in
any metric or in the wrong decisions.

Rows are grouped by the gold action (samples whose gold action is invalid are skipped and
counted). Prints a Markdown table with the paper's OWMM-VLM-38B figures as a reference line and
a line that sorts the wrong decisions by kind, and writes a JSON report (the metrics, the
wrong-decision counts and one record per sample).
"""
from __future__ import annotations

import argparse
import sys
import time
from collections import Counter

import numpy as np

from common.jsonio import write_json
from common.paths import REPO as ROOT
from vlm.fetch.metrics import IOU_THRESHOLD, affordance, decision_correct, iou  # noqa: F401 (re-exported)

ACTIONS = ("search_scene_frame", "nav_to_point", "pick", "place")
BOX_ACTIONS = ACTIONS[1:]
CAMERA_SIZE = (640, 480)  # the head camera (W, H): scenarios/fetch/schema.py
# OWMM-VLM-38B in the OWMM-Agent paper (Chen et al., 2025): ego-centric decision accuracy,
# frame retrieval accuracy, affordance grounding (object = pick, receptacle = place, nav).
REFERENCE = {"name": "OWMM-VLM-38B (paper)", "decision_accuracy": 0.9785, "frame_accuracy": 0.8754,
             "affordance": {"pick": 0.97, "place": 0.94, "nav_to_point": 0.88}}


# -- scoring: vlm/fetch/metrics.py (shared with train-agent's held-out check) -----------------


def score_sample(reply, gold: dict) -> dict:
    """One sample's record: what the reply was and every per-sample score."""
    from vlm.fetch.owmm_schema import parse_reply

    p = parse_reply(reply)
    action = p.action if p.ok else None
    rec = {"gold_action": gold["action"], "action": action, "parse_error": None if p.ok else p.kind,
           "action_ok": action == gold["action"], "correct": decision_correct(p, gold)}
    if gold["action"] == "search_scene_frame":
        rec["frame"] = p.frame if p.ok else None
        rec["gold_frame"] = int(gold.get("frame") or 0)
        rec["frame_ok"] = rec["correct"]
    else:
        box = p.box if p.ok else None
        rec["box"] = list(box) if box is not None else None
        rec["gold_box"] = gold.get("box")
        rec["affordance"] = affordance(action, box, gold["action"], gold.get("box"))
        rec["iou"] = iou(box, gold.get("box")) if rec["action_ok"] else None
    return rec


def summarize(records: list[dict]) -> dict:
    """The metrics of a group of sample records (see the module docstring); None where the
    group has no sample the metric is defined on."""
    def mean(vals):
        vals = [float(v) for v in vals]
        return float(np.mean(vals)) if vals else None

    search = [r for r in records if r["gold_action"] == "search_scene_frame"]
    box = [r for r in records if r["gold_action"] in BOX_ACTIONS]
    ious = [r["iou"] for r in box if r["iou"] is not None]
    ms = [r["ms"] for r in records if r.get("ms") is not None]
    return {"n": len(records), "decision_accuracy": mean(r["correct"] for r in records),
            "action_accuracy": mean(r["action_ok"] for r in records),
            "frame_accuracy": mean(r["frame_ok"] for r in search), "n_search": len(search),
            "affordance": mean(r["affordance"] for r in box), "n_box": len(box),
            "iou": mean(ious), "iou50": mean(v >= IOU_THRESHOLD for v in ious), "n_iou": len(ious),
            "parse_failure_rate": mean(r["parse_error"] is not None for r in records),
            "ms_median": float(np.median(ms)) if ms else None,
            "ms_p90": float(np.percentile(ms, 90)) if ms else None}


def wrong_decisions(records: list[dict]) -> dict:
    """What the wrong decisions were: counts of unparsed replies, wrong actions (gold -> reply,
    and how many at an episode's first step), wrong frames and boxes with IoU < IOU_THRESHOLD."""
    wrong = [r for r in records if not r["correct"]]
    wrong_action = [r for r in wrong if r["parse_error"] is None and not r["action_ok"]]
    actions = Counter(f"{r['gold_action']} -> {r['action']}" for r in wrong_action)
    return {"n": len(wrong), "parse_failures": sum(r["parse_error"] is not None for r in wrong),
            "wrong_action": dict(actions),
            "wrong_action_first_step": sum(r.get("step") == 1 for r in wrong_action),
            "wrong_frame": sum(r["action_ok"] and r["gold_action"] == "search_scene_frame" for r in wrong),
            "box_below_threshold": sum(r["action_ok"] and r["gold_action"] in BOX_ACTIONS for r in wrong)}


def wrong_line(w: dict) -> str:
    actions = ", ".join(f"{k} {n}" for k, n in sorted(w["wrong_action"].items())) or "none"
    return (f"wrong decisions: {w['n']} (unparsed {w['parse_failures']}; wrong action: {actions}, of them at step 1: "
            f"{w['wrong_action_first_step']}; wrong frame {w['wrong_frame']}; box IoU < {IOU_THRESHOLD} "
            f"{w['box_below_threshold']})")


# -- suites that try to break the agent ----------------------------------------------------------
# Instruction phrasings that no template of scenarios/fetch/homes.py uses (written for this
# benchmark; never trained on). {object}, {receptacle}, {goal} as in the generator.
UNSEEN_TEMPLATES = (
    "Bring the {object} sitting on the {receptacle} to the {goal}, please.",
    "The {goal} needs the {object}; it is currently on the {receptacle}.",
    "Find the {object} (it's on the {receptacle}) and drop it off at the {goal}.",
    "Fetch me the {object} that's lying on the {receptacle} and put it onto the {goal}.",
    "From the {receptacle}, transfer the {object} to the {goal}.",
    "Put the {object} on the {goal}. You'll find it on the {receptacle}.",
)
PERTURBATIONS = ("none", "paraphrase", "blank_frames", "swap_frames", "blank_ego")
GREY = 128


def perturb_inputs(name: str, shard, i: int, images: np.ndarray, depth: np.ndarray, instruction: str):
    """(images (9, H, W, 3), depth, instruction) of sample i under the perturbation `name`."""
    if name == "none":
        return images, depth, instruction
    if name == "paraphrase":
        from vlm.fetch.embedded_agent import FALLBACK_NAMES, parse_instruction

        names = parse_instruction(instruction)  # the generator's own phrasing always parses
        if names == FALLBACK_NAMES:
            raise ValueError(f"sample {i}: instruction {instruction!r} is not in a generator phrasing")
        s = shard.samples[i]
        k = int(np.random.default_rng([int(s.get("seed", 0)), int(s.get("step", 0))]).integers(len(UNSEEN_TEMPLATES)))
        return images, depth, UNSEEN_TEMPLATES[k].format(**names)
    images = images.copy()
    if name == "blank_frames":
        images[:-1] = GREY
    elif name == "swap_frames":
        n_ep = len(shard.episodes)
        if n_ep < 2:
            raise ValueError("swap_frames needs shards of at least 2 episodes")
        other = (int(shard.episode[i]) + 1) % n_ep
        images[:-1] = shard.frames[other][shard.perm[i].astype(int)]
    elif name == "blank_ego":
        images[-1] = GREY
        depth = np.full_like(depth, np.inf)
    else:
        raise ValueError(f"unknown perturbation {name!r}; expected one of {', '.join(PERTURBATIONS)}")
    return images, depth, instruction


# -- observations --------------------------------------------------------------------------------
def upsample(a: np.ndarray, size: tuple[int, int] = CAMERA_SIZE) -> np.ndarray:
    """An RGB (H, W, 3) uint8 or a depth (H, W) image at size (W, H), by PIL's nearest filter."""
    from PIL import Image

    a = np.asarray(a)
    if a.ndim == 2:
        return np.asarray(Image.fromarray(a.astype(np.float32), mode="F").resize(size, Image.NEAREST))
    return np.asarray(Image.fromarray(np.ascontiguousarray(a, np.uint8)).resize(size, Image.NEAREST))


def sample_observation(shard, i: int, perturb: str = "none"):
    """The Observation of sample i of a dataset shard, as the agent gets it at run time
    (under the perturbation `perturb`, PERTURBATIONS)."""
    from vlm.fetch.observation import FrameView, make_observation

    s = shard.samples[i]
    images, depth, instruction = perturb_inputs(perturb, shard, i, shard.images(i),
                                                np.asarray(shard.ego_depth[i], np.float32), s.get("instruction", ""))
    return make_observation(step=int(s.get("step", 1)), instruction=instruction,
                            frames=[FrameView(index=k + 1, rgb=upsample(f)) for k, f in enumerate(images[:-1])],
                            rgb=upsample(images[-1]), depth=upsample(depth),
                            outcomes=s.get("outcomes", ()), summaries=s.get("summaries", ()))


def run(dirs, policy, limit: int | None = None, perturb: str = "none") -> tuple[list[dict], int]:
    """(records, skipped): the policy on every sample of the datasets (at most `limit`);
    a sample whose server did not answer is a record with `agent_unavailable` only."""
    from common.http_retry import ServerUnavailable
    from vlm.fetch.dataset import iter_shards

    records, skipped = [], 0
    for d in dirs:
        for shard in iter_shards(d):
            for i, s in enumerate(shard.samples):
                if limit is not None and len(records) >= limit:
                    return records, skipped
                if s.get("action") not in ACTIONS:  # the expert's own reply was invalid
                    skipped += 1
                    continue
                obs = sample_observation(shard, i, perturb)
                t0 = time.perf_counter()
                try:
                    reply = policy.decide(obs)
                except ServerUnavailable as e:  # as at run time: no reply, not a decision
                    records.append({"gold_action": s["action"], "agent_unavailable": str(e),
                                    "seed": s.get("seed"), "step": s.get("step")})
                    continue
                except Exception as e:  # noqa: BLE001 - as at run time: an invalid reply
                    reply = f"<policy error: {type(e).__name__}: {e}>"
                ms = 1e3 * (time.perf_counter() - t0)
                rec = score_sample(reply, s)
                rec.update(seed=s.get("seed"), step=s.get("step"), ms=ms)
                records.append(rec)
    return records, skipped


# -- report --------------------------------------------------------------------------------------
def _pct(v):
    return "n/a" if v is None else f"{100 * v:.1f} %"


def _rate(m: dict, key: str, n_key: str) -> str:
    """A rate of `summarize` as k/n with its Wilson 95 % interval (k recovered from the mean
    and its count m[n_key]; the bare percentage when the count is not in the report)."""
    from common.stats import rate

    v, n = m.get(key), m.get(n_key)
    if v is None or n is None:
        return _pct(v)
    return rate(round(v * n), n)


def _num(v, digits=3):
    return "n/a" if v is None else f"{v:.{digits}f}"


def table(metrics: dict) -> str:
    head = ("| gold action | n | decision | action | frame retrieval | affordance | IoU (action right) "
            "| IoU >= 0.5 | parse failures | ms / decision (median) |")
    lines = [head, "| --- " * 10 + "|"]
    for name in (*ACTIONS, "all"):
        m = metrics[name]
        lines.append(f"| {name} | {m['n']} | {_rate(m, 'decision_accuracy', 'n')} | {_rate(m, 'action_accuracy', 'n')} "
                     f"| {_rate(m, 'frame_accuracy', 'n_search')} | {_num(m['affordance'])} | {_num(m['iou'])} "
                     f"| {_rate(m, 'iou50', 'n_iou')} | {_rate(m, 'parse_failure_rate', 'n')} "
                     f"| {_num(m['ms_median'], 1)} |")
    a = REFERENCE["affordance"]
    lines.append(f"| {REFERENCE['name']} | | {100 * REFERENCE['decision_accuracy']:.2f} % | | "
                 f"{100 * REFERENCE['frame_accuracy']:.2f} % | pick {a['pick']:.2f}, place {a['place']:.2f}, "
                 f"nav {a['nav_to_point']:.2f} | | | | |")
    return "\n".join(lines)


def main(argv=None, *, policy=None) -> int:
    """The command; `policy` (an object with `decide`) replaces the one --agent names (tests)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", nargs="+", required=True, metavar="DIR",
                    help="held-out datasets of `app.py dataset fetch`")
    ap.add_argument("--agent", default="embedded", help="the agent spec (default %(default)s)")
    ap.add_argument("--limit", type=int, default=None, help="score at most this many samples")
    ap.add_argument("--perturb", default="none", choices=PERTURBATIONS,
                    help="a suite that tries to break the agent (see the module docstring)")
    ap.add_argument("--out", default=str(ROOT / "out" / "owmm_steps.json"), metavar="FILE.json")
    args = ap.parse_args(argv)
    if args.limit is not None and args.limit < 1:
        ap.error("--limit must be >= 1")

    from vlm.fetch.agents import agent_name, make_policy
    from vlm.fetch.dataset import read_manifest

    manifests = [dict(read_manifest(d), dir=str(d)) for d in args.data]  # fails early on a bad directory
    if policy is None:
        policy = make_policy(args.agent)
        if policy == "expert":
            ap.error("--agent expert: the expert needs the simulator's ground truth; name a learned or external agent")
    if hasattr(policy, "warm_up"):  # load what the first decision would (embedded agent: MiniLM)
        policy.warm_up()
    t0 = time.perf_counter()
    samples, skipped = run(args.data, policy, args.limit, args.perturb)
    wall = time.perf_counter() - t0
    records = [r for r in samples if not r.get("agent_unavailable")]  # the scored ones
    unavailable = len(samples) - len(records)
    metrics = {a: summarize([r for r in records if r["gold_action"] == a]) for a in ACTIONS}
    metrics["all"] = summarize(records)
    md = table(metrics)
    wrong = wrong_decisions(records)
    report = {"agent": agent_name(policy), "agent_spec": args.agent,
              "data": [{k: m.get(k) for k in ("dir", "split", "episodes", "decisions", "generator")}
                       for m in manifests],
              "limit": args.limit, "perturb": args.perturb, "skipped_invalid_gold": skipped,
              "iou_threshold": IOU_THRESHOLD,
              "camera_size": list(CAMERA_SIZE), "wall_seconds": round(wall, 2), "metrics": metrics,
              "reference": REFERENCE, "table": md, "wrong_decisions": wrong, "agent_unavailable": unavailable,
              "samples": samples}
    out = write_json(args.out, report, indent=1)
    print(md)
    print(wrong_line(wrong))
    if unavailable:
        print(f"agent_unavailable: {unavailable} samples (the server did not answer; not scored)")
    print(f"{len(records)} samples ({skipped} skipped: invalid gold action) in {wall:.1f} s; wrote {out}")
    return 0


if __name__ == "__main__":
    from common.paths import check_checkout

    check_checkout(__file__)
    sys.exit(main())
