"""Composed G1 head-camera scenes whose context does not give the answer away, and their
ground truth from what the camera sees.

A scene's objects play one of two roles, computed from the question tree
(vlm/questions/g1.yaml), not listed by hand: an object is REQUIRED when removing it from
the scene changes the tree's leaf (the tomato, the egg and the sauce bottle, the held
sponge and the spill), otherwise it is CONTEXT (the basket, the mat, the plates, the spill
beside the paper cup). A Recipe says how a sample treats them:

  own context     each item kept with probability `keep_context`, some of those moved
  foreign context context kinds of other scenes added as distractors (the mat beside the
                  tomato, the basket beside the block)
  foreign task    another task's object added (its label then follows the tree's order)
  variants        each object drawn as one of vlm/g1/variants.py's variants
  moved           required objects put on a random free spot of the visible table
  distractors     primitive clutter (vlm.g1.render.DISTRACTORS) or meshes given as props
  occluder        a tall body between the camera and one required object (25-85 % visible)

  extreme variants  variants drawn from the ends of the recipe's variant ranges (the
                  smallest, largest, darkest, lightest; vlm/g1/variants.py: extremes)
  mixture         `mix`: each seed picks one of several recipes (seeded), e.g. `hard_cases`

Negatives ("none" family): an empty table with clutter, a scene's context without its
required objects (the basket alone; the plates with only the egg; the raised empty hand
above the cheese), or the camera turned away from the table.

Ground truth (`ground_truth`): the renderer's label image counts every item's pixels; an
item with at least VISIBLE_PX pixels (of 640 x 480) is visible; items between HIDDEN_PX
and VISIBLE_PX are ambiguous and are removed from the sample (then everything is counted
again), so no image is labelled by a sliver. Each question's answer is the tree's
condition over the visible kinds (`right_hand:fork` when the fork is held), and the label
is the leaf those answers reach.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from scenarios.g1.schema import Randomization, Scenario, sample_instance
from vlm.g1 import variants as V
from vlm.g1.render import (
    LIGHT_PRESETS,
    OCCLUDERS,
    Item,
    Placement,
    SceneRenderer,
    SceneSample,
    kind_of,
)
from vlm.tree import NONE_SCENE, load_tree

VISIBLE_PX = 400
HIDDEN_PX = 60
VISIBLE_RANGE = (0.25, 0.85)           # occluded object's visible fraction
# The region of the table frame [m] that the head camera sees (free spots are drawn here).
VIEW_X = (-0.30, 0.08)
VIEW_Y = (-0.30, 0.30)
FLAT = {"spill", "exercise_mat", "placement_plate"}  # others may stand on these
SCENE_KEYS = list(load_tree().labels)
SCENES = [f"g1/{k}" for k in SCENE_KEYS] + [NONE_SCENE]


@dataclass(frozen=True)
class Recipe:
    keep_context: float = 0.6          # own context item kept
    move_context: float = 0.3          # kept context item moved to a free spot
    move_required: float = 0.3         # required table object moved to a free spot
    foreign_context: tuple = (0.4, 0.4, 0.2)   # P(0, 1, 2 foreign context kinds)
    foreign_task: float = 0.3          # another task's object added
    nominal_variant: float = 0.3       # P(variant 0); else one of `variants`
    variants: tuple = V.TRAIN
    distractors: tuple = (0.3, 0.3, 0.25, 0.15)  # P(0..3 clutter props)
    occlusion: float = 0.3
    spread: float = 1.5                # scale of the scenarios' randomization ranges
    none_every: int = 10               # seed % none_every == none_every - 1: a negative
    none_families: tuple = (("empty", 0.3), ("context_only", 0.5), ("away", 0.2))
    keep_one_required: float = 0.5    # context_only, two required objects: keep one of them
    props: tuple = ("clutter", "train_meshes")   # the renderer's prop sets clutter is drawn from
    extreme_variants: float = 0.0      # a drawn variant is one of the pool's extremes (variants.extremes)
    multi_required: bool = False       # task scenes and context_only negatives only of scenes with 2+ required
    mix: tuple = ()                    # ((name, weight, Recipe), ...): each seed draws one (the others unused)


TRAIN = Recipe()
# Fine-tuning data for what benchmarks/perception.py found weak (its suites were used to find
# these failure modes; its test seeds are never rendered for training). Each seed draws one
# part; only the training variants (variants.TRAIN) and the training clutter are used.
HARD_CASES = Recipe(mix=(
    ("train", 0.30, TRAIN),                                   # the ordinary mixture, against forgetting
    # one of the two required objects with the scene's context: the egg without the bottle,
    # the held fork without the cheese, the held sponge without the spill (and the reverse)
    ("one_of_two", 0.15, Recipe(none_every=1, none_families=(("context_only", 1.0),), keep_one_required=1.0,
                                multi_required=True)),
    ("two_object_tasks", 0.10, Recipe(multi_required=True, none_every=0)),   # the same scenes, both objects
    ("context_only", 0.07, Recipe(none_every=1, none_families=(("context_only", 1.0),))),
    ("occluded", 0.15, Recipe(occlusion=1.0, none_every=0)),
    ("extreme_variants", 0.15, Recipe(nominal_variant=0.0, extreme_variants=0.8, occlusion=0.15, none_every=0)),
    ("clutter_only", 0.08, Recipe(none_every=1, none_families=(("empty", 1.0),), distractors=(0.0, 0.3, 0.4, 0.3))),
))
RECIPES = {
    "in_distribution": TRAIN,
    # Extra training data for the two-object conditions (the egg without the bottle, the held
    # fork without food): every second seed a negative, mostly a scene's context with one of
    # its two required objects.
    "hard_negatives": Recipe(none_every=2, none_families=(("context_only", 0.8), ("empty", 0.2)),
                             keep_one_required=0.8),
    "hard_cases": HARD_CASES,
    "context_removed": Recipe(keep_context=0.0, foreign_context=(1.0,), foreign_task=0.0,
                              distractors=(0.4, 0.4, 0.2), occlusion=0.0, none_every=0),
    "context_swapped": Recipe(keep_context=0.0, foreign_context=(0.0, 0.6, 0.4), foreign_task=0.0,
                              occlusion=0.0, none_every=0),
    "context_only": Recipe(none_every=1, none_families=(("context_only", 1.0),)),
    "unseen_distractors": Recipe(foreign_context=(1.0,), foreign_task=0.0, distractors=(0.0, 0.4, 0.4, 0.2),
                                 occlusion=0.0, props=("unseen_meshes",), none_every=0),
    "unseen_objects_only": Recipe(none_every=1, none_families=(("empty", 1.0),), distractors=(0.0, 0.3, 0.4, 0.3),
                                  props=("unseen_meshes",)),
    "occluded": Recipe(occlusion=1.0, none_every=0),
    "unseen_variants": Recipe(nominal_variant=0.0, variants=V.TEST, foreign_task=0.0, occlusion=0.0,
                              none_every=0),
}


def mix_part(seed: int, recipe: Recipe) -> tuple[str, Recipe]:
    """The (name, recipe) a mixture recipe draws for this seed (its own seeded generator)."""
    names, weights, parts = zip(*recipe.mix)
    i = int(np.random.default_rng([seed, 17]).choice(len(parts), p=np.asarray(weights) / sum(weights)))
    return names[i], parts[i]


def roles(renderer: SceneRenderer, tree=None) -> dict[str, tuple[list[str], list[str]]]:
    """scene -> (required object names, context object names), from the tree."""
    tree = tree or load_tree()
    out = {}
    for scene, scenario in renderer.scenarios.items():
        names = {o.name: _visible_kind(o) for o in scenario.objects}
        full = tree.leaf_for(set(names.values()))
        required = [n for n in names if tree.leaf_for({v for m, v in names.items() if m != n}) != full]
        out[scene] = (required, [n for n in names if n not in required])
    return out


def _visible_kind(o) -> str:
    """A scenario object's name in the tree (the twin of Item.visible_kind)."""
    kind = kind_of(o.model)
    return f"{o.relative_to}:{kind}" if o.relative_to in ("left_hand", "right_hand") else kind


