"""Assembles the Fetch's desired state for the plant's PD actuators from the skills' parts."""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import MatrixGain, Multiplexer

from models.fetch.robot import ARM8, BASE, FINGERS, HEAD, JOINTS

# The parts in input order: (port name, joints, whether the part carries velocities too).
PARTS = (("base_desired", BASE, True), ("head_desired", HEAD, False),
         ("arm_desired", ARM8, False), ("gripper_desired", FINGERS, False))


def command_matrix() -> np.ndarray:
    """P with desired_state = P @ [base_desired; head_desired; arm_desired; gripper_desired]:
    every position goes to its joint's index in JOINTS (actuator order), the base's
    velocities to theirs, every other desired velocity is zero."""
    n = len(JOINTS)
    index = {name: i for i, name in enumerate(JOINTS)}
    columns = []
    for _, joints, with_velocity in PARTS:
        columns += [index[j] for j in joints]
        if with_velocity:
            columns += [n + index[j] for j in joints]
    P = np.zeros((2 * n, len(columns)))
    P[columns, np.arange(len(columns))] = 1.0
    return P


class FetchCommandMux(Diagram):
    """[q_d; v_d] in actuator order (JOINTS) from the base, head, arm and finger targets.

    .. pydrake_system::

        name: command_mux
        input_ports:
        - base_desired
        - head_desired
        - arm_desired
        - gripper_desired
        output_ports:
        - desired_state

    `base_desired` is [x, y, yaw, vx, vy, vyaw]; the other parts are positions (their
    desired velocities are zero, so the PD's D term damps them). Drake's Multiplexer and
    MatrixGain (C++, a function of the inputs only), evaluated at every control sample. It
    replaces a Python LeafSystem with the same ports and values; the episode speed-up
    measured was negligible (paired CPU-time ratio 1.006).
    """

    def __init__(self):
        super().__init__()
        builder = DiagramBuilder()
        sizes = [len(joints) * (2 if with_velocity else 1) for _, joints, with_velocity in PARTS]
        mux = builder.AddNamedSystem("parts", Multiplexer(sizes))
        gain = builder.AddNamedSystem("to_actuator_order", MatrixGain(command_matrix()))
        builder.Connect(mux.get_output_port(0), gain.get_input_port())
        for k, (name, _, _) in enumerate(PARTS):
            builder.ExportInput(mux.get_input_port(k), name)
        builder.ExportOutput(gain.get_output_port(), "desired_state")
        builder.BuildInto(self)
        self.set_name("command_mux")
