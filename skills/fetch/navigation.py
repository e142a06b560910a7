"""Base navigation for the Fetch, plain Python: nearest free goal, networkx A* on the
occupancy grid graph (paying for cells near walls, so the arm in CARRY, which reaches past
the base footprint, keeps clear of walls and door jambs), shortcut smoothing, and a
time-parameterised (x, y, yaw) trajectory for the base's PD actuators.
systems/fetch/navigation.py (FetchNavigation) runs it.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import networkx as nx
import numpy as np

from common.angles import wrap_angle
from scenarios.fetch.connectivity import allowed_steps, free_components, segment_free
from scenarios.fetch.homes import OccupancyGrid
from skills.fetch.types import BaseSegment


@dataclass(frozen=True, kw_only=True)
class NavParams:
    # Cruise speed [m/s] and yaw rate [rad/s] of the base trajectory (a scenario's
    # nav_speed / nav_yaw_rate: the same names from the YAML on).
    nav_speed: float = 0.6
    nav_yaw_rate: float = 1.2
    # Planning graph cell size [m] (a multiple of the occupancy grid's 0.05 m; coarser grids
    # lose the narrow free bands in front of furniture that stands near a wall).
    plan_res: float = 0.05
    # Goal search: only free cells within this distance of the target point are goals [m].
    max_goal_distance: float = 2.5
    # Success tolerance on the final base position [m] and yaw [rad].
    tol_position: float = 0.08
    tol_yaw: float = 0.1
    # ... and on the head's pan / tilt [rad] (the view must be settled when the agent looks).
    tol_head: float = 0.03
    # Extra time after the plan before giving up on the tolerance [s].
    settle_timeout: float = 3.0
    # Head tilt while driving [rad] (positive looks down).
    driving_tilt: float = 0.45
    # Event period [s].
    period: float = 0.02
    # Clearance from walls the planner keeps where it can [m]: the arm in CARRY reaches
    # 0.49 m from the base axis at 1.1 - 1.45 m height (elbow, upper arm), above every piece
    # of furniture but not the walls, while the occupancy grid is inflated by only 0.40 m
    # (the base), so a turn in place next to a wall or a door jamb swings the elbow into it
    # (seed 900052: the held object was knocked out of the fingers). Paths pay for cells
    # closer to a wall face than this (wall_penalty: the extra cost per metre at a wall,
    # falling linearly to 0 at wall_clearance), so they keep to the middle of doorways (0.55 m
    # from each jamb), and shortcuts may not come closer to a wall than the A* cells they
    # replace.
    wall_clearance: float = 0.60
    wall_penalty: float = 3.0
    # The goal spot: where the base turns to face the target. One closer to a wall face than
    # goal_wall_clearance (the arm's 0.49 m reach and some tracking error) is replaced by the
    # nearest spot clear of the walls at most goal_slack farther from the target, if any
    # (seed 900160: the final turn beside a door jamb pinned the arm against the wall and the
    # held bottle was pushed out of the fingers). The slack keeps the target within the
    # expert's and the arm's reach (0.8 m).
    goal_wall_clearance: float = 0.52
    goal_slack: float = 0.10



class GridPlanner:
    """networkx graph over the free cells of an occupancy grid (coarsened to `res`), its
    edges the allowed steps of scenarios/fetch/connectivity.py (8 neighbours, no diagonal
    step past a blocked cell's corner), A* with the Euclidean heuristic. With `wall_clearance` > 0 an edge costs up to
    (1 + `wall_penalty`) times its length where it passes closer to a wall face than that,
    and shortcuts keep the clearance of the path they replace (NavParams.wall_clearance).
    With `goal_wall_clearance` > 0 a goal spot closer to a wall than that gives way to one
    clear of the walls at most `goal_slack` farther from the target."""

    def __init__(self, *, grid: OccupancyGrid, res: float = 0.05, wall_clearance: float = 0.0,
                 wall_penalty: float = 0.0, goal_wall_clearance: float = 0.0, goal_slack: float = 0.0):
        from scipy.ndimage import distance_transform_edt

        self.grid = grid
        k = max(1, int(round(res / grid.res)))
        self.k, self.res = k, grid.res * k
        nx_c, ny_c = grid.nx // k, grid.ny // k
        free = grid.free[: nx_c * k, : ny_c * k].reshape(nx_c, k, ny_c, k).all(axis=(1, 3))
        self.free = free
        self.x0, self.y0 = grid.x0, grid.y0
        # Distance from each occupancy-grid cell centre to the nearest wall face [m] (to the
        # nearest wall cell's centre, less half a cell).
        self.wall_distance = np.maximum(distance_transform_edt(~grid.walls) * grid.res - 0.5 * grid.res, 0.0)
        self.wall_clearance = wall_clearance
        self.goal_wall_clearance, self.goal_slack = goal_wall_clearance, goal_slack
        wd = self.wall_distance[: nx_c * k, : ny_c * k].reshape(nx_c, k, ny_c, k).min(axis=(1, 3))
        pen = (wall_penalty * np.clip(1.0 - wd / wall_clearance, 0.0, 1.0) if wall_clearance > 0
               else np.zeros_like(wd))
        self._pen = pen

    @functools.cached_property
    def graph(self) -> nx.Graph:
        """The planning graph, built on first use (the kinematic generator needs only the goal
        spot, goal_point, which does not)."""
        free, pen = self.free, self._pen
        g = nx.Graph()
        rows, cols = (a.astype(int) for a in np.nonzero(free))
        g.add_nodes_from(zip(rows.tolist(), cols.tolist()))
        for di, dj, rows, cols in allowed_steps(free):
            rows2, cols2 = rows + di, cols + dj
            cost = math.hypot(di, dj) * self.res * (1.0 + 0.5 * (pen[rows, cols] + pen[rows2, cols2]))
            g.add_weighted_edges_from(
                (a, b, float(c)) for a, b, c in zip(zip(rows.tolist(), cols.tolist()),
                                                     zip(rows2.tolist(), cols2.tolist()), cost.tolist()))
        return g

    @functools.cached_property
    def main(self) -> set:
        """The home's navigable area: the largest connected component of the graph (a start
        outside the graph snaps to it, never to an isolated pocket)."""
        g = self.graph
        return max(nx.connected_components(g), key=len) if g.number_of_nodes() else set()

    @functools.cached_property
    def _components(self) -> tuple[np.ndarray, int]:
        """Connected components of the free cells under the graph's steps
        (connectivity.free_components): (label per cell, 0 where not free; the label of the
        largest component, 0 if none)."""
        labels, n = free_components(self.free)
        if n == 0:
            return labels, 0
        sizes = np.bincount(labels.ravel())[1:]
        return labels, int(np.argmax(sizes)) + 1

    def goal_point(self, p_start, p_target, *, max_goal_distance: float = 2.5) -> np.ndarray | None:
        """The point `plan` ends at (the centre of the goal cell of goal_for, from the same
        start cell) without planning the path: the connected components come from labelling
        the free cells under the graph's steps, not from the graph. None where `plan`
        returns None."""
        labels, main = self._components
        start = self.cell(p_start)
        if not self.free[start]:
            if main == 0:
                return None
            start = self.nearest_node(p_start, within=np.argwhere(labels == main))
            if np.linalg.norm(self.point(start) - np.asarray(p_start[:2])) > 0.5:
                return None
        reachable = np.argwhere(labels == labels[start])
        goal = self.goal_for(start, p_target, max_goal_distance, reachable=reachable)
        return None if goal is None else self.point(goal)

    def point(self, ij) -> np.ndarray:
        return np.array([self.x0 + (ij[0] + 0.5) * self.res, self.y0 + (ij[1] + 0.5) * self.res])

    def cell(self, p) -> tuple[int, int]:
        i = int(math.floor((p[0] - self.x0) / self.res))
        j = int(math.floor((p[1] - self.y0) / self.res))
        return (min(max(i, 0), self.free.shape[0] - 1), min(max(j, 0), self.free.shape[1] - 1))

    def centres(self, cells: np.ndarray) -> np.ndarray:
        """Centres (x, y) [m] of an N x 2 array of cells (i, j)."""
        return np.stack([self.x0 + (cells[:, 0] + 0.5) * self.res, self.y0 + (cells[:, 1] + 0.5) * self.res], 1)

    def nearest_node(self, p, *, within=None) -> tuple[int, int] | None:
        """The graph node nearest to p (optionally restricted to a node set or an N x 2 array
        of cells; the first of equally near ones in that order)."""
        nodes = np.array(list(within if within is not None else self.graph.nodes))
        if len(nodes) == 0:
            return None
        centres = self.centres(nodes)
        return tuple(int(v) for v in nodes[int(np.argmin(np.linalg.norm(centres - np.asarray(p[:2]), axis=1)))])

    def goal_for(self, start: tuple[int, int], p_target, max_distance: float, *,
                 reachable=None) -> tuple[int, int] | None:
        """The reachable free node nearest to the target, seen from the target without
        crossing a wall (so not the other side of a wall); with a goal wall clearance, one
        clear of the walls at most `goal_slack` farther instead of one close to a wall.
        `reachable`: the nodes of start's component (default: from the graph)."""
        if reachable is None:
            reachable = nx.node_connected_component(self.graph, start)
        nodes = np.array(list(reachable))
        centres = self.centres(nodes)
        d = np.linalg.norm(centres - np.asarray(p_target[:2]), axis=1)
        order = np.argsort(d)
        first = None
        for k in order:
            if d[k] > max_distance:
                break
            if self.grid.segment_clear(centres[k], p_target[:2], grid=self.grid.walls):
                first = k
                break
        if first is None:
            return None
        if self.goal_wall_clearance > 0 and self._wall_distance_at(centres[first]) < self.goal_wall_clearance:
            # The base turns in place at the goal: the arm would swing into the wall. A spot
            # at most `goal_slack` farther from the target, clear of the walls, if there is one.
            for k in order:
                if d[k] > min(d[first] + self.goal_slack, max_distance):
                    break
                if (self._wall_distance_at(centres[k]) >= self.goal_wall_clearance
                        and self.grid.segment_clear(centres[k], p_target[:2], grid=self.grid.walls)):
                    return tuple(int(v) for v in nodes[k])
        return tuple(int(v) for v in nodes[first])

    def plan(self, p_start, p_target, *, max_goal_distance: float = 2.5) -> list[np.ndarray] | None:
        """Waypoints from p_start to the free point nearest p_target (first = p_start)."""
        start = self.cell(p_start)
        if start not in self.graph:
            start = self.nearest_node(p_start, within=self.main)
            if start is None or np.linalg.norm(self.point(start) - np.asarray(p_start[:2])) > 0.5:
                return None
        goal = self.goal_for(start, p_target, max_goal_distance)
        if goal is None:
            return None
        def heuristic(a, b):
            return self.res * math.hypot(a[0] - b[0], a[1] - b[1])

        cells = nx.astar_path(self.graph, start, goal, heuristic=heuristic, weight="weight")
        pts = [np.asarray(p_start[:2], dtype=float)] + [self.point(c) for c in cells[1:]]
        if len(pts) == 1:
            pts.append(self.point(goal))
        return self.shortcut(pts)

    def shortcut(self, pts: list[np.ndarray]) -> list[np.ndarray]:
        """Drops waypoints while the straight segment stays in free space (every cell it
        touches free, as for the graph's steps: connectivity.segment_free) and (with a wall
        clearance) no closer to a wall than the waypoints it replaces, or than
        `wall_clearance`."""
        out = [pts[0]]
        i = 0
        free, origin = self.grid.free, (self.grid.x0, self.grid.y0)
        near_wall = [self._wall_distance_at(p) for p in pts]
        while i < len(pts) - 1:
            j = len(pts) - 1
            while j > i + 1 and not (segment_free(free, origin, self.grid.res, pts[i], pts[j])
                                     and self._keeps_wall_clearance(pts[i], pts[j], min(near_wall[i:j + 1]))):
                j -= 1
            out.append(pts[j])
            i = j
        return out

    def _wall_distance_at(self, p) -> float:
        return float(self.wall_distance[self.grid.cell(p)])

    def _keeps_wall_clearance(self, a, b, path_min: float) -> bool:
        if self.wall_clearance <= 0:
            return True
        need = min(self.wall_clearance, path_min) - 1e-6
        n = max(2, int(np.linalg.norm(np.subtract(b, a)) / (0.5 * self.grid.res)) + 1)
        for t in np.linspace(0.0, 1.0, n):
            if self._wall_distance_at(np.asarray(a) + t * (np.asarray(b) - np.asarray(a))) < need:
                return False
        return True




