"""One vector of named signals per sample, for timeseries.csv, plots and summaries.

Contact forces here are the plant's own contact results (point and hydroelastic): the
ground truth for evaluation, never fed back to the controller.
"""
from __future__ import annotations

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.multibody.plant import ContactResults
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import BasicVector, LeafSystem

from common.types import ARMS


def contact_forces_by_body(results: ContactResults, geometry_to_body: dict) -> tuple[dict, dict]:
    """From point and hydroelastic contacts: (net, peak) where net[body] is the net
    contact force (world frame, 3-vector) on each body index and peak[body] the largest
    magnitude of a single contact's force on it (what crushes an egg: a held egg pressed
    on a plate has a small net force but two large contact forces). Bodies without
    contact are absent."""
    forces: dict = {}
    peak: dict = {}

    def add(body, f):
        forces[body] = forces.get(body, np.zeros(3)) + f
        peak[body] = max(peak.get(body, 0.0), float(np.linalg.norm(f)))

    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        f_on_B = np.asarray(info.contact_force())  # force on body B, world frame
        add(int(info.bodyB_index()), f_on_B)
        add(int(info.bodyA_index()), -f_on_B)
    for i in range(results.num_hydroelastic_contacts()):
        info = results.hydroelastic_contact_info(i)
        surface = info.contact_surface()
        f_on_A = np.asarray(info.F_Ac_W().translational())  # on the body of geometry M
        body_m = geometry_to_body.get(surface.id_M())
        body_n = geometry_to_body.get(surface.id_N())
        if body_m is not None:
            add(body_m, f_on_A)
        if body_n is not None:
            add(body_n, -f_on_A)
    return forces, peak


def geometry_to_body_map(plant) -> dict:
    """Collision geometry id -> body index of every body of `plant` (for
    contact_forces_by_body: hydroelastic contacts name geometries, not bodies)."""
    out = {}
    for i in range(plant.num_bodies()):
        for gid in plant.GetCollisionGeometriesForBody(plant.get_body(BodyIndex(i))):
            out[gid] = i
    return out


class Telemetry(LeafSystem):
    """Samples the signals a user reads after a run.

    .. pydrake_system::

        name: Telemetry
        input_ports:
        - body_poses
        - contact_results
        - X_WD_left
        - X_WD_right
        - X_WC_left
        - X_WC_right
        - gripper_state
        - F_virtual_left
        - F_virtual_right
        - F_est_left
        - F_est_right
        - contact_peaks
        output_ports:
        - telemetry

    Columns are listed by ``columns()``: per arm desired (``*_des_*``), compliant
    (``*_cmd_*``) and measured (``*_act_*``) hand positions, the measured contact force
    on the gripper (``*_f_hand_*``, world frame: the true contact force), finger angle, the
    impedance law's virtual force (``*_f_virtual_*``) and the estimated external force
    (``*_f_est_*``); per tracked object the
    peak single-contact force magnitude on it (``*_force``), its position and its tilt
    (angle between its z axis and the world's, degrees). These are the values at the
    sample time. ``*_f_hand_peak`` (per arm: the largest |z| of the gripper's contact
    force) and ``*_force_peak`` (per object: the largest single-contact force) are the
    maxima at the plant's step over the interval since the previous sample, from
    ContactPeaks on ``contact_peaks`` ([left, right, objects...]); unconnected, they
    repeat the sampled values.
    """

    def __init__(self, *, plant, hand_bodies: dict[str, list], hand_frames: dict, objects: dict):
        super().__init__()
        self._plant = plant
        self._hand_frames = hand_frames
        self._hand_body_sets = {side: {int(b.index()) for b in hand_bodies[side]} for side in ARMS}
        self._objects = {name: int(body.index()) for name, body in objects.items()}
        self._geometry_to_body = geometry_to_body_map(plant)
        self._columns = []
        for side in ARMS:
            for kind in ("des", "cmd", "act"):
                self._columns += [f"{side}_{kind}_{a}" for a in "xyz"]
            self._columns += [f"{side}_f_hand_{a}" for a in "xyz"] + [f"{side}_finger", f"{side}_f_hand_peak"]
            self._columns += [f"{side}_f_virtual_{a}" for a in "xyz"] + [f"{side}_f_est_{a}" for a in "xyz"]
        for name in self._objects:
            self._columns += [f"{name}_force", f"{name}_force_peak", f"{name}_x", f"{name}_y", f"{name}_z",
                              f"{name}_tilt"]

        self._poses = self.DeclareAbstractInputPort("body_poses", Value([RigidTransform()]))
        self._contacts = self.DeclareAbstractInputPort("contact_results", Value(ContactResults()))
        self._desired = {s: self.DeclareAbstractInputPort(f"X_WD_{s}", Value(RigidTransform())) for s in ARMS}
        self._compliant = {s: self.DeclareAbstractInputPort(f"X_WC_{s}", Value(RigidTransform())) for s in ARMS}
        self._gripper_state = self.DeclareVectorInputPort("gripper_state", 2)
        self._virtual = {s: self.DeclareVectorInputPort(f"F_virtual_{s}", 3) for s in ARMS}
        self._estimate = {s: self.DeclareVectorInputPort(f"F_est_{s}", 3) for s in ARMS}
        self._peaks = self.DeclareVectorInputPort("contact_peaks", len(ARMS) + len(self._objects))
        self.DeclareVectorOutputPort("telemetry", len(self._columns), self._calc)

    def columns(self) -> list[str]:
        return list(self._columns)

    def _calc(self, context, output: BasicVector):
        poses = self._poses.Eval(context)
        forces, peak = contact_forces_by_body(self._contacts.Eval(context), self._geometry_to_body)
        fingers = self._gripper_state.Eval(context)
        peaks = self._peaks.Eval(context) if self._peaks.HasValue(context) else None
        row = []
        for i, side in enumerate(ARMS):
            body, X_BH = self._hand_frames[side]
            X_WH = poses[int(body.index())].multiply(X_BH)
            row += list(self._desired[side].Eval(context).translation())
            row += list(self._compliant[side].Eval(context).translation())
            row += list(X_WH.translation())
            f_hand = sum((forces[b] for b in self._hand_body_sets[side] if b in forces), np.zeros(3))
            row += list(f_hand) + [fingers[i], abs(f_hand[2]) if peaks is None else peaks[i]]
            row += list(self._virtual[side].Eval(context)) + list(self._estimate[side].Eval(context))
        for j, (name, b) in enumerate(self._objects.items()):
            z_axis = poses[b].rotation().matrix()[:, 2]
            tilt = float(np.degrees(np.arccos(np.clip(z_axis[2], -1.0, 1.0))))
            sampled = peak.get(b, 0.0)
            row += [sampled, sampled if peaks is None else peaks[len(ARMS) + j], *poses[b].translation(), tilt]
        output.SetFromVector(row)
