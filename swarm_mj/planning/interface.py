"""The planner interface: what a planning method sees each iteration and what it
returns. The built-in methods (`consensus`, `paper`: planning/methods.py)
implement it, and so does a user's class named in a scenario as
`planner.method = "package.module:ClassName"` (docs/methods.md).

    planner = ClassName(scenario, initial_positions, rng, **params)
    waypoints = planner.step(obs)  # (N, 3) m, or an object with `.positions`

The runner (planning/planner.py) owns everything around the method: the
communication graph, link drops and blackouts, leader switching and hand-over,
the mission's leader target, agent loss, and then the guard applied to
whatever `step` returns, the same for every method: waypoints of lost agents
are their positions, each waypoint within the speed bound (`max_step`) of its
agent, the safety filter (agents `swarm.safety_distance` apart and from the
known obstacles), the altitude floor (`planner.min_altitude`), and the speed
bound once more. Units: metres, seconds; arrays are float64 (N agents).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from swarm_mj.planning.obstacles import ObstacleSet
from swarm_mj.planning.topology import Graph

if TYPE_CHECKING:
    from swarm_mj.scenario import Scenario


@dataclass(frozen=True)
class Observation:
    """What a planner knows at iteration k (its arrays are read-only).

    iteration: k, from 0.
    dt: s, the planner period (`planner.dt`).
    positions: (N, 3) m, x(k) as measured (with `faults.position_noise`).
    velocities: (N, 3) m/s: measured (physical model); (x(k) - x(k-1)) / dt in
      the ideal model (zero at k = 0).
    active: (N,) bool; False for a lost agent (its waypoint is its position).
    links: (L, 2) int, the pairs i < j that carried messages this iteration
      (within `swarm.comm_range`, after link drops and blackouts).
    graph: the same links as a `topology.Graph` (both directions), for the
      helpers of planning/consensus.py and planning/newton.py.
    leader: the leader's index this iteration (after switches and hand-overs).
    leader_target: (3,) m, where the mission wants the leader at k + 1: the
      path point (tracking), the held point (formation), or a step of
      `mission.speed * dt` towards the goal pushed off obstacles (goal,
      aggregation); hand-over offsets included.
    obstacles: the obstacles the planner knows (`known = true`), as arrays.
    obstacle_distance: (N, M) m, signed distance of each agent to each known
      obstacle's surface (negative inside); M = obstacles.count.
    max_step: m per iteration, the speed bound `planner.max_speed * dt`; None:
      unbounded.
    slots: (N, 3) m, the scenario's formation pattern (`swarm.formation`),
      offsets centred on their centroid; agent i holds slot i.
    repulsion: (N, 3) m, the repulsion step from nearby agents and obstacles
      (eq 14-18 with the `planner.repulsion_*` keys), clipped to the
      repulsion range.
    waypoints: (N, 3) m, x(k) as commanded: the waypoints the runner gave at
      the last iteration, after its guard (x(0) at k = 0). In the ideal model
      they are `positions` (less any position noise); in the physical model
      the vehicles trail them. A test of arrival made on them (the leader's
      waypoint at its target) holds in both models; one made on a measured
      position waits for the vehicle's residual error to fall below it.
    """

    iteration: int
    dt: float
    positions: np.ndarray
    velocities: np.ndarray
    active: np.ndarray
    links: np.ndarray
    graph: Graph
    leader: int
    leader_target: np.ndarray
    obstacles: ObstacleSet
    obstacle_distance: np.ndarray
    max_step: float | None
    slots: np.ndarray
    repulsion: np.ndarray
    waypoints: np.ndarray | None = None  # None: built by hand without them

    @property
    def agents(self) -> int:
        return self.positions.shape[0]


class SwarmPlanner:
    """A planning method: the base the built-ins share; a user's class may derive
    from it (for its defaults) or only follow it.

    Constructed once per run, `Cls(scenario, initial_positions, rng, **params)`:
    the resolved scenario, x(0) (N, 3) m, a seeded numpy Generator of its own,
    and the keys of `[planner.params]`. `step(obs)` is called once per
    iteration and returns the next waypoints x(k+1): an (N, 3) array in m, or
    an object with a `.positions` attribute. Its state is its own.

    Optional class attributes the runner and the outputs read (defaults here):
      newton_repulsion: the runner's `obs.repulsion` between agents uses the
        Newton direction of eq 18 rather than the radial one.
      leader_tracks_path: in a tracking mission the runner sets the leader's
        waypoint itself, after the guard: its last waypoint plus a step of at
        most `max_step` towards `obs.leader_target`, so the waypoints are the
        path whatever the vehicle's lag.
      holds_orientation: the method holds the slots' orientation, not only
        their distances (renders draw the shape where the slots are).
    And one instance attribute:
      single_file: True while the method flies the swarm single file through a
        passage: the runner records it and defers random leader switches.
    """

    newton_repulsion: ClassVar[bool] = False
    leader_tracks_path: ClassVar[bool] = False
    holds_orientation: ClassVar[bool] = False
    single_file: bool = False

    def __init__(
        self,
        scenario: Scenario,
        initial_positions: np.ndarray,
        rng: np.random.Generator,
        **params: Any,
    ):
        self.scenario = scenario
        self.rng = rng

    def step(self, obs: Observation) -> np.ndarray:
        """The waypoints x(k+1), (N, 3) m."""
        raise NotImplementedError


class StepError(Exception):
    """A user's planner raised in `step`, or returned what `waypoints_of`
    refuses, at `iteration` (the runner raises it; the models turn it into
    swarm_mj.common.errors.UserCodeError: the run ends with status error)."""

    def __init__(self, name: str, iteration: int, error: BaseException):
        super().__init__(f"planner {name} at iteration {iteration}: {error}")
        self.name, self.iteration, self.error = name, iteration, error


def waypoints_of(result: Any, n: int) -> np.ndarray:
    """The (N, 3) float array a planner's `step` returned (an array, or an object
    with `.positions`); ValueError (one line) for anything else, or for NaN
    or inf."""
    value = getattr(result, "positions", result)
    try:
        out = np.array(value, dtype=float)
    except (TypeError, ValueError):
        what = type(value).__name__
        raise ValueError(f"step returned {what}, not numbers: expected ({n}, 3)") from None
    if out.shape != (n, 3):
        raise ValueError(f"step returned waypoints of shape {out.shape}, expected ({n}, 3)")
    bad = np.flatnonzero(~np.isfinite(out).all(axis=1))
    if bad.size:
        agents = ", ".join(str(i) for i in bad[:8]) + (", ..." if bad.size > 8 else "")
        raise ValueError(f"step returned NaN or inf waypoints (agents {agents})")
    return out