def make_segments(t0: float, start_pose, waypoints, final_yaw: float, p: NavParams) -> tuple[BaseSegment, ...]:
    """Turn-then-drive segments through the waypoints, then a final turn."""
    segs = []
    x, y, yaw = start_pose
    t = t0
    for w in waypoints[1:]:
        dx, dy = w[0] - x, w[1] - y
        dist = math.hypot(dx, dy)
        if dist < 1e-3:
            continue
        heading = yaw + wrap_angle(math.atan2(dy, dx) - yaw)
        dt = max(0.2, 1.5 * abs(heading - yaw) / p.nav_yaw_rate)
        segs.append(BaseSegment(t0=t, t1=t + dt, start=(x, y, yaw), end=(x, y, heading)))
        t += dt
        dt = max(0.3, 1.5 * dist / p.nav_speed)
        segs.append(BaseSegment(t0=t, t1=t + dt, start=(x, y, heading), end=(float(w[0]), float(w[1]), heading)))
        t += dt
        x, y, yaw = float(w[0]), float(w[1]), heading
    target_yaw = yaw + wrap_angle(final_yaw - yaw)
    dt = max(0.2, 1.5 * abs(target_yaw - yaw) / p.nav_yaw_rate)
    segs.append(BaseSegment(t0=t, t1=t + dt, start=(x, y, yaw), end=(x, y, target_yaw)))
    return tuple(segs)



def evaluate_segments(segments, hold, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Desired (x, y, yaw) and velocity at time t (cubic time scaling, zero end velocity)."""
    if not segments:
        return np.array(hold, dtype=float), np.zeros(3)
    if t >= segments[-1].t1:
        return np.array(segments[-1].end, dtype=float), np.zeros(3)
    for s in segments:
        if t < s.t1:
            if t < s.t0:
                return np.array(s.start, dtype=float), np.zeros(3)
            T = s.t1 - s.t0
            tau = (t - s.t0) / T
            sig = 3 * tau ** 2 - 2 * tau ** 3
            dsig = (6 * tau - 6 * tau ** 2) / T
            a, b = np.array(s.start), np.array(s.end)
            return a + sig * (b - a), dsig * (b - a)
    return np.array(segments[-1].end, dtype=float), np.zeros(3)
