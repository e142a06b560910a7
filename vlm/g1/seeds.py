"""Disjoint seed ranges of the VLM data (one image per seed; the seed fixes the scene,
the randomized instance, the light preset, the distractors and the occluder).

    train      1_000_000 ..  1_999_999   `app.py dataset` for `app.py train`
    val        2_000_000 ..  2_099_999   held out during training (early stopping, card)
    test       3_000_000 ..  3_999_999   benchmarks/perception.py and tests only

`app.py train` refuses datasets whose seeds reach into the test range, and the benchmark
refuses seeds outside it, so no benchmark image is ever trained on.
"""
from __future__ import annotations

from common.errors import UserError

RANGES = {
    "train": (1_000_000, 2_000_000),
    "val": (2_000_000, 2_100_000),
    "test": (3_000_000, 4_000_000),
}


def split_of(seed: int) -> str:
    for name, (lo, hi) in RANGES.items():
        if lo <= seed < hi:
            return name
    return "other"


def check_range(first: int, n: int, split: str, *, what: str) -> None:
    lo, hi = RANGES[split]
    if not (lo <= first and first + n <= hi):
        raise UserError(f"{what}: seeds {first}..{first + n - 1} are not inside the {split} range "
                        f"{lo}..{hi - 1} (vlm/g1/seeds.py)")
