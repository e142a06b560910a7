"""A backend + the question tree = a classifier; `make_classifier(spec)` picks the backend.

    spec "embedded"   the model trained by this repository (models/vlm/g1_embedded.safetensors)
    spec "hf:DIR"     a local transformers VLM directory (vlm/hf_backend.py); its own code
                      runs only with trust_remote_code=True (needed for Molmo)
"""
from __future__ import annotations

import time

from pathlib import Path

import numpy as np

from common.errors import UserError
from vlm.tree import G1_TREE, Outcome, QuestionTree, load_tree


class Classifier:
    """Heavy (holds a network); keep it as a member, never in Drake state."""

    def __init__(self, *, backend, tree: QuestionTree | None = None):
        self.backend = backend
        self.tree = tree or load_tree()
        self.source = getattr(backend, "name", type(backend).__name__)

    def classify(self, image: np.ndarray) -> Outcome:
        return self.tree.classify(self.backend, image)


def make_backend(spec: str, *, trust_remote_code: bool = False, weights: Path | str | None = None):
    if not isinstance(spec, str) or not spec:
        raise UserError("--vlm must be 'embedded' or 'hf:DIR'")
    if spec == "embedded":
        from vlm.embedded import EmbeddedBackend

        return EmbeddedBackend(weights=weights)
    if spec.startswith("hf:"):
        path = spec[3:]
        if not path:
            raise UserError("--vlm hf:DIR needs a directory, e.g. hf:/models/SmolVLM-256M-Instruct")
        from vlm.hf_backend import HfBackend

        return HfBackend(model_dir=Path(path), trust_remote_code=trust_remote_code)
    raise UserError(f"--vlm {spec!r}: expected 'embedded' or 'hf:DIR'")


def make_classifier(spec: str = "embedded", *, trust_remote_code: bool = False,
                    weights: Path | str | None = None, tree: Path | str = G1_TREE) -> Classifier:
    return Classifier(backend=make_backend(spec, trust_remote_code=trust_remote_code, weights=weights),
                      tree=load_tree(tree))


# Labels below this confidence go to the safe fallback in `perceive` when the backend has
# no calibrated threshold of its own (the embedded model stores one; the G1 diagram's
# RagSelector reads models/g1/g1_station.yaml: perception.min_label_confidence).
MIN_CONFIDENCE = 0.5


def perception_json(image_name: str, outcome, retriever, *, min_confidence: float, perceive_ms: float) -> dict:
    """The one-line record of `perceive` for one classified image."""
    from rag.retrieval import result_json

    t0 = time.perf_counter()
    if outcome.label and outcome.confidence >= min_confidence:
        result = retriever.retrieve(outcome.label)
        r = result_json(retriever, result)
        abstained = r["abstained"]
    else:
        why = "no known task" if not outcome.label else \
            f"label confidence {outcome.confidence:.2f} < {min_confidence:.2f}"
        params = retriever.fallback_parameters(note=why)
        arms = {"left": params.left, "right": params.right}
        r = {"impedance": {"id": None, "label": None, "K": {a: list(p.K) for a, p in arms.items()},
                           "D": {a: list(p.D) for a, p in arms.items()}},
             "gripper": {"id": None, "label": None, "angle": {a: p.gripper_angle for a, p in arms.items()}}}
        abstained = True
    retrieve_ms = 1e3 * (time.perf_counter() - t0)
    return {"image": image_name, "label": outcome.label,
            "trace": [list(t) for t in outcome.trace], "confidence": round(outcome.confidence, 6),
            "impedance": r["impedance"], "gripper": r["gripper"],
            "latency_ms": round(perceive_ms + retrieve_ms, 3), "abstained": abstained}
