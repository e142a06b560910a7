"""ContactPeaks: the largest true contact forces between two telemetry samples, resolved at
the plant's time step (telemetry samples at 25 Hz, the plant steps at 100 Hz; a contact
peak that lasts one step would fall between samples).

The folding is plain Python (`window_index`, `fold_peaks`, `peak_values`); the system only
reads the plant's cached contact results in a periodic discrete update at the plant's
step and keeps the running maxima in discrete state. Forces are the plant's own contact
results (point and hydroelastic), as Telemetry's: evaluation only, never fed back.
"""
from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import Value
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import BasicVector, LeafSystem

from common.types import ARMS
from systems.g1.telemetry import contact_forces_by_body, geometry_to_body_map

# Times within this fraction of a window of a sample time belong to the window that sample
# closes (periodic event times are k * period in floating point).
_WINDOW_TOLERANCE = 1e-6


def window_index(t: float, window: float) -> int:
    """The index k of the telemetry window (t_{k-1}, t_k] holding time t, t_k = k * window;
    t = 0 is window 0 (the first sample)."""
    return max(0, math.ceil(t / window - _WINDOW_TOLERANCE))


def fold_peaks(stored_window: int, stored, window: int, current) -> np.ndarray:
    """The running maxima of window `window` after seeing `current`: element-wise max with
    `stored` when it belongs to the same window, else `current` alone (a new window)."""
    current = np.asarray(current, dtype=float)
    if int(stored_window) != int(window):
        return current.copy()
    return np.maximum(np.asarray(stored, dtype=float), current)


def peak_values(forces: dict, peak: dict, hand_body_sets: dict, object_bodies: list[int]) -> np.ndarray:
    """[|f_z| of the net contact force on each arm's gripper (ARMS order), the largest
    single-contact force on each object] from contact_forces_by_body's (net, peak): the
    quantities Telemetry samples as ``{side}_f_hand_z`` (its magnitude) and ``{name}_force``."""
    hands = [abs(float(sum((forces[b][2] for b in hand_body_sets[side] if b in forces), 0.0))) for side in ARMS]
    return np.array(hands + [peak.get(b, 0.0) for b in object_bodies], dtype=float)


class ContactPeaks(LeafSystem):
    """Keeps the largest hand and object contact forces since the previous telemetry sample.

    .. pydrake_system::

        name: ContactPeaks
        input_ports:
        - contact_results
        output_ports:
        - peaks

    ``contact_results``: the plant's ContactResults (cached by the plant; evaluated once
    per step). ``peaks``: [left hand, right hand, each object in `objects` order]: per arm
    the largest |z| component of the net contact force on its gripper bodies, per object the
    largest single-contact force magnitude [N], over the telemetry window (t_{k-1}, t_k]
    that holds the current time, the current contact results included (so a sample's peak
    is never below the sampled value). The window restarts after each sample time t_k =
    k * ``window``.

    Events: a periodic discrete update at ``period`` (the plant's time step, offset 0)
    folds the contact results of the current state into the window's maxima. State:
    [window index, peaks...].
    """

    def __init__(self, *, plant, hand_bodies: dict[str, list], objects: dict, period: float, window: float,
                 name: str = "contact_peaks"):
        """
        Args:
            plant: the simulation MultibodyPlant (its collision geometries map to bodies).
            hand_bodies: side -> the gripper's bodies (palm, fingers), as for Telemetry.
            objects: name -> body of each tracked object, as for Telemetry.
            period: the plant's time step [s].
            window: the telemetry logger's period [s] (a multiple of `period`).
        """
        super().__init__()
        if not (period > 0.0) or not (window >= period):
            raise ValueError(f"ContactPeaks: needs 0 < period <= window, got period={period}, window={window}")
        self.set_name(name)
        self._window = float(window)
        self._geometry_to_body = geometry_to_body_map(plant)
        self._hand_body_sets = {side: {int(b.index()) for b in hand_bodies[side]} for side in ARMS}
        self._object_bodies = [int(body.index()) for body in objects.values()]
        n = len(ARMS) + len(self._object_bodies)
        self._contacts = self.DeclareAbstractInputPort("contact_results", Value(ContactResults()))
        self._state = self.DeclareDiscreteState(np.zeros(1 + n))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort(
            "peaks", n, self._calc,
            prerequisites_of_calc={self.time_ticket(), self.xd_ticket(),
                                   self._contacts.ticket()})

    def _current(self, context) -> np.ndarray:
        forces, peak = contact_forces_by_body(self._contacts.Eval(context), self._geometry_to_body)
        return peak_values(forces, peak, self._hand_body_sets, self._object_bodies)

    def _folded(self, context) -> tuple[int, np.ndarray]:
        x = context.get_discrete_state(self._state).value()
        k = window_index(context.get_time(), self._window)
        return k, fold_peaks(int(x[0]), x[1:], k, self._current(context))

    def _update(self, context, discrete_state):
        k, peaks = self._folded(context)
        discrete_state.get_mutable_vector(self._state).SetFromVector(np.concatenate([[k], peaks]))

    def _calc(self, context, output: BasicVector):
        output.SetFromVector(self._folded(context)[1])
