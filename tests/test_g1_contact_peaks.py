"""ContactPeaks: the window arithmetic, and on a tiny plant (a box dropped on a plate) that
its peak is never below the sampled contact force and catches the impact between samples."""
import numpy as np
import pytest
from pydrake.geometry import AddContactMaterial, Box, ProximityProperties
from pydrake.math import RigidTransform
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from systems.g1.contact_peaks import ContactPeaks, fold_peaks, peak_values, window_index
from systems.g1.telemetry import contact_forces_by_body, geometry_to_body_map


def test_window_index_closes_each_window_at_its_sample_time():
    assert window_index(0.0, 0.04) == 0
    assert window_index(0.01, 0.04) == 1 and window_index(0.04, 0.04) == 1
    assert window_index(40 * 0.001, 0.04) == 1  # floating-point sample times stay in their window
    assert window_index(0.05, 0.04) == 2 and window_index(0.08, 0.04) == 2


def test_fold_keeps_the_max_within_a_window_and_restarts_after_it():
    peaks = fold_peaks(1, [3.0, 0.0], 1, [1.0, 2.0])
    assert peaks.tolist() == [3.0, 2.0]
    assert fold_peaks(1, peaks, 2, [0.5, 0.1]).tolist() == [0.5, 0.1]


def test_peak_values_are_abs_z_of_the_net_hand_force_and_the_largest_object_contact():
    forces = {1: np.array([0.0, 0.0, -4.0]), 2: np.array([1.0, 0.0, 1.0]), 7: np.array([0.0, 0.0, 2.0])}
    peak = {7: 5.0}
    values = peak_values(forces, peak, {"left": {9}, "right": {1, 2}}, [7, 8])
    assert values.tolist() == [0.0, 3.0, 5.0, 0.0]


def test_bad_periods_are_refused():
    with pytest.raises(ValueError):
        ContactPeaks(plant=None, hand_bodies={}, objects={}, period=0.04, window=0.01)


def _drop_world():
    """A 0.2 kg box dropped 2 cm onto a welded plate (point contact), stepped at 1 ms."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.001, contact_model="point"), builder)
    props = ProximityProperties()
    AddContactMaterial(dissipation=5.0, point_stiffness=2e4, friction=CoulombFriction(0.5, 0.5), properties=props)
    plate = plant.AddRigidBody("plate", SpatialInertia.SolidBoxWithMass(1.0, 0.3, 0.3, 0.02))
    plant.RegisterCollisionGeometry(plate, RigidTransform(), Box(0.3, 0.3, 0.02), "plate", props)
    plant.WeldFrames(plant.world_frame(), plate.body_frame())
    box = plant.AddRigidBody("box", SpatialInertia.SolidBoxWithMass(0.2, 0.05, 0.05, 0.05))
    plant.RegisterCollisionGeometry(box, RigidTransform(), Box(0.05, 0.05, 0.05), "box", props)
    plant.Finalize()
    plant.SetDefaultFreeBodyPose(box, RigidTransform([0.0, 0.0, 0.01 + 0.025 + 0.02]))
    return builder, plant, box


def test_peak_at_the_plant_step_is_never_below_the_sample_and_catches_the_impact():
    builder, plant, box = _drop_world()
    window = 0.02
    peaks = builder.AddSystem(ContactPeaks(plant=plant, hand_bodies={"left": [], "right": []},
                                           objects={"box": box}, period=0.001, window=window))
    builder.Connect(plant.get_contact_results_output_port(), peaks.GetInputPort("contact_results"))
    log = LogVectorOutput(peaks.GetOutputPort("peaks"), builder, publish_period=window)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.6)
    data = log.FindLog(simulator.get_context()).data()[2]  # [left, right, box]
    # The sampled value at the end: the box sits on the plate (about its weight).
    context = plant.GetMyContextFromRoot(simulator.get_context())
    _, peak = contact_forces_by_body(plant.get_contact_results_output_port().Eval(context),
                                     geometry_to_body_map(plant))
    sampled = peak.get(int(box.index()), 0.0)
    assert data[-1] >= sampled - 1e-9 and 0.5 * 0.2 * 9.81 < sampled < 2 * 0.2 * 9.81
    # The impact peak is well above the weight, and windows later fall back to the weight.
    assert data.max() > 3 * sampled
    assert data[-1] < 2 * sampled
