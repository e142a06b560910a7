"""Two-stage retrieval of validated parameters, as HumanoidVLM (seed 000, section 2), with a
calibrated abstention the paper does not have.

Stage 1: the task label -> the impedance entry. Stage 2: label + the retrieved entry's
description -> the gripper entry. The one-stage mode (label -> gripper directly) exists for
the ablation.

Several vectors per entry: each entry is indexed by its label + description
and by each of its aliases (rag/schema.py, ALIAS_STYLES), so any phrasing can match. A
search fetches enough vectors to see the best TOP_K distinct entries and merges them per
entry (an entry's score is its best vector's cosine), so margins are between entries,
never between two phrasings of the same entry. Stage 1 also indexes the entries'
near misses ("slice the tomato"): they are no entry, only rivals with a margin of their
own (top entry minus best near miss), so a query nearest to a near miss abstains.

Every result carries the ids, cosine scores and margins of both stages. When the stage-1
top-1 score, one of the stage-1 margins or the stage-2 margin is below its calibrated threshold
(rag/calibration.py, stored in rag/thresholds.py), the result abstains:
`fallback_parameters` gives the most compliant validated gains of the database on both
arms and both grippers open, and the abstention is logged.

Precomputed queries: a VLM's labels are a closed set, so `warm(labels)`
embeds each label and the stage-2 query built from it once, at start-up, with the same
single-query call as a live query (identical vectors, so identical ids and scores). A
query whose exact text was warmed skips only the embedding; both FAISS searches, the
merge, the margins and the abstention run on every call. Any other text is embedded live.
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

# Distinct entries kept per stage in a result (for logs and the benchmark); 2 are needed for
# the margin.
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
    # The entry's best cosine over its vectors.
    score: float
    # The indexed text that gave it (label + description, or an alias; for a near miss,
    # the near-miss phrasing).
    via: str = ""


@dataclass(frozen=True, kw_only=True)
class StageResult:
    """The nearest distinct entries of one stage, best first."""

    query: str
    hits: tuple[Hit, ...]
    # Stage 1: the best near-miss phrasing scoring above the last hit kept (its id is the
    # entry it is a near miss of); None when there is none.
    near_miss: Hit | None = None

    @property
    def top(self) -> Hit:
        return self.hits[0]

    @property
    def score(self) -> float:
        return self.hits[0].score

    @property
    def margin(self) -> float:
        """top-1 minus top-2 entry cosine; with a single entry, top-1 minus 0 (an orthogonal
        rival). Two phrasings of one entry never make a margin: hits are distinct entries."""
        return self.hits[0].score - (self.hits[1].score if len(self.hits) > 1 else 0.0)

    @property
    def near_miss_margin(self) -> float:
        """top-1 entry minus the best near miss (negative when a near miss is nearer than
        every entry); +inf when no near miss ranks among the hits."""
        return self.hits[0].score - self.near_miss.score if self.near_miss is not None else float("inf")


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
    # How many of the call's query embeddings (0-2) came from the warmed cache.
    precomputed: int = 0

    @property
    def margin(self) -> float:
        """The stage-1 top-1/top-2 margin (the one ControlParameters and the CLI report)."""
        return self.impedance_stage.margin


class _StageIndex:
    """One database in FAISS: a vector per indexed text of every entry (index_texts) and
    per near miss, each row owned by one entry; search merges the rows per entry."""

    def __init__(self, *, database: Database, embedder: Embedder, config: IndexConfig):
        rows = [(text, pos, False) for pos, e in enumerate(database.entries) for text in e.index_texts]
        rows += [(text, pos, True) for pos, e in enumerate(database.entries) for text in e.near_misses]
        texts, owner, near = zip(*rows)
        self.database = database
        self.texts = tuple(texts)
        self._owner = np.asarray(owner, dtype=np.int64)
        self._near = np.asarray(near, dtype=bool)
        self._ids = database.ids()
        self.index = VectorIndex(vectors=embedder.encode(texts), config=config)
        # Rows to fetch so that the best TOP_K distinct entries are always among them: in
        # the worst case all rows of the first TOP_K entries and every near miss rank first.
        per_entry = max(len(e.index_texts) for e in database.entries)
        self.k = min(len(texts), TOP_K * per_entry + int(self._near.sum()))

    def search(self, vectors: np.ndarray, n: int = TOP_K) -> list[tuple[tuple[Hit, ...], Hit | None]]:
        """Per query: (the best n distinct entries, best first, each scored by its best row;
        the best near miss ranked above the n-th entry, or None)."""
        scores, rows = self.index.search(vectors, self.k)
        out = []
        for srow, rrow in zip(scores, rows):
            hits, seen, near = [], set(), None
            for score, row in zip(srow, rrow):
                if row < 0:
                    continue
                pos = int(self._owner[row])
                if self._near[row]:
                    if near is None:
                        near = Hit(id=self._ids[pos], score=float(score), via=self.texts[row])
                    continue
                if pos in seen:  # a lower-ranked phrasing of an entry already kept
                    continue
                seen.add(pos)
                hits.append(Hit(id=self._ids[pos], score=float(score), via=self.texts[row]))
                if len(hits) == n:
                    break
            out.append((tuple(hits), near))
        return out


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
        self._stages = {name: _StageIndex(database=db, embedder=self.embedder, config=index_config)
                        for name, db in (("impedance", impedance), ("gripper", gripper))}
        log.debug("indexed %d impedance + %d gripper entries as %d + %d vectors (%s) in %.0f ms",
                  len(impedance), len(gripper), self._stages["impedance"].index.ntotal,
                  self._stages["gripper"].index.ntotal, index_config.kind, 1e3 * (time.perf_counter() - t0))
        # Query text -> its (1, dim) embedding, filled only by `warm` (read-only arrays).
        self._precomputed: dict[str, np.ndarray] = {}
        # The first single-query forward pass is several times slower than the rest (lazy
        # kernel set-up); pay it here so latency_ms and the first event see steady state.
        self.embedder.encode_one(impedance.entries[0].label)

    # ------------------------------------------------------------------ precomputed queries

    def warm(self, labels) -> int:
        """Embeds each label of a closed set (a VLM's leaves) and the two-stage query built
        from it, once, so that `retrieve` on exactly that text skips only the embedding.
        Each text is embedded with the same single-query call as a live query, so results
        are identical. Returns how many texts were newly embedded; QueryError for an
        unusable label."""
        added = 0
        for text in labels:
            label = clean_query(text)
            for query in (label, None):
                if query is None:  # the stage-2 query: label + the entry stage 1 finds for it
                    hits, _ = self._stages["impedance"].search(self._precomputed[label], TOP_K)[0]
                    query = self.stage2_query(label, self.impedance_db.get(hits[0].id))
                if query not in self._precomputed:
                    v = np.array(self.embedder.encode_one(query))
                    v.setflags(write=False)
                    self._precomputed[query] = v
                    added += 1
        return added

    @property
    def precomputed_queries(self) -> frozenset[str]:
        return frozenset(self._precomputed)

    def _embed(self, text: str) -> tuple[np.ndarray, bool]:
        v = self._precomputed.get(text)
        return (v, True) if v is not None else (self.embedder.encode_one(text), False)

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
        q1, hit1 = self._embed(label)
        t1 = time.perf_counter()
        imp_hits, near_miss = self._stages["impedance"].search(q1, TOP_K)[0]
        t2 = time.perf_counter()
        impedance_stage = StageResult(query=label, hits=imp_hits, near_miss=near_miss)
        nearest = self.impedance_db.get(impedance_stage.top.id)
        if mode == "two_stage":
            query2 = self.stage2_query(label, nearest)
            q2, hit2 = self._embed(query2)
        else:
            query2, q2, hit2 = label, q1, False
        t3 = time.perf_counter()
        grip_hits, _ = self._stages["gripper"].search(q2, TOP_K)[0]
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
            latency_ms=1e3 * (t4 - t0), precomputed=int(hit1) + int(hit2),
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
        nearest = [self.impedance_db.get(hits[0].id) for hits, _ in imp]
        if mode == "two_stage":
            queries2 = [self.stage2_query(lab, e) for lab, e in zip(labels, nearest)]
            q2 = self.embedder.encode(queries2)
        else:
            queries2, q2 = labels, q1
        grip = self._stages["gripper"].search(q2, TOP_K)
        per_query_ms = 1e3 * (time.perf_counter() - t0) / len(labels)
        out = []
        for label, query2, (ih, near), (gh, _), entry in zip(labels, queries2, imp, grip, nearest):
            s1 = StageResult(query=label, hits=ih, near_miss=near)
            s2 = StageResult(query=query2, hits=gh)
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

    def pending_parameters(self, *, gripper_angles: dict[str, float] | None = None) -> ControlParameters:
        """Before the first label (perception has not answered yet): the most compliant
        validated gains on both arms, and each gripper held at `gripper_angles[arm]` (the
        angle its fingers start at, so a tool held from the start stays held), open where
        none is given. Not an abstention (`abstained=False`: nothing was asked yet);
        `note` starts with "pending"."""
        arm = self.fallback_arm()
        angles = {name: float((gripper_angles or {}).get(name, GRIPPER_OPEN)) for name in ARMS}
        arms = {name: ArmParameters(K=arm.K, D=arm.D, gripper_angle=angles[name]) for name in ARMS}
        return ControlParameters(
            left=arms["left"], right=arms["right"], abstained=False,
            note=(f"pending: no label yet; most compliant gains K={list(arm.K)} D={list(arm.D)} "
                  f"(from {self.fallback_gains.origin}) on both arms, grippers held at "
                  + ", ".join(f"{name} {angles[name]:g} rad" for name in ARMS)))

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
                notes.append(f"{name} arm inactive: most compliant gains (from {self.fallback_gains.origin}), "
                             "gripper open")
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


def result_json(retriever, result) -> dict:
    """The JSON object of one RetrievalResult (`app.py retrieve`, `app.py perceive`): ids,
    labels, scores, margin, latency, and per arm the K, D and gripper angle the controller
    would receive."""
    params = retriever.control_parameters(result)
    arms = {"left": params.left, "right": params.right}
    return {
        "impedance": {
            "id": result.impedance.id if result.impedance else None,
            "label": result.impedance.label if result.impedance else None,
            "score": round(result.impedance_stage.score, 4),
            "K": {a: list(p.K) for a, p in arms.items()},
            "D": {a: list(p.D) for a, p in arms.items()},
        },
        "gripper": {
            "id": result.gripper.id if result.gripper else None,
            "label": result.gripper.label if result.gripper else None,
            "score": round(result.gripper_stage.score, 4),
            "angle": {a: p.gripper_angle for a, p in arms.items()},
        },
        "abstained": result.abstained,
        "margin": round(result.margin, 4),
        "latency_ms": round(result.latency_ms, 3),
    }
