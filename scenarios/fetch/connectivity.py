"""How the base moves between the cells of a free-space grid: the one rule behind the homes'
reachability (scenarios/fetch/homes.py: every receptacle reachable, the navigable component)
and the base planner's graph (skills/fetch/navigation.py: GridPlanner).

A step goes to any of the 8 neighbouring cells, but a diagonal step only where both cells
it passes between (its two orthogonal neighbours) are free too: it never cuts the corner of
a blocked cell. Every such diagonal step has an orthogonal detour through those cells, so two
free cells are connected exactly when a chain of orthogonal steps joins them: the connected
components are the 4-connected ones (`free_components`). A straight move between any two
points (the planner's shortcuts) follows the same rule: every cell it touches, at a corner
too, is free (`segment_free`; for a diagonal step between cell centres that is the step's
rule).
"""
from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

# The steps (di, dj) from a cell, each unordered pair of neighbours once (the other four
# steps are their reverses): two orthogonal, then two diagonal.
STEPS = ((1, 0), (0, 1), (1, 1), (1, -1))

# scipy.ndimage.label's structure for the components under STEPS: the 4 orthogonal neighbours.
COMPONENT_STRUCTURE = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], dtype=bool)


def allowed_steps(free: np.ndarray) -> Iterator[tuple[int, int, np.ndarray, np.ndarray]]:
    """The allowed steps between free cells, each once: (di, dj, rows, cols) for every step
    from (rows[k], cols[k]) to (rows[k] + di, cols[k] + dj) (both free; for a diagonal step
    both cells (rows + di, cols) and (rows, cols + dj) free as well)."""
    free = np.asarray(free, dtype=bool)
    n_i, n_j = free.shape
    rows, cols = (a.astype(int) for a in np.nonzero(free))
    for di, dj in STEPS:
        rows2, cols2 = rows + di, cols + dj
        ok = (rows2 >= 0) & (rows2 < n_i) & (cols2 >= 0) & (cols2 < n_j)
        ok[ok] = free[rows2[ok], cols2[ok]]
        if di and dj:
            ok[ok] = free[rows2[ok], cols[ok]] & free[rows[ok], cols2[ok]]
        yield di, dj, rows[ok], cols[ok]


def free_components(free: np.ndarray) -> tuple[np.ndarray, int]:
    """Connected components of the free cells under the allowed steps: (label per cell, 0
    where not free; the number of components)."""
    from scipy.ndimage import label

    labels, n = label(np.asarray(free, dtype=bool), structure=COMPONENT_STRUCTURE)
    return labels, int(n)


def segment_free(free: np.ndarray, origin, res: float, a, b) -> bool:
    """True when every cell that the straight segment a-b (world x, y [m]) touches is free:
    the cells of its end points and of both sides of each grid line it crosses, and all four
    cells around a cell corner it passes through. Cell (i, j) spans origin + res * [i, i + 1]
    x [j, j + 1]; cells outside the grid count as blocked."""
    free = np.asarray(free, dtype=bool)
    o = np.asarray(origin, dtype=float)[:2]
    pa = (np.asarray(a, dtype=float)[:2] - o) / res
    pb = (np.asarray(b, dtype=float)[:2] - o) / res
    d = pb - pa
    ts = [np.array([0.0, 1.0])]
    for axis in (0, 1):
        if d[axis] != 0.0:
            lo, hi = sorted((pa[axis], pb[axis]))
            ts.append((np.arange(math.ceil(lo), math.floor(hi) + 1) - pa[axis]) / d[axis])
    t = np.concatenate(ts)
    e = 1e-6  # [cells]: a point on a grid line or corner falls in each cell around it
    pts = (pa + t[:, None] * d)[:, None, :] + np.array([[-e, -e], [-e, e], [e, -e], [e, e]])
    ij = np.floor(pts.reshape(-1, 2)).astype(int)
    inside = (ij[:, 0] >= 0) & (ij[:, 0] < free.shape[0]) & (ij[:, 1] >= 0) & (ij[:, 1] < free.shape[1])
    return bool(inside.all() and free[ij[:, 0], ij[:, 1]].all())
