"""RagSelector: ports by name, retrieval in events only (initialization and label change),
the safe fallback for unusable input, and state that survives context cloning."""
from __future__ import annotations

import logging

import pytest
from pydrake.common.value import Value
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource

from common.envelope import GRIPPER_OPEN
from common.errors import UserError
from common.types import ControlParameters, TaskInference
from rag.retrieval import default_retriever
from systems.g1.rag_selector import LABEL_CHECK_PERIOD_S, RagSelector


class CountingRetriever:
    """The real retriever, counting calls to `retrieve`."""

    def __init__(self, inner):
        self._inner = inner
        self.calls: list[str] = []

    def retrieve(self, text, **kwargs):
        self.calls.append(text)
        return self._inner.retrieve(text, **kwargs)

    def __getattr__(self, name):
        return getattr(self._inner, name)


@pytest.fixture(scope="module")
def real():
    return default_retriever()


@pytest.fixture
def counting(real):
    return CountingRetriever(real)


def _task(label, confidence=1.0):
    return TaskInference(label=label, confidence=confidence, source="pinned")


def _standalone(selector, task=None):
    context = selector.CreateDefaultContext()
    if task is not None:
        selector.GetInputPort("task_inference").FixValue(context, Value(task))
    return context


def _step(selector, context):
    """Runs the selector's update event without a Simulator (forced event)."""
    selector.ExecuteForcedEvents(context)
    return selector.GetOutputPort("control_parameters").Eval(context)


def test_docstring_starts_with_a_pydrake_system_block():
    doc = RagSelector.__doc__
    block = doc[doc.index(".. pydrake_system::"):]
    assert "name: RagSelector" in block and "- task_inference" in block and "- control_parameters" in block


def test_constructor_is_keyword_only_and_names_the_system(real):
    with pytest.raises(TypeError):
        RagSelector(real)  # noqa
    assert RagSelector(retriever=real).get_name() == "rag_selector"
    assert RagSelector(retriever=real, name="rag_g1").get_name() == "rag_g1"


def test_bad_constructor_arguments_are_user_errors(real):
    with pytest.raises(UserError, match="mode"):
        RagSelector(retriever=real, mode="zero_stage")
    with pytest.raises(UserError, match="label_check_period"):
        RagSelector(retriever=real, label_check_period=0.0)


def test_simulator_initialization_retrieves_for_the_pinned_label(counting):
    builder = DiagramBuilder()
    selector = builder.AddSystem(RagSelector(retriever=counting))
    source = builder.AddNamedSystem("pinned_label", ConstantValueSource(Value(_task("wipe the table with a sponge"))))
    builder.Connect(source.get_output_port(), selector.GetInputPort("task_inference"))
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    context = selector.GetMyContextFromRoot(simulator.get_context())
    params = selector.GetOutputPort("control_parameters").Eval(context)
    assert isinstance(params, ControlParameters)
    assert (params.impedance_id, params.gripper_id, params.abstained) == ("wipe_table", "sponge", False)
    assert params.right.K == (3.5, 3.5, 3.5)
    assert params.right.gripper_angle == counting.gripper_db.get("sponge").angle["right"]
    assert params.left.gripper_angle == GRIPPER_OPEN
    # A constant label: the periodic checks over 1 s re-run nothing.
    simulator.AdvanceTo(1.0)
    assert counting.calls == ["wipe the table with a sponge"]


def test_label_change_is_picked_up_by_the_next_periodic_check(counting):
    builder = DiagramBuilder()
    selector = builder.AddSystem(RagSelector(retriever=counting))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    context = selector.GetMyMutableContextFromRoot(root)
    port = selector.GetInputPort("task_inference")
    port.FixValue(context, Value(_task("apply pressure with the massage ball")))
    simulator.Initialize()
    assert selector.GetOutputPort("control_parameters").Eval(context).impedance_id == "apply_pressure"
    port.FixValue(context, Value(_task("poke the food with a fork")))
    simulator.AdvanceTo(1.5 * LABEL_CHECK_PERIOD_S)
    params = selector.GetOutputPort("control_parameters").Eval(context)
    assert (params.impedance_id, params.gripper_id) == ("tool_interaction", "fork")
    assert counting.calls == ["apply pressure with the massage ball", "poke the food with a fork"]


def test_output_evaluation_never_runs_retrieval(counting):
    selector = RagSelector(retriever=counting)
    context = _standalone(selector, _task("pick up the ripe tomato"))
    _step(selector, context)
    n = len(counting.calls)
    for _ in range(20):
        context.get_mutable_state()  # invalidate caches
        selector.GetOutputPort("control_parameters").Eval(context)
    assert len(counting.calls) == n == 1


def test_confidence_changes_above_the_gate_do_not_rerun_retrieval(counting):
    selector = RagSelector(retriever=counting, min_label_confidence=0.5)
    context = _standalone(selector, _task("pick up the ripe tomato", 0.9))
    _step(selector, context)
    selector.GetInputPort("task_inference").FixValue(context, Value(_task("pick up the ripe tomato", 0.8)))
    assert _step(selector, context).impedance_id == "pick_tomato"
    assert len(counting.calls) == 1


