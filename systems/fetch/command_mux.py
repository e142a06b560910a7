"""Assembles the Fetch's desired state for the plant's PD actuators from the skills' parts."""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from models.fetch.robot import ARM8, BASE, FINGERS, HEAD, JOINTS


class FetchCommandMux(LeafSystem):
    """[q_d; v_d] in actuator order (JOINTS) from the base, head, arm and finger targets.

    .. pydrake_system::

        name: FetchCommandMux
        input_ports:
        - base_desired
        - head_desired
        - arm_desired
        - gripper_desired
        output_ports:
        - desired_state

    `base_desired` is [x, y, yaw, vx, vy, vyaw]; the other parts are positions (their
    desired velocities are zero, so the PD's D term damps them).
    """

    def __init__(self):
        super().__init__()
        self._base = self.DeclareVectorInputPort("base_desired", 2 * len(BASE))
        self._head = self.DeclareVectorInputPort("head_desired", len(HEAD))
        self._arm = self.DeclareVectorInputPort("arm_desired", len(ARM8))
        self._grip = self.DeclareVectorInputPort("gripper_desired", len(FINGERS))
        index = {n: i for i, n in enumerate(JOINTS)}
        self._ib = [index[n] for n in BASE]
        self._ih = [index[n] for n in HEAD]
        self._ia = [index[n] for n in ARM8]
        self._ig = [index[n] for n in FINGERS]
        # A function of the inputs only (no time, state or parameters).
        self._desired_state = self.DeclareVectorOutputPort("desired_state", 2 * len(JOINTS), self._calc,
                                                           prerequisites_of_calc={self.all_input_ports_ticket()})

    def get_base_desired_input_port(self):
        return self._base

    def get_head_desired_input_port(self):
        return self._head

    def get_arm_desired_input_port(self):
        return self._arm

    def get_gripper_desired_input_port(self):
        return self._grip

    def get_desired_state_output_port(self):
        return self._desired_state

    def _calc(self, context, output: BasicVector):
        n = len(JOINTS)
        x = np.zeros(2 * n)
        b = self._base.Eval(context)
        x[self._ib] = b[:len(BASE)]
        x[[n + i for i in self._ib]] = b[len(BASE):]
        x[self._ih] = self._head.Eval(context)
        x[self._ia] = self._arm.Eval(context)
        x[self._ig] = self._grip.Eval(context)
        output.SetFromVector(x)
