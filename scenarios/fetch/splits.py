"""Seed splits of the Fetch episodes and the (category, colour) combinations held out of training
(plain Python; `scenarios/fetch/homes.py` draws the episodes and re-exports these names).

Splits are disjoint seed ranges [SPLIT_BASE[s], SPLIT_BASE[s] + SPLIT_SIZES[s]). `test_unseen`
also holds out object kinds: a fixed set of (category, colour) combinations (`HELD_OUT_COLORS`,
`is_held_out`) never appears in a train or val episode (nor in any seed below
SPLIT_BASE["test"]), neither as target nor as distractor, and every `test_unseen` episode's
target is one of them. The `test` split draws objects exactly as it always did.
"""
from __future__ import annotations

# Seed ranges [base, base + size) of the splits. "test" keeps its historical base, but its
# range ends where "test_unseen" begins (seeds 950000.. were never drawn for "test").
SPLIT_BASE = {"train": 0, "val": 800_000, "test": 900_000, "test_unseen": 950_000}
SPLIT_SIZES = {"train": 100_000, "val": 100_000, "test": 50_000, "test_unseen": 50_000}
SPLIT_SIZE = max(SPLIT_SIZES.values())  # the largest split (bound for option checks; see split_size)

# Held-out (category, colour) combinations, 36 of the 24 x 12 = 288 (12.5 %). Rule, written
# out here so that it never changes with the order of COLORS or CATEGORIES: category i (in the
# order of CATEGORIES when this was fixed) holds out colour (5 i + 1) mod 12 and, for even i,
# also (5 i + 7) mod 12 (indices into COLORS). Every category keeps >= 10 seen colours and
# every colour >= 20 seen categories. Train/val episodes never contain one of these (target or
# distractor); every "test_unseen" target is one.
HELD_OUT_COLORS: dict[str, tuple[str, ...]] = {
    "mug": ("green", "black"), "cup": ("white",), "can": ("cyan", "purple"), "bottle": ("orange",),
    "jar": ("brown", "yellow"), "vase": ("blue",), "candle": ("black", "green"), "bowl": ("red",),
    "tin": ("purple", "cyan"), "thermos": ("gray",), "cereal box": ("yellow", "brown"),
    "tissue box": ("pink",), "juice box": ("green", "black"), "soap bar": ("white",),
    "sponge": ("cyan", "purple"), "toy block": ("orange",), "remote": ("brown", "yellow"),
    "milk carton": ("blue",), "ball": ("black", "green"), "apple": ("red",),
    "orange": ("purple", "cyan"), "lemon": ("gray",), "tennis ball": ("yellow", "brown"),
    "peach": ("pink",),
}
HELD_OUT: frozenset[tuple[str, str]] = frozenset(
    (cat, color) for cat, colors in HELD_OUT_COLORS.items() for color in colors)


def is_held_out(category: str, color: str) -> bool:
    """True if the (category, colour) combination is held out for the test_unseen split."""
    return (category, color) in HELD_OUT


def split_size(split: str) -> int:
    """How many seeds the split holds (its range is [SPLIT_BASE[split], + split_size))."""
    if split not in SPLIT_BASE:
        raise ValueError(f"unknown split {split!r}; expected one of {sorted(SPLIT_BASE)}")
    return SPLIT_SIZES[split]


def split_seeds(split: str, n: int, *, offset: int = 0) -> list[int]:
    """The first n episode seeds of a split (a key of SPLIT_BASE: "train", "val", "test",
    "test_unseen"), after skipping `offset`; disjoint ranges."""
    size = split_size(split)
    if offset < 0 or n < 0 or offset + n > size:
        raise ValueError(f"split {split!r} holds seeds 0..{size - 1} past its base; got offset {offset}, n {n}")
    return [SPLIT_BASE[split] + offset + i for i in range(n)]


def object_policy(seed: int) -> str:
    """How make_episode draws (category, colour) for a seed: "seen" (every seed below the
    test base: train, val and the unused seeds between them) never draws a held-out
    combination; "unseen" (the test_unseen range) draws the target from the held-out set;
    "any" (test and everything else) draws as the generator always did."""
    if seed < SPLIT_BASE["test"]:
        return "seen"
    lo = SPLIT_BASE["test_unseen"]
    if lo <= seed < lo + SPLIT_SIZES["test_unseen"]:
        return "unseen"
    return "any"
