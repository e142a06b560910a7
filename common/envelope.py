"""The safety envelope every gain and gripper angle must lie in, wherever it comes from
(database, --gains, scenario, calibration). One place, so the database schema and the
controller reject the same things.

K and D are in the databases' scale (the HumanoidVLM paper's units; see
systems/g1/impedance.py for the one documented mapping to SI).
"""
from __future__ import annotations

import math

from common.errors import UserError

# Translational stiffness per axis, paper scale: strictly positive, at most this.
K_MAX = 20.0
# Translational damping per axis, paper scale: strictly positive, at most this.
D_MAX = 10.0
# Finger joint limits of the G1 two-finger gripper, radians (models/g1/gripper.yaml).
# Lower = fully open, upper = fingertips touching.
GRIPPER_OPEN = -0.30
GRIPPER_CLOSED = 0.45


def check_gain_vector(values, *, name: str, upper: float, where: str) -> tuple[float, float, float]:
    """Returns `values` as a 3-tuple of floats, or raises UserError naming `where` and `name`."""
    try:
        v = tuple(float(x) for x in values)
    except (TypeError, ValueError):
        raise UserError(f"{where}: {name} must be three numbers, got {values!r}") from None
    if len(v) != 3:
        raise UserError(f"{where}: {name} must have 3 entries [x, y, z], got {len(v)}")
    for axis, x in zip("xyz", v):
        if not math.isfinite(x) or x <= 0.0 or x > upper:
            raise UserError(f"{where}: {name}{axis}={x!r} outside (0, {upper}]")
    return v


def check_gripper_angle(angle, *, where: str) -> float:
    """Returns `angle` as float, or raises UserError naming `where`."""
    try:
        a = float(angle)
    except (TypeError, ValueError):
        raise UserError(f"{where}: gripper angle must be a number, got {angle!r}") from None
    if not math.isfinite(a) or not (GRIPPER_OPEN <= a <= GRIPPER_CLOSED):
        raise UserError(f"{where}: gripper angle {a!r} outside [{GRIPPER_OPEN}, {GRIPPER_CLOSED}] rad")
    return a
