"""VlmClassifier: the head camera's colour image in, the task the scene shows out
(HumanoidVLM, seed 000, section 2: sequential yes/no questions to a vision-language model).

The model (vlm.classify.Classifier: a backend + the question tree of
vlm/questions/g1.yaml) is a constructor member. Classification runs only in
unrestricted-update events (an initialization event and, if `period` is given, a periodic
one); the result is a small frozen `TaskInference` kept in abstract state, and the output
port reads that state.
"""
from __future__ import annotations

import logging

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from common.errors import UserError
from common.types import TaskInference

log = logging.getLogger(__name__)


class VlmClassifier(LeafSystem):
    """Answers the question tree about the camera image; keeps the resulting TaskInference.

    .. pydrake_system::

        name: VlmClassifier
        input_ports:
        - color_image
        output_ports:
        - task_inference

    Input ``color_image``: abstract `ImageRgba8U` (RgbdSensor / RgbdSensorDiscrete
    ``color_image``), any size; the backend crops it to 4:3 and resizes it.

    Output ``task_inference``: abstract `TaskInference` from state: label (one of the nine
    task labels, or "" when the tree ends in ``unknown``), confidence (product of the answer
    probabilities on the path; 0 for ``unknown``), the trace of (question, answer,
    probability), the latency of the classification and the backend's name as source.
    Before the first classification it holds label "", confidence 0 and source ""
    (RagSelector's pending state: grippers held where they started, not its abstention
    fallback; an ``unknown`` answer has the backend as source and does abstain).

    Events: an initialization unrestricted update classifies the image once; with
    ``period`` set, a periodic unrestricted update (offset ``period``) classifies again.
    Until the first classification succeeds, a periodic retry (``retry_period``, offset
    ``retry_period``) tries again and then does nothing: an `RgbdSensorDiscrete`'s
    zero-order hold outputs an empty image until its first sample at t = 0, so behind it
    the label arrives at t = retry_period (an `RgbdSensor`, which renders on demand, gives
    it at initialization). A forced unrestricted update classifies (for stepping without a
    Simulator). While the input is unconnected or holds an empty image, the state keeps
    label "" and confidence 0 (RagSelector's pending state), logged at DEBUG. RagSelector
    in the G1 pipeline checks its input every ``retry_period`` (`retry_period` property),
    so the first label reaches the controller one check after it lands.
    """

    def __init__(self, *, classifier, period: float | None = None, retry_period: float = 0.02,
                 name: str = "vlm_classifier"):
        """
        Args:
            classifier: a vlm.classify.Classifier (`make_vlm_classifier` builds one).
            period: seconds between re-classifications; None (default) classifies only at
                initialization. A 640 x 480 image costs ~5-10 ms with the embedded model,
                seconds with a large transformers model.
            retry_period: seconds between tries while no image has been classified yet.
            name: system name.
        """
        super().__init__()
        if period is not None and not (period > 0.0):
            raise UserError(f"VlmClassifier: period must be positive or None, got {period!r}")
        if not (retry_period > 0.0):
            raise UserError(f"VlmClassifier: retry_period must be positive, got {retry_period!r}")
        self._classifier = classifier
        self._retry_period = float(retry_period)
        self.set_name(name)
        self._image_port = self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U()))
        # Before the first classification: no label and no source ("not classified yet",
        # which RagSelector treats as a quiet fallback rather than a failed perception).
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(
            TaskInference(label="", confidence=0.0, source="")))
        # True once an image has been classified.
        self._done_index = self.DeclareAbstractState(AbstractValue.Make(False))
        self._task_port = self.DeclareStateOutputPort("task_inference", self._state_index)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._update)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_sec=float(retry_period), offset_sec=float(retry_period),
                                                    update=self._retry)
        if period is not None:
            self.DeclarePeriodicUnrestrictedUpdateEvent(period_sec=float(period), offset_sec=float(period),
                                                        update=self._update)
        self.DeclareForcedUnrestrictedUpdateEvent(self._update)

    def get_color_image_input_port(self):
        return self._image_port

    def get_task_inference_output_port(self):
        return self._task_port

    @property
    def classifier(self):
        return self._classifier

    @property
    def retry_period(self) -> float:
        """Seconds between tries until the first classification (when a label can appear)."""
        return self._retry_period

    def _retry(self, context, state):
        if context.get_abstract_state(self._done_index).get_value():
            return EventStatus.DidNothing()
        return self._update(context, state)

    def _update(self, context, state):
        if not self._image_port.HasValue(context):
            log.debug("%s: color_image is not connected; no classification", self.get_name())
            return EventStatus.DidNothing()
        image = self._image_port.Eval(context)
        if not isinstance(image, ImageRgba8U) or image.width() < 8 or image.height() < 8:
            log.debug("%s: color_image is empty or not an ImageRgba8U; no classification yet", self.get_name())
            return EventStatus.DidNothing()
        rgb = np.asarray(image.data)[:, :, :3]
        outcome = self._classifier.classify(rgb)
        task = outcome.to_task_inference(self._classifier.source)
        log.info("%s: %r (confidence %.3f, %d questions, %.1f ms)", self.get_name(), task.label,
                 task.confidence, len(task.trace), task.latency_ms)
        state.get_mutable_abstract_state(self._state_index).set_value(task)
        state.get_mutable_abstract_state(self._done_index).set_value(True)
        return EventStatus.Succeeded()


def make_vlm_classifier(spec: str = "embedded", *, trust_remote_code: bool = False,
                        period: float | None = None, retry_period: float = 0.02, weights=None,
                        name: str = "vlm_classifier") -> VlmClassifier:
    """A VlmClassifier for `spec`: "embedded" (models/vlm/g1_embedded.safetensors) or
    "hf:DIR" (a local transformers VLM; `trust_remote_code` for Molmo). Missing weights or
    a bad directory raise a one-line UserError."""
    from vlm.classify import make_classifier

    return VlmClassifier(classifier=make_classifier(spec, trust_remote_code=trust_remote_code, weights=weights),
                         period=period, retry_period=retry_period, name=name)
