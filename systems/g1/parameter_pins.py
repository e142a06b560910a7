"""ParameterPins: fixed overrides on the ControlParameters that retrieval selected (e.g. a
baseline's fixed gains with the retrieved gripper angle, `app.py run --gains`).
"""
from __future__ import annotations

from pydrake.common.value import Value
from pydrake.systems.framework import LeafSystem

from common.types import ControlParameters


class ParameterPins(LeafSystem):
    """Applies fixed overrides (``pins``) to the control parameters on its input.

    .. pydrake_system::

        name: ParameterPins
        input_ports:
        - control_parameters
        output_ports:
        - control_parameters
    """

    def __init__(self, *, pins, model_value: ControlParameters):
        super().__init__()
        self._pins = pins
        self._in = self.DeclareAbstractInputPort("control_parameters", Value(model_value))
        self.DeclareAbstractOutputPort(
            "control_parameters", lambda: Value(model_value),
            lambda context, value: value.set_value(self._pins(self._in.Eval(context))))
