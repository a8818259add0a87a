"""A goal-seeking leader's route round the known obstacles (planning/route.py,
`planner.route`): the shortest way through an opening off the line to the goal,
and, in a swarm, the wall the paper's straight-steering leader stalls at."""

import numpy as np
import pytest

import swarm_mj
from swarm_mj.planning.obstacles import ObstacleSet, nearest_points
from swarm_mj.planning.route import Route
from swarm_mj.scenario import from_dict

CLEARANCE = 0.4


def wall_with_opening(at: float, width: float = 2.0, x: float = 5.0) -> ObstacleSet:
    """A wall along y at `x` (0.2 m thick, 3 m high, y in [-8, 8]) with one
    opening of `width` centred on y = `at`."""
    lo, hi = at - width / 2, at + width / 2
    spans = [(-8.0, lo), (hi, 8.0)]
    center = np.array([[x, (a + b) / 2, 1.5] for a, b in spans])
    half = np.array([[0.1, (b - a) / 2, 1.5] for a, b in spans])
    return ObstacleSet(center, half, np.zeros((0, 3)), np.zeros(0), np.zeros(0))


def follow(route: Route, start: np.ndarray, step: float = 0.1, limit: int = 2000) -> np.ndarray:
    """The points a leader flying `step` m an iteration towards its aim visits."""
    x, path = np.array(start, float), [np.array(start, float)]
    for _ in range(limit):
        aim = route.aim(x, 1.0)
        d = aim - x
        n = np.linalg.norm(d)
        x = aim.copy() if n <= step else x + d / n * step
        path.append(x.copy())
        if np.linalg.norm(x - route.goal) < 1e-9:
            break
    return np.array(path)


@pytest.mark.parametrize("opening", [-5.0, -2.5, 0.0, 3.0, 6.0])
def test_the_route_goes_through_the_opening_by_the_shortest_way(opening):
    start, goal = np.array([0.0, 0.0, 1.5]), np.array([10.0, 0.0, 1.5])
    obstacles = wall_with_opening(opening)
    route = Route(goal, obstacles, CLEARANCE, start[None])
    path = follow(route, start)
    assert np.linalg.norm(path[-1] - goal) < 1e-9, "the leader did not reach the goal"
    _, d = nearest_points(path, obstacles)
    # The lane is the clearance less half a cell; the aim is a cell centre.
    assert d.min() >= CLEARANCE - route.cell
    # Straight lines to and from the opening (within a cell per metre of
    # grid-direction error): the shortest way, not a wander.
    gap = np.array([5.0, np.clip(0.0, opening - 1.0 + CLEARANCE, opening + 1.0 - CLEARANCE), 1.5])
    shortest = np.linalg.norm(gap - start) + np.linalg.norm(goal - gap)
    flown = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
    assert shortest - 1e-9 <= flown <= shortest * 1.08 + route.cell
    # The route's distance at the start is that length too.
    # (8-connected cells overstate a Euclidean length by up to 8.24%; the
    # wall's thickness and corners add a few cells.)
    at_start = route.distance[route._index(start)]
    assert shortest - route.cell <= at_start <= shortest * 1.0824 + 3 * route.cell


def test_no_way_leaves_the_leader_steering_straight():
    """A goal walled in on four sides: no route, so the leader steers at it
    as the paper's does (and the stall watch reports the run)."""
    c = np.array([[10.0, 2.0, 1.5], [10.0, -2.0, 1.5], [12.0, 0.0, 1.5], [8.0, 0.0, 1.5]])
    h = np.array([[2.1, 0.1, 1.5], [2.1, 0.1, 1.5], [0.1, 2.1, 1.5], [0.1, 2.1, 1.5]])
    boxed = ObstacleSet(c, h, np.zeros((0, 3)), np.zeros(0), np.zeros(0))
    route = Route(np.array([10.0, 0.0, 1.5]), boxed, CLEARANCE, np.zeros((1, 3)))
    assert route.aim(np.array([0.0, 0.0, 1.5]), 1.0) is None


def _wall_mission(route: str, seed: int) -> dict:
    raw = {
        "name": "off-axis opening",
        "iterations": 600,
        "seed": seed,
        "swarm": {"agents": 4, "spacing": 1.5, "safety_distance": 0.4, "start": "random"},
        "leader": {"id": 0, "switch_every": 25},
        "mission": {"kind": "goal", "goal": [14.0, 0.0, 1.5]},
        "planner": {"max_speed": 1.0, "route": route},
        "obstacle_fields": [
            {"kind": "wall", "center": [6.0, 0.0, 1.5], "length": 16.0, "gaps": [2.0],
             "gap_centers": [4.0]},
        ],
    }  # fmt: skip
    return swarm_mj.simulate(from_dict(raw, source="wall.toml")).metrics


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_swarm_finds_an_opening_off_the_line_that_the_paper_s_leader_stalls_at(seed):
    """A 16 m wall across the way with its opening 4 m to the side: the
    straight-steering leader (the paper's) never gets past it (the runs of
    seeds 0 and 2 end `stalled`, seed 1's creeps along the wall); the planned
    route takes the swarm through and re-forms."""
    direct, planned = _wall_mission("direct", seed), _wall_mission("planned", seed)
    assert not direct["goal_reached"]
    assert planned["status"] == "ok" and planned["goal_reached"]
    assert planned["formation_error_final"] < 0.05
    assert not any(planned["collisions"][k] for k in ("agent_agent", "agent_obstacle", "ground"))
