"""Scores of one Fetch agent decision against the gold sample (OWMM-Agent's metrics): box IoU,
the affordance score and whether the decision is right. Used by benchmarks/owmm_steps.py and
train-agent's held-out check (vlm/fetch/train_agent.py).
"""
from __future__ import annotations

import math

IOU_THRESHOLD = 0.5


def iou(a, b) -> float:
    """Intersection over union of two boxes (x1, y1, x2, y2); 0 when either is missing or the
    union is empty."""
    if a is None or b is None:
        return 0.0
    a, b = [float(v) for v in a], [float(v) for v in b]
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    union = max(0.0, a[2] - a[0]) * max(0.0, a[3] - a[1]) + max(0.0, b[2] - b[0]) * max(0.0, b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def affordance(pred_action, pred_box, gold_action, gold_box) -> float:
    """OWMM-Agent's affordance score: 1 - |c_pred - c_gt| / (1000 sqrt 2), the distance of the
    box centres in 0..1000 units over the image diagonal; 0 when the actions differ or either
    box is missing. 1 for the same centre, 0 for centres at opposite corners."""
    if pred_action != gold_action or pred_box is None or gold_box is None:
        return 0.0
    cp = ((pred_box[0] + pred_box[2]) / 2, (pred_box[1] + pred_box[3]) / 2)
    cg = ((gold_box[0] + gold_box[2]) / 2, (gold_box[1] + gold_box[3]) / 2)
    return max(0.0, 1.0 - math.hypot(cp[0] - cg[0], cp[1] - cg[1]) / (1000.0 * math.sqrt(2.0)))


def decision_correct(parsed, gold: dict) -> bool:
    """Whether a parsed reply (owmm_schema.ParsedAction or ParseError) is the right decision for
    the gold sample (fields action, frame, box): it parses, the action is the gold action, and
    for search_scene_frame the frame is the gold frame, for a box action the box has
    IoU >= IOU_THRESHOLD with the gold box."""
    if not parsed.ok or parsed.action != gold.get("action"):
        return False
    if parsed.action == "search_scene_frame":
        return parsed.frame == int(gold.get("frame") or 0)
    return iou(parsed.box, gold.get("box")) >= IOU_THRESHOLD
