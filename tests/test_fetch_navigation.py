"""The grid planner (networkx A* on the occupancy graph) and the base trajectory; the robot
kinematics helpers the skills rely on."""
from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest

from models.fetch.robot import ARM8, CARRY, FetchKinematics
from scenarios.fetch.homes import OccupancyGrid, approach_point, make_episode
from skills.fetch.navigation import (
    GridPlanner,
    NavParams,
    evaluate_segments,
    make_segments,
)


@pytest.fixture(scope="module")
def home():
    ep = make_episode(900004)
    grid = OccupancyGrid(home=ep.home)
    return ep, grid, GridPlanner(grid=grid)


def test_planner_graph_is_a_networkx_graph_over_free_cells_only(home):
    _, grid, planner = home
    assert isinstance(planner.graph, nx.Graph)
    for node in list(planner.graph.nodes)[::50]:
        assert grid.is_free(planner.point(node))


def test_planned_path_reaches_every_receptacle_through_free_space_only(home):
    ep, grid, planner = home
    start = np.array(ep.start_pose[:2])
    for f in ep.home.furniture:
        target = (f.x, f.y, f.height)
        pts = planner.plan(start, target)
        assert pts is not None, f.name
        for a, b in zip(pts[:-1], pts[1:]):
            assert grid.segment_clear(a, b), (f.name, a, b)
        goal = pts[-1]
        # The goal is the free spot nearest the target, on the target's side of the walls.
        assert grid.segment_clear(goal, target[:2], grid=grid.walls)
        ap = approach_point(f, grid)
        assert math.hypot(goal[0] - f.x, goal[1] - f.y) <= math.hypot(ap[0] - f.x, ap[1] - f.y) + 0.15


def test_unreachable_target_gives_no_plan(home):
    ep, grid, planner = home
    x0, y0, x1, y1 = ep.home.bounds
    assert planner.plan(np.array(ep.start_pose[:2]), (x1 + 5.0, y1 + 5.0, 0.0)) is None


def test_base_trajectory_starts_at_rest_passes_the_waypoints_and_ends_facing_the_goal():
    pts = [np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([1.0, 2.0])]
    segs = make_segments(0.0, (0.0, 0.0, 0.5), pts, math.pi, NavParams())
    q0, v0 = evaluate_segments(segs, (0, 0, 0), 0.0)
    assert np.allclose(q0, (0, 0, 0.5)) and np.allclose(v0, 0)
    ends = [s.end[:2] for s in segs]
    assert any(np.allclose(e, (1.0, 0.0)) for e in ends)
    qf, vf = evaluate_segments(segs, (0, 0, 0), segs[-1].t1 + 1.0)
    assert np.allclose(qf[:2], (1.0, 2.0)) and np.allclose(vf, 0)
    assert abs((qf[2] - math.pi + math.pi) % (2 * math.pi) - math.pi) < 1e-9


def test_tool_ik_tolerates_measured_fingers_a_hair_past_their_limit():
    kin = FetchKinematics()
    q = np.zeros(15)
    for n, v in zip(ARM8, CARRY):
        q[kin.q_index[n]] = v
    q[13] = q[14] = 0.05 + 1e-7  # PD target at the limit; measured slightly beyond it
    assert kin.solve_tool_ik(q, (0.55, 0.0, 0.9), 0.0) is not None


def test_tool_ik_reports_points_beyond_the_arm():
    kin = FetchKinematics()
    assert kin.solve_tool_ik(np.zeros(15), (1.5, 0.0, 0.9), 0.0) is None


def _min_wall_distance(planner, pts):
    return min(planner._wall_distance_at(a + t * (b - a)) for a, b in zip(pts[:-1], pts[1:])
               for t in np.linspace(0.0, 1.0, 60))


