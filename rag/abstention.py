"""Abstention: when retrieval refuses to answer. The thresholds (Thresholds), the modes they
are calibrated for, and the reader of the calibrated values (rag/thresholds.py, written by
`python -m rag.calibration --write`), which warns when the databases' indexed text or the
calibration split changed since. rag/retrieval.py applies them; rag/calibration.py fits them.
"""
from __future__ import annotations

import hashlib
import logging
import math
from dataclasses import dataclass
from pathlib import Path

from rag.schema import ALIAS_STYLES, REPO_ROOT, Database

log = logging.getLogger(__name__)

MODES = ("two_stage", "one_stage")

# The phrasing protocol (tests/data/README.md): whole styles are held out.
# The databases' aliases are written in rag.schema.ALIAS_STYLES (paper, terse, synonym);
# the thresholds are fitted on CALIBRATION_STYLES only; retrieval is tested on
# TEST_STYLES, which neither the databases nor the calibration ever saw.
CALIBRATION_STYLES = ("instruction", "question")
TEST_STYLES = ("descriptive", "free", "engineer")
# A second held-out set, written after TEST_STYLES had been evaluated once and before any
# scorer was tried against them (tests/data/README.md): transcribed speech and requests that
# state the wanted end state instead of the action.
TEST2_STYLES = ("spoken", "goal")
_STYLE_SETS = (tuple(ALIAS_STYLES), CALIBRATION_STYLES, TEST_STYLES, TEST2_STYLES)
assert all(not set(a) & set(b) for i, a in enumerate(_STYLE_SETS) for b in _STYLE_SETS[i + 1:]), \
    "phrasing styles must be disjoint"
CALIBRATION_SPLIT = REPO_ROOT / "tests" / "data" / "retrieval_phrasings_calib.jsonl"


@dataclass(frozen=True, kw_only=True)
class Thresholds:
    """Accept a result only if each stage's top-1 cosine and margins reach these. The
    defaults accept everything (no abstention; the near-miss margin is negative when a near
    miss beats every entry)."""

    # Stage 1: top-1 cosine (rejects out-of-scope labels), top-1/top-2 entry margin
    # (ambiguity between tasks) and the margin over the best near miss (requests that look
    # like a task but are not it).
    impedance_min_score: float = -1.0
    impedance_min_margin: float = 0.0
    impedance_min_near_miss_margin: float = -math.inf
    # Stage 2: top-1/top-2 margin of the gripper search.
    gripper_min_margin: float = 0.0

    def reasons(self, impedance, gripper) -> list[str]:
        """Why the result should abstain (the two stages' rag.retrieval.StageResult); empty
        when it is accepted."""
        out = []
        if impedance.score < self.impedance_min_score:
            out.append(f"impedance score {impedance.score:.3f} < {self.impedance_min_score:.3f}")
        if impedance.margin < self.impedance_min_margin:
            out.append(f"impedance margin {impedance.margin:.3f} < {self.impedance_min_margin:.3f}")
        if impedance.near_miss_margin < self.impedance_min_near_miss_margin:
            near = impedance.near_miss
            out.append(f"impedance margin over the near miss {near.via!r} (of {near.id}) "
                       f"{impedance.near_miss_margin:.3f} < {self.impedance_min_near_miss_margin:.3f}")
        if gripper.margin < self.gripper_min_margin:
            out.append(f"gripper margin {gripper.margin:.3f} < {self.gripper_min_margin:.3f}")
        return out


NO_ABSTENTION = Thresholds()


def fingerprints(*, impedance: Database, gripper: Database, split: Path = CALIBRATION_SPLIT) -> dict:
    from rag.embedder import MODEL_NAME

    return {
        "impedance_text": impedance.text_fingerprint(),
        "gripper_text": gripper.text_fingerprint(),
        "calibration_split": hashlib.sha256(Path(split).read_bytes()).hexdigest(),
        "model": MODEL_NAME,
    }


def load_thresholds(*, impedance: Database, gripper: Database) -> dict:
    """The stored thresholds, {mode: Thresholds}; logs a warning if they were computed from
    other database text or another calibration split (run `python -m rag.calibration --write`)."""
    try:
        from rag.thresholds import CALIBRATION
    except ImportError:
        log.warning("rag/thresholds.py missing: retrieval will not abstain; run `python -m rag.calibration --write`")
        return {m: NO_ABSTENTION for m in MODES}
    stored = CALIBRATION["fingerprints"]
    try:
        current = fingerprints(impedance=impedance, gripper=gripper)
    except OSError:  # calibration split not shipped: nothing to compare with
        current = {}
    changed = sorted(k for k, v in current.items() if stored.get(k) != v)
    if changed:
        log.warning("abstention thresholds were calibrated for other %s; run `python -m rag.calibration --write`",
                    ", ".join(changed))
    return {
        m: Thresholds(impedance_min_score=t["impedance_min_score"], impedance_min_margin=t["impedance_min_margin"],
                      impedance_min_near_miss_margin=t.get("impedance_min_near_miss_margin", -math.inf),
                      gripper_min_margin=t["gripper_min_margin"])
        for m, t in CALIBRATION["modes"].items()
    }
