"""Seeded homes and episodes: deterministic, varied, navigable, with disjoint splits."""
from __future__ import annotations

import pytest

from scenarios.fetch.homes import (
    CATEGORIES,
    COLORS,
    INSTRUCTION_TEMPLATES,
    SPLIT_BASE,
    OccupancyGrid,
    approach_point,
    choose_place_spot,
    make_episode,
    navigable_component,
    split_seeds,
)

SEEDS = split_seeds("test", 6) + split_seeds("train", 4)


@pytest.fixture(scope="module")
def episodes():
    return [make_episode(s) for s in SEEDS]


def test_same_seed_gives_the_same_episode_and_different_seeds_differ():
    a, b, c = make_episode(900007), make_episode(900007), make_episode(900008)
    assert a == b
    assert a != c


def test_every_home_has_at_least_three_rooms_and_furniture_with_placement_surfaces(episodes):
    for e in episodes:
        assert len(e.home.rooms) >= 3
        for f in e.home.furniture:
            x0, y0, x1, y1 = f.surface_extent()
            assert x1 - x0 > 0.2 and y1 - y0 > 0.2 and f.height > 0.3, f


def test_homes_contain_the_issue_furniture_kinds_across_seeds(episodes):
    kinds = {f.kind for e in episodes for f in e.home.furniture}
    for needed in ("kitchen table", "counter", "shelf", "sofa", "bed", "cabinet"):
        assert needed in kinds


def test_there_are_at_least_twenty_object_categories_varying_in_colour_and_size(episodes):
    assert len({c.name for c in CATEGORIES}) >= 20
    objs = [o for e in episodes for o in e.objects]
    assert len({o.rgb for o in objs}) >= 5
    assert len({round(o.size[0], 3) for o in objs}) >= 5
    assert len(COLORS) >= 8


def test_objects_stand_on_their_receptacle_with_unique_names(episodes):
    for e in episodes:
        names = [o.name for o in e.objects]
        assert len(set(names)) == len(names)
        for o in e.objects:
            f = e.home.furniture_named(o.receptacle)
            assert f.on_surface((o.x, o.y)), (e.seed, o)


def test_instruction_names_object_receptacle_and_goal(episodes):
    for e in episodes:
        assert e.target_object.name in e.instruction
        assert e.start_receptacle in e.instruction and e.goal_receptacle in e.instruction
        assert e.start_receptacle != e.goal_receptacle
    assert len(INSTRUCTION_TEMPLATES) >= 8
    assert len({e.instruction.split(" the ")[0] for e in episodes}) >= 3  # paraphrases vary


def test_start_pose_and_every_receptacle_are_in_one_navigable_component(episodes):
    for e in episodes:
        grid = OccupancyGrid(home=e.home)
        assert grid.is_free(e.start_pose[:2])
        comp = navigable_component(grid, e.start_pose[:2])
        for f in e.home.furniture:
            p = approach_point(f, grid)
            assert p is not None and comp[grid.cell(p)], (e.seed, f.name)


def test_place_spot_is_on_the_goal_surface_away_from_objects(episodes):
    for e in episodes:
        grid = OccupancyGrid(home=e.home)
        spot = choose_place_spot(e, grid)
        goal = e.home.furniture_named(e.goal_receptacle)
        assert goal.on_surface(spot)
        assert abs(spot[2] - goal.height) < 1e-9


def test_splits_are_disjoint_and_start_at_their_bases():
    tr, va, te = (set(split_seeds(s, 1000)) for s in ("train", "val", "test"))
    assert not (tr & va or tr & te or va & te)
    assert min(te) == SPLIT_BASE["test"] and min(tr) == SPLIT_BASE["train"] and min(va) == SPLIT_BASE["val"]
    with pytest.raises(ValueError):
        split_seeds("holdout", 3)


# ---- test_unseen: held-out (category, colour) combinations ----------------
# sha256 of instruction + objects of test seeds 900000..900019, computed with the generator
# before test_unseen existed: the published expert table is on the test split.
TEST_SPLIT_DIGEST = "b90e0d12b00b38d2500f477ac9ffd69f196341ee088971ecb5a4e798e23b406e"


