"""Variants of the task and context objects: the same kind in another size, proportion and
shade, so that the model learns the kind, not one instance of it.

Variant 0 is the object as its SDF draws it (what the station shows). Variants
1..N_TRAIN are drawn for training and validation; variants N_TRAIN+1..N_TRAIN+N_TEST
are held out for `benchmarks/perception.py`'s "unseen variants" suite and are drawn from
wider ranges (smaller and larger, darker and lighter than any training variant). Each
variant is a fixed draw from numpy's generator seeded by (kind index, variant), so a
variant is the same object in every image and on every machine.

A variant scales the body's visual geometry per body axis (size x proportion: a longer
block, a flatter ball) and changes the colour of every part (shade x brightness, a small
hue shift, saturation); textures are kept.
"""
from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np

N_TRAIN = 6
N_TEST = 3
TRAIN = tuple(range(1, N_TRAIN + 1))
TEST = tuple(range(N_TRAIN + 1, N_TRAIN + N_TEST + 1))
ALL = (0,) + TRAIN + TEST


@dataclass(frozen=True)
class Variant:
    scale: tuple[float, float, float]   # per body axis
    shade: float                        # brightness factor
    hue: float                          # hue shift (fraction of the colour circle)
    saturation: float                   # saturation factor

    def colour(self, rgba) -> tuple[float, float, float, float]:
        r, g, b, a = (float(x) for x in rgba)
        h, s, v = colorsys.rgb_to_hsv(r, g, b)
        h = (h + self.hue) % 1.0
        s = min(1.0, s * self.saturation)
        v = min(1.0, v * self.shade)
        return (*colorsys.hsv_to_rgb(h, s, v), a)


NOMINAL = Variant(scale=(1.0, 1.0, 1.0), shade=1.0, hue=0.0, saturation=1.0)


def variant(kind_index: int, v: int) -> Variant:
    """Variant v of the kind with this index (0: the nominal object)."""
    if v == 0:
        return NOMINAL
    if v not in ALL:
        raise ValueError(f"variant {v} is not one of {ALL}")
    rng = np.random.default_rng([kind_index, v, 4242])
    if v in TRAIN:
        size = float(np.exp(rng.uniform(np.log(0.85), np.log(1.2))))
        aspect = rng.uniform(0.88, 1.12, size=3)
        shade = rng.uniform(0.78, 1.15)
    else:  # held out: outside the training ranges on both sides
        size = float(rng.choice([rng.uniform(0.74, 0.84), rng.uniform(1.21, 1.3)]))
        aspect = rng.uniform(0.82, 1.18, size=3)
        shade = float(rng.choice([rng.uniform(0.62, 0.76), rng.uniform(1.16, 1.3)]))
    return Variant(scale=tuple(float(x) for x in size * aspect), shade=float(shade),
                   hue=float(rng.uniform(-0.03, 0.03)), saturation=float(rng.uniform(0.85, 1.1)))


def extremes(kind_index: int, pool: tuple[int, ...]) -> tuple[int, ...]:
    """The variants of `pool` at the ends of its ranges for this kind: the smallest and the
    largest body (product of the axis scales), the darkest and the lightest shade (sorted,
    no repeats). Only variants of `pool` are returned, so a training pool never yields a
    held-out variant."""
    pool = tuple(v for v in pool if v != 0)
    if not pool:
        return ()
    size = {v: float(np.prod(variant(kind_index, v).scale)) for v in pool}
    shade = {v: variant(kind_index, v).shade for v in pool}
    return tuple(sorted({min(pool, key=size.get), max(pool, key=size.get),
                         min(pool, key=shade.get), max(pool, key=shade.get)}))
