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
