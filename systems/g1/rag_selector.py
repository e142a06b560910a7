"""RagSelector: task label in, validated control parameters out (HumanoidVLM, seed 000,
sections 2-3), with the calibrated abstention of rag/retrieval.py.

The retrieval (two MiniLM embeddings and two FAISS searches, ~10-30 ms; with the
perception model's closed label set passed as `labels`, the embeddings of those labels and
their stage-2 queries are computed once in the constructor and a call costs the searches,
well under 1 ms) runs only in unrestricted-update events, and only when the label changed:
at initialization, and in a periodic check (the pipeline checks at the perception
model's retry period, so a label lands one check after it appears). The result is a small frozen
`ControlParameters` kept in abstract state; the output port reads that state. The
embedder and the indexes are members (the `Retriever`), never state.
"""
from __future__ import annotations

import logging
import time
from collections.abc import Iterable

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from common.errors import UserError
from common.types import ControlParameters, TaskInference
from rag.abstention import MODES
from rag.retrieval import Retriever

log = logging.getLogger(__name__)

# Default of how often the label on the input is compared with the one last retrieved for
# [s]. A check is a string comparison; retrieval itself runs only when the label changed.
# The G1 pipeline passes the VLM classifier's retry period (0.02 s, the control rate)
# instead, so the first label reaches the controller one check after it appears.
LABEL_CHECK_PERIOD_S = 0.1