def test_paths_keep_the_carried_arm_clear_of_walls_through_doorways():
    # Seed 900052: tv stand -> dining table through two doorways. On the occupancy grid alone
    # (inflated for the base, 0.40 m) the path passes 0.38 m from a door jamb and turns there;
    # the elbow, 0.49 m from the base axis in CARRY, hit the jamb and knocked the held block out.
    ep = make_episode(900052)
    grid = OccupancyGrid(home=ep.home)
    p = NavParams()
    careful = GridPlanner(grid=grid, wall_clearance=p.wall_clearance, wall_penalty=p.wall_penalty)
    plain = GridPlanner(grid=grid)
    for start, target in (((3.13, 3.57), (6.21, 6.5, 0.75)), ((6.43, 6.03), (3.07, 4.1, 0.54))):
        a = plain.plan(np.array(start), target)
        b = careful.plan(np.array(start), target)
        assert _min_wall_distance(plain, a) < 0.45
        assert _min_wall_distance(careful, b) >= 0.55
        for u, v in zip(b[:-1], b[1:]):
            assert grid.segment_clear(u, v)
        assert np.allclose(a[-1], b[-1])  # same goal spot
        def length(pts):
            return sum(np.linalg.norm(v - u) for u, v in zip(pts[:-1], pts[1:]))

        assert length(b) < 1.15 * length(a)  # not a long detour


def test_wall_clearance_keeps_every_receptacle_reachable(home):
    ep, grid, _ = home
    p = NavParams()
    careful = GridPlanner(grid=grid, wall_clearance=p.wall_clearance, wall_penalty=p.wall_penalty)
    start = np.array(ep.start_pose[:2])
    for f in ep.home.furniture:
        pts = careful.plan(start, (f.x, f.y, f.height))
        assert pts is not None, f.name
        for a, b in zip(pts[:-1], pts[1:]):
            assert grid.segment_clear(a, b), (f.name, a, b)


def test_the_goal_spot_keeps_the_arm_clear_of_a_door_jamb():
    # Seed 900160: the free spot nearest the desk's place spot is 0.40 m from a jamb; the
    # final turn there pinned the arm against the wall and the bottle was pushed out. An
    # equally near spot 0.6 m from the walls exists.
    from scenarios.fetch.homes import choose_place_spot

    ep = make_episode(900160)
    grid = OccupancyGrid(home=ep.home)
    p = NavParams()
    spot = choose_place_spot(ep, grid)
    plain = GridPlanner(grid=grid)
    careful = GridPlanner(grid=grid, wall_clearance=p.wall_clearance, wall_penalty=p.wall_penalty,
                          goal_wall_clearance=p.goal_wall_clearance, goal_slack=p.goal_slack)
    a = plain.plan(np.array((0.57, 2.07)), spot)[-1]
    b = careful.plan(np.array((0.57, 2.07)), spot)[-1]
    assert careful._wall_distance_at(a) < 0.45
    assert careful._wall_distance_at(b) >= p.goal_wall_clearance
    def d(g):
        return float(np.linalg.norm(g - np.asarray(spot[:2])))

    assert d(b) <= d(a) + p.goal_slack + 1e-9
    assert grid.segment_clear(b, spot[:2], grid=grid.walls)


def _grid(free: np.ndarray, res: float = 0.05) -> OccupancyGrid:
    """An occupancy grid with the given free cells (no walls: only `free` blocks the base)."""
    grid = OccupancyGrid.__new__(OccupancyGrid)
    grid.res, grid.x0, grid.y0 = res, 0.0, 0.0
    grid.nx, grid.ny = free.shape
    grid.free = free.copy()
    grid.walls = np.zeros_like(free)
    grid.occupied = ~free
    return grid


def _diagonal_gap(corridor: bool) -> np.ndarray:
    """Two free 5 x 5 pockets that touch only at a corner, between cells (5, 5) and (6, 6)
    (a diagonal gap between the blocked cells (5, 6) and (6, 5)); with `corridor`, also joined
    by a long way round."""
    free = np.zeros((20, 20), dtype=bool)
    free[1:6, 1:6] = True
    free[6:11, 6:11] = True
    if corridor:
        free[6:16, 1:3] = True
        free[14:16, 1:11] = True
        free[11:16, 8:10] = True
    return free


