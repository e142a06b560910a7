"""The Fetch episode's stage and dead-loop rules, plain Python: used by the physics episode's
EpisodeMonitor (systems/fetch/monitor.py) and the kinematic episode generator
(diagrams/fetch/kinematic_episode.py), so both end an episode for the same reasons.

Stages: at_object once the base stands within STAGE_RADIUS of the target object; holding once
it is held; at_goal once, holding it, the base stands within STAGE_RADIUS of the goal
receptacle's placement rectangle. A dead loop: the same action with the same arguments
`repeats` times in a row, or `limit` decisions without reaching a new stage.
"""
from __future__ import annotations

import math

STAGE_RADIUS = 1.0  # [m]


def rect_distance(f, p) -> float:
    """Horizontal distance from p to a furniture's placement rectangle (0 inside)."""
    u = f.to_local(p)
    x0, y0, x1, y1 = f.surface_extent()
    dx = max(x0 - u[0], 0.0, u[0] - x1)
    dy = max(y0 - u[1], 0.0, u[1] - y1)
    return math.hypot(dx, dy)


def repeated_action(keys, repeats: int) -> str:
    """The dead-loop reason when the last `repeats` action keys are one action with the same
    arguments, else ""."""
    if len(keys) >= repeats and len(set(keys[-repeats:])) == 1:
        return f"the same action {keys[-1][0]} with the same arguments {repeats} times in a row"
    return ""


def no_progress(steps: int, last_progress: int, limit: int) -> str:
    """The dead-loop reason after `limit` decisions without a new stage, else ""."""
    return f"{limit} decisions without reaching a new stage" if steps - last_progress >= limit else ""
