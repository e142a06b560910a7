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
        length = lambda pts: sum(np.linalg.norm(v - u) for u, v in zip(pts[:-1], pts[1:]))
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
    d = lambda g: float(np.linalg.norm(g - np.asarray(spot[:2])))
    assert d(b) <= d(a) + p.goal_slack + 1e-9
    assert grid.segment_clear(b, spot[:2], grid=grid.walls)
