"""Two-stage retrieval of validated parameters, as HumanoidVLM (seed 000, section 2), with a
calibrated abstention the paper does not have.

Stage 1: the task label -> the impedance entry (nearest by cosine over label + description).
Stage 2: label + the retrieved entry's description -> the gripper entry. The one-stage mode
(label -> gripper directly) exists for the ablation.

Every result carries the ids, cosine scores and top-1/top-2 margins of both stages. When
the stage-1 top-1 score, the stage-1 margin or the stage-2 margin is below its calibrated
threshold (rag/calibration.py, stored in rag/thresholds.py), the result abstains: `fallback_parameters` gives the most compliant validated gains of the
database on both arms and both grippers open, and the abstention is logged.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from functools import lru_cache
from typing import Mapping

import numpy as np

from common.envelope import GRIPPER_OPEN
from common.errors import UserError
from common.types import ARMS, ArmParameters, ControlParameters
from rag.abstention import MODES, Thresholds, load_thresholds
from rag.embedder import MAX_QUERY_CHARS, Embedder
from rag.index import IndexConfig, VectorIndex
from rag.schema import (
    Database,
    FallbackGains,
    GripperEntry,
    ImpedanceEntry,
    load_gripper,
    load_impedance,
    most_compliant,
)

log = logging.getLogger(__name__)

# Hits kept per stage in a result (for logs and the benchmark); 2 are needed for the margin.
TOP_K = 3


class QueryError(UserError):
    """The query text is unusable (empty, too long, not text)."""


def clean_query(text) -> str:
    """The query with whitespace collapsed; QueryError if it is empty or longer than
    MAX_QUERY_CHARS (one line, never a traceback)."""
    if not isinstance(text, str):
        raise QueryError(f"query must be text, got {type(text).__name__}")
    q = " ".join(text.split())
    if not q:
        raise QueryError("empty query: give a task label, e.g. \"wipe the table with a sponge\"")
    if len(q) > MAX_QUERY_CHARS:
        raise QueryError(f"query is {len(q)} characters; at most {MAX_QUERY_CHARS} (a task label, not a document)")
    return q




@dataclass(frozen=True, kw_only=True)
class Hit:
    id: str
    score: float


@dataclass(frozen=True, kw_only=True)
class StageResult:
    """The nearest entries of one stage, best first."""

    query: str
    hits: tuple[Hit, ...]

    @property
    def top(self) -> Hit:
        return self.hits[0]

    @property
    def score(self) -> float:
        return self.hits[0].score

    @property
    def margin(self) -> float:
        """top-1 minus top-2 cosine; with a single entry, top-1 minus 0 (an orthogonal rival)."""
        return self.hits[0].score - (self.hits[1].score if len(self.hits) > 1 else 0.0)


@dataclass(frozen=True, kw_only=True)
class RetrievalResult:
    query: str
    mode: str
    impedance_stage: StageResult
    gripper_stage: StageResult
    # The selected entries; None when abstained.
    impedance: ImpedanceEntry | None
    gripper: GripperEntry | None
    abstained: bool
    # Why it abstained ("" when accepted).
    reason: str = ""
    # Wall times: embedding (both stages), index search (both stages), total.
    embed_ms: float = 0.0
    search_ms: float = 0.0
    latency_ms: float = 0.0

    @property
    def margin(self) -> float:
        """The stage-1 top-1/top-2 margin (the one ControlParameters and the CLI report)."""
        return self.impedance_stage.margin


@dataclass(frozen=True, kw_only=True)
class _StageIndex:
    database: Database
    index: VectorIndex

    def search(self, vectors: np.ndarray, k: int) -> list[tuple[Hit, ...]]:
        scores, ids = self.index.search(vectors, k)
        ids_by_pos = self.database.ids()
        return [
            tuple(Hit(id=ids_by_pos[int(i)], score=float(s)) for s, i in zip(srow, irow) if i >= 0)
            for srow, irow in zip(scores, ids)
        ]


class Retriever:
    """Both databases embedded and indexed at construction; `retrieve` answers one query.

    The embedder (model) and the indexes are members; results are small frozen values."""

    def __init__(self, *, impedance: Database, gripper: Database, embedder: Embedder | None = None,
                 index_config: IndexConfig = IndexConfig(),
                 thresholds: Thresholds | Mapping[str, Thresholds] | None = None):
        """`thresholds`: one Thresholds for every mode, a mapping mode -> Thresholds, or None
        for the calibrated ones of rag/thresholds.py."""
        self.embedder = embedder if embedder is not None else Embedder()
        self.impedance_db = impedance
        self.gripper_db = gripper
        self.index_config = index_config
        self.fallback_gains: FallbackGains = most_compliant(impedance)
        if thresholds is None:
            thresholds = load_thresholds(impedance=impedance, gripper=gripper)
        elif isinstance(thresholds, Thresholds):
            thresholds = {m: thresholds for m in MODES}
        self.thresholds: dict[str, Thresholds] = dict(thresholds)
        t0 = time.perf_counter()
        self._stages = {}
        for name, db in (("impedance", impedance), ("gripper", gripper)):
            vectors = self.embedder.encode([e.index_text for e in db.entries])
            self._stages[name] = _StageIndex(database=db, index=VectorIndex(vectors=vectors, config=index_config))
        log.debug("indexed %d impedance + %d gripper entries (%s) in %.0f ms", len(impedance), len(gripper),
                  index_config.kind, 1e3 * (time.perf_counter() - t0))
        # The first single-query forward pass is several times slower than the rest (lazy
        # kernel set-up); pay it here so latency_ms and the first event see steady state.
        self.embedder.encode_one(impedance.entries[0].label)

    # ------------------------------------------------------------------ queries

    @staticmethod
    def stage2_query(label: str, entry: ImpedanceEntry) -> str:
        """The paper's second query: the VLM label concatenated with the scenario text."""
        return f"{label}. {entry.description}"

    def retrieve(self, text: str, *, mode: str = "two_stage", thresholds: Thresholds | None = None) -> RetrievalResult:
        """Raises QueryError (a UserError) for an unusable query; otherwise returns a result,
        abstained or not. Abstentions are logged at WARNING."""
        if mode not in MODES:
            raise UserError(f"retrieval mode {mode!r} not one of {', '.join(MODES)}")
        label = clean_query(text)
        thresholds = self.thresholds[mode] if thresholds is None else thresholds
        t0 = time.perf_counter()
        q1 = self.embedder.encode_one(label)
        t1 = time.perf_counter()
        imp_hits = self._stages["impedance"].search(q1, TOP_K)[0]
        t2 = time.perf_counter()
        impedance_stage = StageResult(query=label, hits=imp_hits)
        nearest = self.impedance_db.get(impedance_stage.top.id)
        if mode == "two_stage":
            query2 = self.stage2_query(label, nearest)
            q2 = self.embedder.encode_one(query2)
        else:
            query2, q2 = label, q1
        t3 = time.perf_counter()
        grip_hits = self._stages["gripper"].search(q2, TOP_K)[0]
        t4 = time.perf_counter()
        gripper_stage = StageResult(query=query2, hits=grip_hits)
        reasons = thresholds.reasons(impedance_stage, gripper_stage)
        abstained = bool(reasons)
        result = RetrievalResult(
            query=label, mode=mode, impedance_stage=impedance_stage, gripper_stage=gripper_stage,
            impedance=None if abstained else nearest,
            gripper=None if abstained else self.gripper_db.get(gripper_stage.top.id),
            abstained=abstained, reason="; ".join(reasons),
            embed_ms=1e3 * ((t1 - t0) + (t3 - t2)), search_ms=1e3 * ((t2 - t1) + (t4 - t3)),
            latency_ms=1e3 * (t4 - t0),
        )
        if abstained:
            log.warning("retrieval abstained for %r (nearest %s / %s): %s; using the safe fallback",
                        label, impedance_stage.top.id, gripper_stage.top.id, result.reason)
        return result

    def retrieve_many(self, texts: list[str], *, mode: str = "two_stage",
                      thresholds: Thresholds | None = None) -> list[RetrievalResult]:
        """`retrieve` for many queries with batched embedding (for evaluation: scores equal
        the one-query ones up to float rounding, ~1e-6). Latencies are the batch's per
        query. Abstentions are logged at DEBUG only."""
        if mode not in MODES:
            raise UserError(f"retrieval mode {mode!r} not one of {', '.join(MODES)}")
        labels = [clean_query(t) for t in texts]
        if not labels:
            return []
        thresholds = self.thresholds[mode] if thresholds is None else thresholds
        t0 = time.perf_counter()
        q1 = self.embedder.encode(labels)
        imp = self._stages["impedance"].search(q1, TOP_K)
        nearest = [self.impedance_db.get(h[0].id) for h in imp]
        if mode == "two_stage":
            queries2 = [self.stage2_query(lab, e) for lab, e in zip(labels, nearest)]
            q2 = self.embedder.encode(queries2)
        else:
            queries2, q2 = labels, q1
        grip = self._stages["gripper"].search(q2, TOP_K)
        per_query_ms = 1e3 * (time.perf_counter() - t0) / len(labels)
        out = []
        for label, query2, ih, gh, entry in zip(labels, queries2, imp, grip, nearest):
            s1, s2 = StageResult(query=label, hits=ih), StageResult(query=query2, hits=gh)
            reasons = thresholds.reasons(s1, s2)
            if reasons:
                log.debug("retrieval abstained for %r: %s", label, "; ".join(reasons))
            out.append(RetrievalResult(
                query=label, mode=mode, impedance_stage=s1, gripper_stage=s2,
                impedance=None if reasons else entry,
                gripper=None if reasons else self.gripper_db.get(s2.top.id),
                abstained=bool(reasons), reason="; ".join(reasons), latency_ms=per_query_ms))
        return out

    def fallback_arm(self) -> ArmParameters:
        g = self.fallback_gains.gains
        return ArmParameters(K=g.K, D=g.D, gripper_angle=GRIPPER_OPEN)

    # ------------------------------------------------------------------ to the controller

    def fallback_parameters(self, *, note: str, result: RetrievalResult | None = None) -> ControlParameters:
        """The documented safe fallback: the most compliant validated gains on both arms,
        both grippers open, abstained=True. Scores are kept when there is a result."""
        arm = self.fallback_arm()
        full_note = (f"abstained ({note}); fallback: most compliant gains K={list(arm.K)} D={list(arm.D)} "
                     f"(from {self.fallback_gains.origin}) on both arms, grippers open")
        return ControlParameters(
            left=arm, right=arm, abstained=True, note=full_note,
            impedance_score=result.impedance_stage.score if result else 0.0,
            gripper_score=result.gripper_stage.score if result else 0.0,
            margin=result.margin if result else 0.0,
        )

    def control_parameters(self, result: RetrievalResult) -> ControlParameters:
        """Per-arm gains and gripper angles of an accepted result, or the fallback.
        An arm the task does not use gets the most compliant gains and an open gripper;
        an active arm whose gripper entry has no angle for it gets an open gripper."""
        if result.abstained or result.impedance is None or result.gripper is None:
            return self.fallback_parameters(note=result.reason or "no entry", result=result)
        fallback = self.fallback_arm()
        arms, notes = {}, []
        for name in ARMS:
            gains = result.impedance.arms.get(name)
            if gains is None:
                arms[name] = fallback
                notes.append(f"{name} arm inactive: most compliant gains (from {self.fallback_gains.origin}), gripper open")
                continue
            angle = result.gripper.angle.get(name)
            if angle is None:
                angle = GRIPPER_OPEN
                notes.append(f"{name} gripper open: {result.gripper.id} has no angle for the {name} hand")
            arms[name] = ArmParameters(K=gains.K, D=gains.D, gripper_angle=angle)
        return ControlParameters(
            left=arms["left"], right=arms["right"],
            impedance_id=result.impedance.id, gripper_id=result.gripper.id,
            impedance_score=result.impedance_stage.score, gripper_score=result.gripper_stage.score,
            margin=result.margin, abstained=False,
            note=f"retrieved {result.impedance.id} + {result.gripper.id} ({result.mode})"
                 + ("; " + "; ".join(notes) if notes else ""),
        )


@lru_cache(maxsize=4)
def default_retriever(index_kind: str = "flat") -> Retriever:
    """The process-wide retriever over databases/*.json (built once per index kind)."""
    return Retriever(impedance=load_impedance(), gripper=load_gripper(), index_config=IndexConfig(kind=index_kind))