def _digest(episodes) -> str:
    import hashlib

    h = hashlib.sha256()
    for e in episodes:
        h.update(e.instruction.encode())
        for o in e.objects:
            h.update(repr((o.body, o.name, o.category, o.size, o.rgb, o.receptacle,
                           round(o.x, 9), round(o.y, 9), round(o.yaw, 9))).encode())
    return h.hexdigest()


def _color_of(o) -> str:
    return next(c for c, rgb in COLORS.items() if rgb == o.rgb)


@pytest.fixture
def one_home(monkeypatch):
    """make_episode with every seed's home replaced by one fixed home: the object draws (which
    depend only on the seed) run through make_episode, without generating 300 homes."""
    from scenarios.fetch import homes

    home = homes.make_home(0)
    grid = homes.OccupancyGrid(home=home)
    monkeypatch.setattr(homes, "make_home", lambda seed: home)
    monkeypatch.setattr(homes, "OccupancyGrid", lambda *, home, res=homes.GRID_RES: grid)
    return homes.make_episode


def test_held_out_set_is_about_an_eighth_and_keeps_every_category_and_colour_seen():
    from scenarios.fetch.splits import HELD_OUT, HELD_OUT_COLORS, is_held_out

    names = {c.name for c in CATEGORIES}
    assert set(HELD_OUT_COLORS) <= names and all(c in COLORS for _, c in HELD_OUT)
    frac = len(HELD_OUT) / (len(CATEGORIES) * len(COLORS))
    assert len(HELD_OUT) == 36 and 0.10 <= frac <= 0.15
    for cat in names:
        assert any(not is_held_out(cat, c) for c in COLORS), cat
    for c in COLORS:
        assert any(not is_held_out(cat, c) for cat in names), c
    assert is_held_out("bowl", "red") and not is_held_out("mug", "red")


def test_train_and_val_episodes_never_contain_a_held_out_combination(one_home):
    from scenarios.fetch.splits import is_held_out

    seeds = split_seeds("train", 150) + split_seeds("val", 150)
    for s in seeds:
        for o in one_home(s).objects:
            assert not is_held_out(o.category, _color_of(o)), (s, o.name)


def test_real_train_and_val_episodes_never_contain_a_held_out_combination():
    from scenarios.fetch.splits import is_held_out

    for s in split_seeds("train", 6, offset=100) + split_seeds("val", 6):
        for o in make_episode(s).objects:
            assert not is_held_out(o.category, _color_of(o)), (s, o.name)


def test_every_test_unseen_target_is_held_out(one_home):
    from scenarios.fetch.splits import HELD_OUT, is_held_out

    targets = set()
    for s in split_seeds("test_unseen", 200):
        t = one_home(s).target_object
        assert is_held_out(t.category, _color_of(t)), (s, t.name)
        targets.add((t.category, _color_of(t)))
    assert len(targets) >= len(HELD_OUT) // 2  # the draw spreads over the set
    assert one_home(950_004) == one_home(950_004) and one_home(17) == one_home(17)
    for s in split_seeds("test_unseen", 3):  # and in real homes
        e = make_episode(s)
        if s == SPLIT_BASE["test_unseen"]:
            assert e == make_episode(s)  # deterministic
        assert is_held_out(e.target_object.category, _color_of(e.target_object))
        assert e.target_object.name in e.instruction


def test_test_split_episodes_are_unchanged():
    assert _digest(make_episode(s) for s in split_seeds("test", 20)) == TEST_SPLIT_DIGEST


def test_all_splits_are_disjoint_and_inside_their_ranges():
    from scenarios.fetch.splits import SPLIT_SIZES, split_size

    assert set(SPLIT_SIZES) == set(SPLIT_BASE)
    ranges = sorted((SPLIT_BASE[s], SPLIT_BASE[s] + split_size(s)) for s in SPLIT_BASE)
    for (_, hi), (lo, _) in zip(ranges, ranges[1:]):
        assert hi <= lo
    assert SPLIT_BASE["test"] + split_size("test") == SPLIT_BASE["test_unseen"]
    last = {s: split_seeds(s, 1, offset=split_size(s) - 1)[0] for s in SPLIT_BASE}
    assert last["test"] == 949_999 and last["test_unseen"] == 999_999
    with pytest.raises(ValueError):
        split_seeds("test", 1, offset=split_size("test"))