def test_low_confidence_label_gives_the_logged_fallback(counting, caplog):
    selector = RagSelector(retriever=counting, min_label_confidence=0.5)
    context = _standalone(selector, _task("pick up the ripe tomato", 0.2))
    with caplog.at_level(logging.WARNING, logger="systems.rag_selector"):
        params = _step(selector, context)
    assert params.abstained and params.impedance_id == ""
    assert params.left.gripper_angle == params.right.gripper_angle == GRIPPER_OPEN
    assert "confidence 0.20 < 0.50" in params.note
    assert counting.calls == [] and "safe fallback" in caplog.text


@pytest.mark.parametrize("label", ["", "x" * 10_000])
def test_empty_or_huge_label_gives_the_logged_fallback_not_an_exception(real, label, caplog):
    selector = RagSelector(retriever=real)
    context = _standalone(selector, _task(label))
    with caplog.at_level(logging.WARNING, logger="systems.rag_selector"):
        params = _step(selector, context)
    assert params.abstained and params.right.K == real.fallback_arm().K
    assert params.right.gripper_angle == GRIPPER_OPEN
    assert "safe fallback" in caplog.text


def test_unconnected_input_gives_the_fallback(real):
    selector = RagSelector(retriever=real)
    params = _step(selector, _standalone(selector))
    assert params.abstained and "not connected" in params.note


def test_out_of_scope_label_abstains(real):
    selector = RagSelector(retriever=real)
    params = _step(selector, _standalone(selector, _task("drive the car to the airport")))
    assert params.abstained and params.impedance_id == "" and params.impedance_score > 0.0


def test_one_stage_mode_is_passed_to_retrieval(counting):
    selector = RagSelector(retriever=counting, mode="one_stage")
    params = _step(selector, _standalone(selector, _task("bimanual placement of an egg and a sauce bottle")))
    assert "(one_stage)" in params.note and params.gripper_id == "egg_and_sauce_bottle"


def test_selected_parameters_survive_context_clone(real):
    selector = RagSelector(retriever=real)
    context = _standalone(selector, _task("lift the plush toy with the left hand"))
    _step(selector, context)
    clone = context.Clone()
    params = selector.GetOutputPort("control_parameters").Eval(clone)
    assert params.impedance_id == "lift_plush_toy"
    assert params.left.gripper_angle == real.gripper_db.get("plush_toy").angle["left"]


def test_labels_are_precomputed_at_construction_and_give_the_same_parameters(real):
    from rag.retrieval import Retriever

    fresh = Retriever(impedance=real.impedance_db, gripper=real.gripper_db, embedder=real.embedder)
    labels = ["wipe the table with a sponge", "pick up the ripe tomato", "x" * 10_000]  # an unusable one is skipped
    warmed = RagSelector(retriever=fresh, labels=labels)
    assert {"wipe the table with a sponge", "pick up the ripe tomato"} <= fresh.precomputed_queries
    plain = RagSelector(retriever=real)
    for label in labels[:2]:
        task = _task(label)
        assert _step(warmed, _standalone(warmed, task)) == _step(plain, _standalone(plain, task))
    assert fresh.retrieve(labels[0]).precomputed == 2


# -- the pending state: before the first label ------------------------------------------------

_NOT_YET = TaskInference(label="", confidence=0.0, source="")  # VlmClassifier before it classifies


def test_pending_state_keeps_a_start_closed_gripper_closed(real):
    pending = real.pending_parameters(gripper_angles={"right": 0.33})
    selector = RagSelector(retriever=real, pending=pending)
    context = _standalone(selector, _NOT_YET)
    assert selector.GetOutputPort("control_parameters").Eval(context) == pending  # the initial state
    params = _step(selector, context)
    assert params.right.gripper_angle == 0.33 and params.left.gripper_angle == GRIPPER_OPEN
    assert not params.abstained and params.note.startswith("pending")
    assert params.right.K == real.fallback_arm().K  # the most compliant gains meanwhile
    # The first label replaces it.
    selector.GetInputPort("task_inference").FixValue(context, Value(_task("poke the food with a fork")))
    assert _step(selector, context).gripper_id == "fork"


def test_abstention_still_opens_both_grippers_with_a_pending_state(real):
    selector = RagSelector(retriever=real, pending=real.pending_parameters(gripper_angles={"right": 0.33}),
                           min_label_confidence=0.5)
    context = _standalone(selector, _task("poke the food with a fork", confidence=0.2))
    params = _step(selector, context)
    assert params.abstained and params.right.gripper_angle == GRIPPER_OPEN == params.left.gripper_angle


def test_default_pending_state_opens_both_grippers_without_abstaining(real):
    selector = RagSelector(retriever=real)
    params = _step(selector, _standalone(selector, _NOT_YET))
    assert not params.abstained and params.right.gripper_angle == GRIPPER_OPEN == params.left.gripper_angle
    with pytest.raises(UserError, match="pending"):
        RagSelector(retriever=real, pending="open")


def test_a_label_is_retrieved_one_check_after_it_appears(counting):
    builder = DiagramBuilder()
    selector = builder.AddSystem(RagSelector(retriever=counting, label_check_period=0.02))
    simulator = Simulator(builder.Build())
    context = selector.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    port = selector.GetInputPort("task_inference")
    port.FixValue(context, Value(_NOT_YET))
    simulator.Initialize()
    assert selector.GetOutputPort("control_parameters").Eval(context).note.startswith("pending")
    port.FixValue(context, Value(_task("poke the food with a fork")))
    simulator.AdvanceTo(0.03)
    assert selector.GetOutputPort("control_parameters").Eval(context).gripper_id == "fork"
