"""VlmClassifier as a Drake system: classifies the image on its input at initialization
(and periodically when asked), keeps a TaskInference in state, and the output reads it."""
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import ImageRgba8U

from common.errors import UserError
from common.types import TaskInference
from systems.g1.vlm_classifier import VlmClassifier, make_vlm_classifier
from vlm.backend import BackendBase
from vlm.classify import Classifier
from vlm.tree import load_tree


class RednessBackend(BackendBase):
    """Reads pixels: p_yes = fraction of red pixels for the tomato question, fraction of
    bright pixels for the root question; 0.05 otherwise. Counts its calls."""

    name = "redness"

    def __init__(self):
        self.calls = 0
        tree = load_tree()
        self.root_q = tree.nodes["q_task"].question
        self.tomato_q = tree.nodes["q_tomato"].question

    def ask(self, image, question):
        self.calls += 1
        if question == self.root_q:
            p = float((image.max(axis=2) > 100).mean())
        elif question == self.tomato_q:
            red = (image[:, :, 0] > 150) & (image[:, :, 1] < 80)
            p = float(red.mean())
        else:
            p = 0.05
        return p >= 0.5, p


def image(rgb, w=64, h=48):
    img = ImageRgba8U(w, h)
    img.mutable_data[:, :, :3] = rgb
    img.mutable_data[:, :, 3] = 255
    return img


def make(period=None):
    backend = RednessBackend()
    return VlmClassifier(classifier=Classifier(backend=backend), period=period), backend


def test_initialization_event_classifies_the_fixed_image():
    system, backend = make()
    context = system.CreateDefaultContext()
    system.get_color_image_input_port().FixValue(context, image((230, 30, 20)))
    assert system.get_task_inference_output_port().Eval(context).label == ""
    simulator = Simulator(system, context)
    simulator.Initialize()
    task = system.get_task_inference_output_port().Eval(simulator.get_context())
    assert isinstance(task, TaskInference)
    assert task.label == "pick up the ripe tomato"
    assert task.source == "redness" and task.latency_ms >= 0.0
    assert [a for _, a, _ in task.trace][0] == "yes" and task.trace[-1][1] == "yes"
    assert 0.0 < task.confidence <= 1.0
    calls = backend.calls
    simulator.AdvanceTo(1.0)  # no period and already classified: no more classification
    assert backend.calls == calls


def test_periodic_update_follows_a_changed_image():
    system, backend = make(period=0.5)
    context = system.CreateDefaultContext()
    port = system.get_color_image_input_port()
    port.FixValue(context, image((230, 30, 20)))
    simulator = Simulator(system, context)
    simulator.Initialize()
    assert system.get_task_inference_output_port().Eval(context).label == "pick up the ripe tomato"
    port.FixValue(simulator.get_mutable_context(), image((10, 10, 10)))  # dark: no task
    simulator.AdvanceTo(0.6)
    task = system.get_task_inference_output_port().Eval(simulator.get_context())
    assert task.label == "" and task.confidence == 0.0


def test_image_of_other_size_is_classified_and_empty_image_is_ignored():
    system, _ = make()
    context = system.CreateDefaultContext()
    system.get_color_image_input_port().FixValue(context, image((230, 30, 20), w=300, h=100))
    state = context.get_mutable_state()
    system.CalcForcedUnrestrictedUpdate(context, state)
    assert system.get_task_inference_output_port().Eval(context).label == "pick up the ripe tomato"
    empty = system.CreateDefaultContext()
    system.get_color_image_input_port().FixValue(empty, ImageRgba8U())
    system.CalcForcedUnrestrictedUpdate(empty, empty.get_mutable_state())
    assert system.get_task_inference_output_port().Eval(empty).label == ""


def test_wires_to_a_camera_shaped_port_by_name_in_a_diagram():
    builder = DiagramBuilder()
    system, _ = make()
    builder.AddSystem(system)
    builder.ExportInput(system.GetInputPort("color_image"), "image")
    builder.ExportOutput(system.GetOutputPort("task_inference"), "task")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    diagram.GetInputPort("image").FixValue(context, image((230, 30, 20)))
    diagram.ExecuteInitializationEvents(context)
    assert diagram.GetOutputPort("task").Eval(context).label == "pick up the ripe tomato"


def test_bad_period_and_bad_spec_are_one_line_errors():
    with pytest.raises(UserError, match="period"):
        VlmClassifier(classifier=Classifier(backend=RednessBackend()), period=0.0)
    with pytest.raises(UserError, match="embedded"):
        make_vlm_classifier("gpt")


def test_missing_embedded_weights_say_how_to_train(tmp_path):
    with pytest.raises(UserError, match="app.py train"):
        make_vlm_classifier("embedded", weights=tmp_path / "nope.safetensors")
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a safetensors file")
    with pytest.raises(UserError, match="not a valid embedded VLM weights file"):
        make_vlm_classifier("embedded", weights=bad)


def test_behind_a_zero_order_hold_the_label_arrives_at_the_first_retry():
    # RgbdSensorDiscrete holds its image in a ZeroOrderHold that is empty until t = 0.
    from pydrake.common.value import AbstractValue, Value
    from pydrake.systems.primitives import ConstantValueSource, ZeroOrderHold

    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantValueSource(Value(image((230, 30, 20)))))
    hold = builder.AddSystem(ZeroOrderHold(0.5, AbstractValue.Make(ImageRgba8U())))
    system, backend = make()
    builder.AddSystem(system)
    builder.Connect(source.get_output_port(), hold.get_input_port())
    builder.Connect(hold.get_output_port(), system.get_color_image_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.Initialize()
    own = system.GetMyContextFromRoot(simulator.get_context())
    assert system.get_task_inference_output_port().Eval(own).label == ""
    simulator.AdvanceTo(0.03)
    assert system.get_task_inference_output_port().Eval(own).label == "pick up the ripe tomato"
    calls = backend.calls
    simulator.AdvanceTo(0.3)  # classified once: the retries stop
    assert backend.calls == calls