class RagSelector(LeafSystem):
    """Looks up impedance gains and gripper angles for the task label on its input.

    .. pydrake_system::

        name: RagSelector
        input_ports:
        - task_inference
        output_ports:
        - control_parameters

    Input ``task_inference``: abstract `TaskInference` (label, confidence, ...). May be left
    unconnected; the output is then the safe fallback.

    Until the first label arrives (the input holds its model value: label "" and source
    "", what VlmClassifier outputs before its first classification), the output is the
    ``pending`` parameters: not an abstention, a distinct "no label yet" state. The G1
    pipeline passes `Retriever.pending_parameters` with each gripper held at its initial
    finger angle and the most compliant gains, so a gripper that starts closed on a tool
    does not open while perception answers; by default (``pending=None``) both grippers
    are open.

    Output ``control_parameters``: abstract `ControlParameters` from state: per-arm K, D
    (paper scale) and gripper angle, the entry ids, cosine scores, stage-1 margin and
    ``abstained``. An arm the task does not use gets the most compliant validated gains
    and an open gripper (said in ``note``). When retrieval abstains (score or margin
    below the calibrated thresholds), when the label is empty or unusable, or when the
    perception confidence is below ``min_label_confidence``, the output is the documented
    safe fallback: most compliant gains on both arms, both grippers open,
    ``abstained=True``; it is logged at WARNING.

    Events: an initialization unrestricted update and a periodic one (period
    ``label_check_period``, offset 0) that re-run retrieval when the (label, confidence
    gate) pair differs from the one in state, and otherwise do nothing. The same handler
    is declared as a forced unrestricted update, for tests that step it without a
    Simulator.
    """

    def __init__(self, *, retriever: Retriever, mode: str = "two_stage",
                 min_label_confidence: float = 0.0,
                 label_check_period: float = LABEL_CHECK_PERIOD_S, labels: Iterable[str] = (),
                 pending: ControlParameters | None = None, name: str = "rag_selector"):
        """
        Args:
            retriever: the embedder + indexes over the two databases (rag.retrieval);
                `rag.retrieval.default_retriever()` for databases/*.json.
            mode: "two_stage" (the paper's) or "one_stage" (ablation).
            min_label_confidence: labels whose TaskInference.confidence is below this give
                the safe fallback; 0 accepts every label (retrieval still may abstain).
            label_check_period: seconds between label checks (see LABEL_CHECK_PERIOD_S).
            labels: the labels perception can produce (a question tree's leaves, a pinned
                label): embedded once here (`Retriever.warm`); any other label is embedded
                when it arrives. Both searches, the margins and the abstention run per label.
            pending: the output before the first label (None: `retriever.pending_parameters()`,
                most compliant gains, grippers open).
            name: system name.
        """
        super().__init__()
        if mode not in MODES:
            raise UserError(f"RagSelector: mode must be one of {', '.join(MODES)}, got {mode!r}")
        if not (0.0 <= min_label_confidence <= 1.0):
            raise UserError(f"RagSelector: min_label_confidence must be in [0, 1], got {min_label_confidence!r}")
        if not (label_check_period > 0.0):
            raise UserError(f"RagSelector: label_check_period must be positive, got {label_check_period!r}")
        self._retriever = retriever
        for label in labels:
            try:
                retriever.warm([label])
            except UserError as e:  # an unusable pinned label: the fallback when it arrives
                log.debug("%s: label %r not precomputed: %s", name, label[:80], e)
        self._mode = mode
        self._min_confidence = float(min_label_confidence)
        if pending is not None and not isinstance(pending, ControlParameters):
            raise UserError(f"RagSelector: pending must be ControlParameters, got {type(pending).__name__}")
        self._pending = pending if pending is not None else retriever.pending_parameters()
        self.set_name(name)

        self._task_port = self.DeclareAbstractInputPort(
            "task_inference", AbstractValue.Make(TaskInference(label="", confidence=0.0)))
        # The key the parameters were retrieved for: (label, passed the confidence gate), or
        # None before the first retrieval.
        self._key_index = self.DeclareAbstractState(AbstractValue.Make(None))
        self._params_index = self.DeclareAbstractState(AbstractValue.Make(self._pending))
        self._params_port = self.DeclareStateOutputPort("control_parameters", self._params_index)

        self.DeclareInitializationUnrestrictedUpdateEvent(self._update)
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            period_sec=float(label_check_period), offset_sec=0.0, update=self._update)
        self.DeclareForcedUnrestrictedUpdateEvent(self._update)

    # -- port getters ---------------------------------------------------------------------
    def get_task_inference_input_port(self):
        return self._task_port

    def get_control_parameters_output_port(self):
        return self._params_port

    # -- the event --------------------------------------------------------------------------
    def _read(self, context) -> tuple[tuple, TaskInference | None, str]:
        """(key, task, problem): the key retrieval depends on, (status, label, passed the
        confidence gate), so a confidence that wobbles above the gate re-runs nothing."""
        if not self._task_port.HasValue(context):
            return ("unconnected", "", False), None, "task_inference is not connected"
        task = self._task_port.Eval(context)
        if not isinstance(task, TaskInference):
            return ("bad_input", type(task).__name__, False), None, \
                f"task_inference holds a {type(task).__name__}, not a TaskInference"
        return ("ok", task.label, task.confidence >= self._min_confidence), task, ""

    def _update(self, context, state):
        key, task, problem = self._read(context)
        if context.get_abstract_state(self._key_index).get_value() == key:
            return EventStatus.DidNothing()
        state.get_mutable_abstract_state(self._key_index).set_value(key)
        state.get_mutable_abstract_state(self._params_index).set_value(self.select(task, problem=problem))
        return EventStatus.Succeeded()

    def select(self, task: TaskInference | None, *, problem: str = "") -> ControlParameters:
        """Retrieval for one TaskInference (plain Python, called by the event)."""
        r = self._retriever
        if task is None:
            log.warning("%s: %s; using the safe fallback", self.get_name(), problem)
            return r.fallback_parameters(note=problem)
        if not task.label and not task.source:
            # The input's model value: perception has not produced a label yet (its first
            # classification lands after the initialization events). Not a failure and not
            # an abstention: the pending parameters hold the grippers where they started.
            log.debug("%s: no label yet; pending parameters until perception answers", self.get_name())
            return self._pending
        if task.confidence < self._min_confidence:
            log.warning("%s: label %r has confidence %.2f < %.2f; using the safe fallback",
                        self.get_name(), task.label, task.confidence, self._min_confidence)
            return r.fallback_parameters(
                note=f"label confidence {task.confidence:.2f} < {self._min_confidence:.2f}")
        t0 = time.perf_counter()
        try:
            result = r.retrieve(task.label, mode=self._mode)
        except UserError as e:  # empty or oversized label: a documented fallback, not a crash
            log.warning("%s: %s; using the safe fallback", self.get_name(), e)
            return r.fallback_parameters(note=str(e))
        params = r.control_parameters(result)
        retrieval_ms = 1e3 * (time.perf_counter() - t0)
        # Image -> K, D, angle: the classification (TaskInference.latency_ms) + this retrieval.
        log.info("%s: %r -> %s; latency %.1f ms (perception %.1f + retrieval %.1f, %d of 2 embeddings precomputed)",
                 self.get_name(), task.label, params.note, task.latency_ms + retrieval_ms, task.latency_ms,
                 retrieval_ms, result.precomputed)
        return params
