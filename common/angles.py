"""Angle arithmetic shared by the floors above."""
from __future__ import annotations

import math


def wrap_angle(a: float) -> float:
    """`a` wrapped to [-pi, pi) [rad]; +pi and -pi both give -pi.

    The same as pydrake.math.wrap_to(a, -pi, pi) except within rounding of a multiple of
    2 pi (wrap_to(1e-17) is 1e-17, this 0.0; wrap_to keeps -0.0), which is why the Fetch's
    navigation, grasp yaws and kinematic episodes keep this form: their saved episodes are
    bit-for-bit reproducible with it.
    """
    return (a + math.pi) % (2 * math.pi) - math.pi