def _cells_of(planner, pts):
    return [planner.cell(p) for p in pts]


def test_no_step_of_the_planning_graph_cuts_a_blocked_corner(home):
    _, _, planner = home
    free = planner.free
    diagonal = 0
    for (i, j), (k, m) in planner.graph.edges:
        if i != k and j != m:
            diagonal += 1
            assert free[i, m] and free[k, j], ((i, j), (k, m))
    assert diagonal > 0


def test_the_planner_does_not_pass_a_diagonal_gap():
    planner = GridPlanner(grid=_grid(_diagonal_gap(corridor=False)))
    start, target = planner.point((3, 3)), (*planner.point((8, 8)), 0.0)
    assert not planner.graph.has_edge((5, 5), (6, 6))
    pts = planner.plan(start, target)
    # The goal is the reachable cell nearest the target: the first pocket's corner, not the
    # target's cell through the gap.
    assert pts is not None and _cells_of(planner, pts)[-1] == (5, 5)
    assert all(i < 6 and j < 6 for i, j in _cells_of(planner, pts))
    assert np.allclose(planner.goal_point(start, target), pts[-1])


def test_a_shortcut_does_not_pass_a_diagonal_gap_either():
    # The pockets are joined the long way round: the path takes it, and the straight line from
    # start to goal (through the gap's corner point, every cell on it free) is not a shortcut.
    planner = GridPlanner(grid=_grid(_diagonal_gap(corridor=True)))
    start, target = planner.point((3, 3)), (*planner.point((8, 8)), 0.0)
    pts = planner.plan(start, target)
    assert pts is not None and _cells_of(planner, pts)[-1] == (8, 8)
    assert len(pts) > 2 and max(i for i, _ in _cells_of(planner, pts)) >= 14


def test_segment_free_counts_every_cell_a_segment_touches():
    from scenarios.fetch.connectivity import segment_free

    free = _diagonal_gap(corridor=False)
    def c(i, j):
        return ((i + 0.5) * 0.05, (j + 0.5) * 0.05)

    assert segment_free(free, (0.0, 0.0), 0.05, c(1, 1), c(5, 3))
    assert not segment_free(free, (0.0, 0.0), 0.05, c(3, 3), c(8, 8))  # through the corner point
    assert not segment_free(free, (0.0, 0.0), 0.05, c(5, 5), c(6, 6))  # the diagonal step itself
    assert not segment_free(free, (0.0, 0.0), 0.05, c(5, 1), c(6, 6))  # through a blocked cell
    assert not segment_free(free, (0.0, 0.0), 0.05, c(1, 1), (-0.01, 0.06))  # off the grid


def _partition(groups) -> set[frozenset]:
    return {frozenset(map(tuple, g)) for g in groups}


@pytest.mark.parametrize("seed", range(5))
def test_labelled_free_space_is_what_the_planner_can_reach_on_random_grids(seed):
    from scenarios.fetch.connectivity import free_components

    free = np.random.default_rng(seed).random((25, 25)) > 0.35
    planner = GridPlanner(grid=_grid(free))
    labels, n = free_components(free)
    by_label = _partition(np.argwhere(labels == k) for k in range(1, n + 1))
    assert by_label == _partition(nx.connected_components(planner.graph))


def test_a_homes_navigable_component_is_what_the_planner_can_reach(home):
    from scenarios.fetch.homes import navigable_component

    ep, grid, planner = home
    start = np.array(ep.start_pose[:2])
    labelled = {tuple(ij) for ij in np.argwhere(navigable_component(grid, start))}
    assert labelled == nx.node_connected_component(planner.graph, planner.cell(start))
