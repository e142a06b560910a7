"""The one protocol every vision-language backend of the G1 classifier follows.

    ask(image, question) -> (yes: bool, p_yes: float)
    ask_many(image, questions) -> list of the same, in order (batched where the backend can)

`image` is an RGB uint8 array (H, W, 3) of any size (an alpha channel is dropped by
`as_rgb`). `p_yes` is the backend's probability of "yes" in [0, 1]; `yes` is p_yes >= 0.5.
Backends must be deterministic: the same image and question give the same answer.
"""
from __future__ import annotations

from typing import Protocol, Sequence, runtime_checkable

import numpy as np

from common.errors import UserError


@runtime_checkable
class Backend(Protocol):
    # Short name for TaskInference.source, e.g. "embedded" or "hf:/path/to/model".
    name: str

    def ask(self, image: np.ndarray, question: str) -> tuple[bool, float]:
        ...

    def ask_many(self, image: np.ndarray, questions: Sequence[str]) -> list[tuple[bool, float]]:
        ...


class BackendBase:
    """ask_many by looping over ask; backends that can batch override it."""

    name = "backend"
    # True when ask_many costs about as much as one ask (the tree then asks every question
    # at once and walks the answers); False: the tree asks only the questions on its path.
    batched = False

    def ask(self, image: np.ndarray, question: str) -> tuple[bool, float]:
        raise NotImplementedError

    def ask_many(self, image: np.ndarray, questions: Sequence[str]) -> list[tuple[bool, float]]:
        return [self.ask(image, q) for q in questions]


def as_rgb(image) -> np.ndarray:
    """(H, W, 3) uint8 from an RGB/RGBA/gray uint8 array or a Drake ImageRgba8U."""
    data = getattr(image, "data", image)
    a = np.asarray(data)
    if a.ndim == 2:
        a = np.repeat(a[:, :, None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] not in (3, 4) or a.shape[0] < 8 or a.shape[1] < 8:
        raise UserError(f"image must be H x W x 3 (or 4) with H, W >= 8, got shape {a.shape}")
    if a.dtype != np.uint8:
        raise UserError(f"image must be uint8, got {a.dtype}")
    return np.ascontiguousarray(a[:, :, :3])