def scaled(r: Randomization, spread: float) -> Randomization:
    return dataclasses.replace(
        r, camera_xyz=r.camera_xyz * spread, camera_rpy=r.camera_rpy * spread,
        object_xy=r.object_xy * spread, object_yaw=r.object_yaw * spread, arm_joints=r.arm_joints * spread)


class Composer:
    """Draws SceneSamples for seeds by a Recipe (deterministic: the seed fixes everything)."""

    def __init__(self, renderer: SceneRenderer, tree=None):
        self.r = renderer
        self.tree = tree or load_tree()
        self.roles = roles(renderer, self.tree)
        self.multi_scenes = [s for s, (req, _) in self.roles.items() if len(req) > 1]
        # Kinds that stand on the table: alone they give no task (context: the basket, the
        # egg without its bottle) or they do (another task's object: the tomato).
        table_kinds = sorted({_visible_kind(o) for s in renderer.scenarios.values() for o in s.objects
                              if o.relative_to not in ("left_hand", "right_hand")})
        self.context_pool = [k for k in table_kinds if self.tree.leaf_for({k}) == self.tree.unknown]
        self.task_pool = [k for k in table_kinds if self.tree.leaf_for({k}) != self.tree.unknown]
        # Rest pose of a kind on the table (from its first scene): height of the origin, roll, pitch.
        self.rest = {}
        for scenario in renderer.scenarios.values():
            for o in scenario.objects:
                k = _visible_kind(o)
                if ":" not in k and k not in self.rest:
                    self.rest[k] = (float(o.xyz[2]), float(o.rpy[0]), float(o.rpy[1]))

    # ------------------------------------------------------------------ sampling

    def sample(self, seed: int, recipe: Recipe = TRAIN, *, scene: str | None = None) -> SceneSample:
        part = ""
        if recipe.mix:
            part, recipe = mix_part(seed, recipe)
        rng = np.random.default_rng([seed, 11])
        if scene is None:
            if recipe.none_every and seed % recipe.none_every == recipe.none_every - 1:
                scene = NONE_SCENE
            elif recipe.multi_required:
                scene = self.multi_scenes[seed % len(self.multi_scenes)]
            else:
                scene = SCENES[seed % len(SCENE_KEYS)]
        light = int(rng.integers(len(LIGHT_PRESETS)))
        if scene == NONE_SCENE:
            families, p = zip(*recipe.none_families)
            family = str(rng.choice(families, p=np.asarray(p) / sum(p)))
            sample = self._negative(seed, family, recipe, rng, light)
        else:
            sample = self._task(seed, scene, recipe, rng, light)
        if part:
            sample.extra["part"] = part
        return self.finish(sample, recipe, rng)

    def _instance(self, scenario: Scenario, seed: int, recipe: Recipe):
        scenario = dataclasses.replace(scenario, randomization=scaled(scenario.randomization, recipe.spread))
        return sample_instance(scenario, seed)

    def _task(self, seed, scene, recipe, rng, light) -> SceneSample:
        scenario = self.r.scenarios[scene]
        instance = self._instance(scenario, seed, recipe)
        base = self.r.instance_items(instance)
        required, context = self.roles[scene]
        names = [o.name for o in scenario.objects]
        kinds = {o.name: kind_of(o.model) for o in scenario.objects}
        items = []
        for name, it in zip(names, base):
            is_required = name in required
            if not is_required and rng.uniform() >= recipe.keep_context:
                continue
            it = self._vary(it, recipe, rng)
            move = recipe.move_required if is_required else recipe.move_context
            if not it.held and rng.uniform() < move:
                moved = self._free_spot(it, rng, fixed=[x for x in items if not x.held])
                if moved is None and not is_required:
                    continue
                it = moved or it
            items.append(it)
        present = {it.kind for it in items}
        n_ctx = int(rng.choice(len(recipe.foreign_context), p=recipe.foreign_context))
        pool = [k for k in self.context_pool if k not in present and k not in kinds.values()]
        extra = [str(k) for k in rng.permutation(pool)[:n_ctx]] if pool else []
        if rng.uniform() < recipe.foreign_task:
            tpool = [k for k in self.task_pool if k not in present]
            extra.append(str(rng.choice(tpool)))
        for k in extra:
            it = self._new_item(k, recipe, rng, items)
            if it is not None:
                items.append(it)
        sample = SceneSample(scene=scene, seed=seed, instance=instance, light=light, items=tuple(items))
        sample.extra["required"] = [kinds[n] for n in required]
        return sample

    def _negative(self, seed, family, recipe, rng, light) -> SceneSample:
        if family == "context_only":
            # Scenes with something besides the task objects, or with two task objects.
            with_context = [s for s, (req, ctx) in self.roles.items()
                            if (len(req) > 1 if recipe.multi_required else ctx or len(req) > 1)]
            scene = with_context[int(rng.integers(len(with_context)))]
            scenario = self.r.scenarios[scene]
            instance = self._instance(scenario, seed, recipe)
            base = self.r.instance_items(instance)
            required, _ = self.roles[scene]
            names = [o.name for o in scenario.objects]
            # Drop every required object, or (when there are several) all but one of them.
            drop = set(required)
            if len(required) > 1 and rng.uniform() < recipe.keep_one_required:
                drop.discard(str(rng.choice(required)))
            items = [self._vary(it, recipe, rng) for n, it in zip(names, base) if n not in drop]
            sample = SceneSample(scene=NONE_SCENE, seed=seed, instance=instance, light=light, items=tuple(items))
            sample.extra.update(family=family, context_of=scene)
            return sample
        posture = {}
        if rng.uniform() < 0.3:  # the tool scenes' raised right arm, empty hand
            posture = {k: v for k, v in self.r.scenarios["g1/tool_interaction"].initial_posture.items()
                       if "finger" not in k}
        scenario = Scenario(description="no known task", objects=[], initial_posture=posture, seed=0)
        instance = self._instance(scenario, seed, recipe)
        if family == "away":  # the head turned away from the table: floor, background, an arm
            dxyz, drpy = instance.camera_offset
            turn = (float(rng.uniform(-0.3, 0.3)), float(rng.choice([-1, 1]) * rng.uniform(0.6, 1.1)),
                    float(rng.choice([-1, 1]) * rng.uniform(0.0, 1.2)))
            instance = dataclasses.replace(instance, camera_offset=(dxyz, tuple(np.add(drpy, turn))))
        self.r.instance_items(instance)
        sample = SceneSample(scene=NONE_SCENE, seed=seed, instance=instance, light=light, items=())
        sample.extra["family"] = family
        return sample

    # ------------------------------------------------------------------ pieces

    def _variant(self, kind: str, recipe: Recipe, rng) -> int:
        """One of the recipe's variants (with p `extreme_variants` one of its extremes for
        this kind; recipes without it draw exactly as before)."""
        if recipe.extreme_variants and rng.uniform() < recipe.extreme_variants:
            pool = V.extremes(self.r.kinds.index(kind), recipe.variants)
            if pool:
                return int(rng.choice(pool))
        return int(rng.choice(recipe.variants))

    def _vary(self, it: Item, recipe: Recipe, rng) -> Item:
        if rng.uniform() < recipe.nominal_variant:
            return it
        v = self._variant(it.kind, recipe, rng)
        if it.held:
            return dataclasses.replace(it, variant=v)
        # Keep it standing on the table: the origin's height scales with the body.
        var = V.variant(self.r.kinds.index(it.kind), v)
        z_T = it.X_WO.translation()[2] - self.r.X_WT.translation()[2]
        s_up = float((np.abs(it.X_WO.rotation().matrix()) @ np.asarray(var.scale))[2])
        p = it.X_WO.translation().copy()
        p[2] = self.r.X_WT.translation()[2] + z_T * s_up
        return dataclasses.replace(it, variant=v, X_WO=RigidTransform(it.X_WO.rotation(), p))

    def _size(self, it: Item) -> float:
        var = V.variant(self.r.kinds.index(it.kind), it.variant)
        return self.r.footprint[it.kind] * max(var.scale[:2])

    def _free_spot(self, it: Item, rng, fixed) -> Item | None:
        """The item moved to a random free spot of the visible table (None if none found)."""
        z0, roll, pitch = self.rest[it.kind]
        var = V.variant(self.r.kinds.index(it.kind), it.variant)
        others = [x for x in fixed if x is not it]
        for _ in range(30):
            xy_T = np.array([rng.uniform(*VIEW_X), rng.uniform(*VIEW_Y)])
            R = RollPitchYaw(roll, pitch, rng.uniform(-np.pi, np.pi)).ToRotationMatrix()
            s_up = float((np.abs(R.matrix()) @ np.asarray(var.scale))[2])
            p_W = self.r.X_WT.multiply(np.array([xy_T[0], xy_T[1], z0 * s_up]))
            cand = dataclasses.replace(it, X_WO=RigidTransform(R, p_W))
            if all(self._clear(cand, o) for o in others):
                return cand
        return None

    def _clear(self, a: Item, b: Item) -> bool:
        if b.held or a.held or ((a.kind in FLAT) != (b.kind in FLAT)):
            return True
        d = np.linalg.norm(a.X_WO.translation()[:2] - b.X_WO.translation()[:2])
        return d >= self._size(a) + self._size(b) + 0.01

    def _new_item(self, kind: str, recipe: Recipe, rng, items) -> Item | None:
        used = sum(1 for x in items if x.kind == kind)
        z0, roll, pitch = self.rest[kind]
        it = Item(kind=kind, X_WO=RigidTransform(RollPitchYaw(roll, pitch, 0.0), [0, 0, -20.0]), copy=used)
        if rng.uniform() >= recipe.nominal_variant:
            it = dataclasses.replace(it, variant=self._variant(kind, recipe, rng))
        return self._free_spot(it, rng, fixed=[x for x in items if not x.held])

    def finish(self, sample: SceneSample, recipe: Recipe, rng) -> SceneSample:
        """Adds clutter and the occluder, removes ambiguous items, stores the ground truth."""
        items = list(sample.items or ())
        props = [p for name in recipe.props for p in self.r.prop_sets.get(name, ())]
        n = int(rng.choice(len(recipe.distractors), p=recipe.distractors)) if props else 0
        placed, spots = [], [it for it in items if not it.held]
        for name in rng.permutation([p.name for p in props])[:n]:
            prop = self.r.props[name][0]
            radius = 0.06
            for _ in range(20):
                xy_T = np.array([rng.uniform(*VIEW_X), rng.uniform(*VIEW_Y)])
                p_W = self.r.X_WT.multiply(np.array([xy_T[0], xy_T[1], prop.rest_z]))
                if all(np.linalg.norm(p_W[:2] - o.X_WO.translation()[:2]) >= radius + self._size(o) for o in spots) \
                        and all(np.linalg.norm(p_W[:2] - q.X_WP.translation()[:2]) >= 2 * radius for q in placed):
                    placed.append(Placement(prop=name, X_WP=RigidTransform(
                        RollPitchYaw(0, 0, rng.uniform(-np.pi, np.pi)), p_W)))
                    break
        sample = dataclasses.replace(sample, distractors=tuple(placed))
        required = sample.extra.get("required", [])
        targets = [it for it in items if it.kind in required]
        if targets and rng.uniform() < recipe.occlusion:
            sample = self._occlude(sample, targets[int(rng.integers(len(targets)))], rng)
        return self.ground_truth(sample)

    def _occlude(self, sample: SceneSample, target: Item, rng) -> SceneSample:
        self.r.pose(sample)
        full = self.r.pixel_counts(sample, [target])[0]
        if full < 4 * VISIBLE_PX:
            return sample
        p_C = self.r.X_WC(sample.instance).translation()
        ray = target.X_WO.translation() - p_C
        side = np.array([-ray[1], ray[0], 0.0])
        side /= np.linalg.norm(side)
        best = None
        for _ in range(8):
            prop = self.r.props[str(rng.choice([p.name for p in OCCLUDERS]))][0]
            p = p_C + rng.uniform(0.45, 0.75) * ray + side * rng.uniform(-0.06, 0.06)
            top = p[2] + rng.uniform(-0.01, 0.03)
            X = RigidTransform(RollPitchYaw(0, 0, np.arctan2(ray[1], ray[0]) + rng.uniform(-0.4, 0.4)),
                               [p[0], p[1], top - prop.size[-1] / 2])
            s = dataclasses.replace(sample, occluder=Placement(prop=prop.name, X_WP=X), occluded_object=target.kind)
            self.r.pose(s)
            seen = self.r.pixel_counts(s, [target])[0] / full
            if VISIBLE_RANGE[0] <= seen <= VISIBLE_RANGE[1]:
                s.extra.update(sample.extra, visible_fraction=seen)
                return s
            if best is None or abs(seen - 0.55) < abs(best[1] - 0.55):
                best = (s, seen)
        if best[1] < 1.0:
            best[0].extra.update(sample.extra, visible_fraction=best[1])
            return best[0]
        return sample

    def ground_truth(self, sample: SceneSample) -> SceneSample:
        items = list(sample.items if sample.items is not None else self.r.instance_items(sample.instance))
        while True:
            s = dataclasses.replace(sample, items=tuple(items))
            self.r.pose(s)
            counts = self.r.pixel_counts(s, items)
            bad = [i for i, c in enumerate(counts) if HIDDEN_PX < c < VISIBLE_PX]
            if not bad:
                break
            del items[bad[0]]
        visible = sorted({str(it.visible_kind) for it, c in zip(items, counts) if c >= VISIBLE_PX})
        s.extra.update(sample.extra, pixels={f"{it.visible_kind}#{it.copy}": c for it, c in zip(items, counts)},
                       visible=visible, leaf=self.tree.leaf_for(visible))
        return s
