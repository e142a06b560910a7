"""Composed scenes and their ground truth from what is visible (vlm/g1/compose.py): roles
come from the tree, context without its task object is labelled no-task, labels follow the
label image (no sliver decides), variants change the object, the same seed gives the same
image."""
import dataclasses

import numpy as np
import pytest


@pytest.fixture(scope="module")
def composer():
    from vlm.g1.compose import Composer
    from vlm.g1.render import SceneRenderer

    return Composer(SceneRenderer())


def test_roles_come_from_the_tree(composer):
    assert composer.roles["g1/pick_tomato"] == (["tomato"], ["basket"])
    assert composer.roles["g1/apply_pressure"] == (["massage_ball"], ["exercise_mat"])
    assert sorted(composer.roles["g1/wipe_table"][0]) == ["spill", "sponge"]
    assert composer.roles["g1/lift_paper_cup"] == (["paper_cup"], ["spill"])
    assert "basket" in composer.context_pool and "tomato" in composer.task_pool


def test_the_shipped_scene_is_labelled_with_its_own_task(composer):
    from scenarios.g1.schema import sample_instance
    from vlm.g1.render import SceneSample

    for scene in ("g1/pick_tomato", "g1/tool_interaction", "g1/lift_paper_cup"):
        inst = sample_instance(composer.r.scenarios[scene], 3)
        s = composer.ground_truth(SceneSample(scene=scene, seed=3, instance=inst, light=0))
        assert s.extra["leaf"] == scene.split("/")[1], s.extra


def test_a_scene_without_its_task_object_is_not_that_task(composer):
    from scenarios.g1.schema import sample_instance
    from vlm.g1.render import SceneSample

    inst = sample_instance(composer.r.scenarios["g1/pick_tomato"], 3)
    items = tuple(it for it in composer.r.instance_items(inst) if it.kind != "tomato")
    s = composer.ground_truth(SceneSample(scene="g1/pick_tomato", seed=3, instance=inst, light=0, items=items))
    assert s.extra["visible"] == ["basket"] and s.extra["leaf"] == "unknown"


def test_context_only_samples_never_carry_their_scene_task(composer):
    from vlm.g1.compose import RECIPES

    for seed in range(3_400_000, 3_400_012):
        s = composer.sample(seed, RECIPES["context_only"])
        assert s.extra["leaf"] != s.extra["context_of"].split("/")[1], (seed, s.extra)


def test_no_item_is_labelled_by_a_sliver(composer):
    from vlm.g1.compose import HIDDEN_PX, RECIPES, VISIBLE_PX

    for seed in range(3_150_000, 3_150_008):
        s = composer.sample(seed, RECIPES["occluded"])
        assert all(c <= HIDDEN_PX or c >= VISIBLE_PX for c in s.extra["pixels"].values()), s.extra["pixels"]


def test_the_same_seed_gives_the_same_image_and_truth(composer):
    a = composer.sample(1_000_013)
    img_a = composer.r.render_current(a)
    composer.sample(1_000_014)
    b = composer.sample(1_000_013)
    assert np.array_equal(img_a, composer.r.render_current(b))
    assert a.extra["visible"] == b.extra["visible"]
    assert [(i.key, i.held) for i in a.items] == [(i.key, i.held) for i in b.items]
    assert all(np.array_equal(i.X_WO.GetAsMatrix4(), j.X_WO.GetAsMatrix4()) for i, j in zip(a.items, b.items))


def test_a_variant_changes_the_pixels_of_its_object(composer):
    from scenarios.g1.schema import sample_instance
    from vlm.g1.render import SceneSample

    inst = sample_instance(composer.r.scenarios["g1/grasp_lift"], 3)
    s0 = SceneSample(scene="g1/grasp_lift", seed=3, instance=inst, light=0)
    items = composer.r.instance_items(inst)
    s1 = dataclasses.replace(s0, items=tuple(dataclasses.replace(it, variant=8) for it in items))
    n0 = composer.ground_truth(s0).extra["pixels"]["wooden_block#0"]
    n1 = composer.ground_truth(s1).extra["pixels"]["wooden_block#0"]
    assert n0 != n1 and min(n0, n1) > 0


def test_held_out_variants_lie_outside_the_training_ranges():
    from vlm.g1 import variants as V

    for k in range(15):
        train = [V.variant(k, v) for v in V.TRAIN]
        for v in V.TEST:
            t = V.variant(k, v)
            size = np.cbrt(np.prod(t.scale))
            assert size < min(np.cbrt(np.prod(x.scale)) for x in train) or \
                size > max(np.cbrt(np.prod(x.scale)) for x in train) or \
                not (min(x.shade for x in train) <= t.shade <= max(x.shade for x in train))


def test_hard_cases_stays_inside_the_training_variants_and_is_seeded(composer):
    from vlm.g1 import variants as V
    from vlm.g1.compose import HARD_CASES, RECIPES, mix_part

    assert RECIPES["hard_cases"] is HARD_CASES
    for k in range(15):
        assert set(V.extremes(k, V.TRAIN)) <= set(V.TRAIN) and len(V.extremes(k, V.TRAIN)) >= 2
    for name, _, part in HARD_CASES.mix:  # the held-out variants stay held out
        assert set(part.variants) <= set(V.TRAIN), name
    seeds = range(1_100_000, 1_100_400)
    parts = [mix_part(s, HARD_CASES)[0] for s in seeds]
    assert parts == [mix_part(s, HARD_CASES)[0] for s in seeds]
    assert {n for n, _, _ in HARD_CASES.mix} == set(parts)
    # one of two required objects: a negative of a two-object scene with exactly one of them
    s = next(s for s, p in zip(seeds, parts) if p == "one_of_two")
    a = composer.sample(s, HARD_CASES)
    assert a.extra["part"] == "one_of_two" and a.extra["leaf"] == composer.tree.unknown
    req = composer.roles[a.extra["context_of"]][0]
    assert len(req) == 2 and sum(it.kind in req for it in a.items) == 1
    s = next(s for s, p in zip(seeds, parts) if p == "extreme_variants")
    b = composer.sample(s, HARD_CASES)
    assert b.extra["visible"] == composer.sample(s, HARD_CASES).extra["visible"]
    assert all(it.variant in V.TRAIN for it in b.items)
