"""The question tree as data: it loads, the objects in view of every scene lead to its own
label (and its context alone does not), the walk asks along the path, keeps its trace,
and multiplies the answer probabilities."""
import math

import numpy as np
import pytest

from common.errors import UserError
from vlm.backend import BackendBase
from vlm.tree import QuestionTree, load_tree

NINE = {
    "follow an irregular surface with the right hand", "apply pressure with the massage ball",
    "bimanual placement of an egg and a sauce bottle", "poke the food with a fork",
    "grasp the wooden block from the table and lift it", "wipe the table with a sponge",
    "lift the paper cup with the left hand", "pick up the ripe tomato", "lift the plush toy with the left hand",
}


class ScriptedBackend(BackendBase):
    """Answers from a table question -> p_yes; records what it was asked."""

    name = "scripted"

    def __init__(self, p_by_question, batched=False):
        self.p, self.batched, self.asked = p_by_question, batched, []

    def ask(self, image, question):
        self.asked.append(question)
        p = self.p.get(question, 0.1)
        return p >= 0.5, p


def test_leaves_are_the_nine_database_labels():
    assert set(load_tree().labels.values()) == NINE


def scene_kinds(key):
    from scenarios.g1.schema import load_scenario

    out = set()
    for o in load_scenario(f"g1/{key}").objects:
        kind = o.model.removesuffix(".sdf")
        out.add(f"{o.relative_to}:{kind}" if o.relative_to.endswith("_hand") else kind)
    return out


def test_the_objects_of_each_scene_lead_to_its_label_and_an_empty_table_to_unknown():
    tree = load_tree()
    for key in tree.labels:
        assert tree.leaf_for(scene_kinds(key)) == key, key
    assert tree.leaf_for(set()) == tree.unknown


def test_context_alone_gives_no_task_and_the_task_object_alone_keeps_it():
    tree = load_tree()
    for ctx in ({"basket"}, {"exercise_mat"}, {"placement_plate"}, {"spill"}, {"cheese_block"},
                {"egg", "placement_plate"}, {"right_hand:fork"}, {"right_hand:sponge", "basket"}):
        assert tree.leaf_for(ctx) == tree.unknown, ctx
    assert tree.leaf_for({"tomato"}) == "pick_tomato"
    assert tree.leaf_for({"massage_ball"}) == "apply_pressure"
    assert tree.leaf_for({"plush_toy", "spill"}) == "lift_plush_toy"
    assert tree.leaf_for({"wooden_block", "basket"}) == "grasp_lift"


def test_walk_asks_only_the_path_and_keeps_trace_and_product_confidence():
    tree = load_tree()
    path = tree.path_for(scene_kinds("pick_tomato"))
    answers = dict(zip(tree.nodes, tree.answers_for(scene_kinds("pick_tomato"))))
    p = {tree.nodes[k].question: (0.9 if answers[k] else 0.2) for k in path}
    backend = ScriptedBackend(p)
    out = tree.classify(backend, np.zeros((120, 160, 3), np.uint8))
    assert out.label == "pick up the ripe tomato"
    assert backend.asked == [tree.nodes[k].question for k in path]
    assert [q for q, _, _ in out.trace] == backend.asked
    assert [a for _, a, _ in out.trace] == ["yes" if answers[k] else "no" for k in path]
    expected = math.prod(0.9 if answers[k] else 0.8 for k in path)
    assert out.confidence == pytest.approx(expected)
    assert out.to_task_inference("scripted").trace == out.trace


def test_batched_backend_gives_the_same_walk():
    tree = load_tree()
    answers = tree.answers_for(scene_kinds("wipe_table"))
    p = {tree.nodes[k].question: (0.8 if a else 0.3) for k, a in zip(tree.nodes, answers)}
    a = tree.classify(ScriptedBackend(p), np.zeros((8, 8, 3), np.uint8))
    b = tree.classify(ScriptedBackend(p, batched=True), np.zeros((8, 8, 3), np.uint8))
    assert a.label == b.label == "wipe the table with a sponge"
    assert a.trace == b.trace and a.confidence == pytest.approx(b.confidence)


def test_no_task_ends_in_unknown_with_empty_label_and_zero_confidence():
    tree = load_tree()
    out = tree.classify(ScriptedBackend({}), np.zeros((8, 8, 3), np.uint8))
    assert out.key == tree.unknown and out.label == "" and out.confidence == 0.0
    assert out.trace[0][1] == "no"


def test_broken_tree_files_are_refused_naming_the_field(tmp_path):
    bad = tmp_path / "t.yaml"
    bad.write_text("root: a\nunknown: unknown\nlabels: {x: do x}\n"
                   "nodes:\n  a: {question: 'q?', yes_if: {any: [k]}, if_yes: b, if_no: unknown}\n")
    with pytest.raises(UserError, match="nodes.a.if_yes"):
        QuestionTree.load(bad)
    bad.write_text("root: a\nunknown: unknown\nlabels: {x: do x}\n"
                   "nodes:\n  a: {question: 'q?', yes_if: {any: [k]}, if_yes: a, if_no: x}\n")
    with pytest.raises(UserError, match="cycle"):
        QuestionTree.load(bad)
    bad.write_text("root: a\nunknown: unknown\nlabels: {x: do x}\n"
                   "nodes:\n  a: {question: 'q?', yes_if: {some: [k]}, if_yes: x, if_no: unknown}\n")
    with pytest.raises(UserError, match="nodes.a.yes_if"):
        QuestionTree.load(bad)
