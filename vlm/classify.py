"""A backend + the question tree = a classifier; `make_classifier(spec)` picks the backend.

    spec "embedded"   the model trained by this repository (models/vlm/g1_embedded.safetensors)
    spec "hf:DIR"     a local transformers VLM directory (vlm/hf_backend.py); its own code
                      runs only with trust_remote_code=True (needed for Molmo)
"""
from __future__ import annotations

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
