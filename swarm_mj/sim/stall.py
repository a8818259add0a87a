"""A run that makes no progress: the `stalled` status (`mission.stall_time`).

Progress is judged after every planner iteration on the true positions, the
same in the ideal and the physical model, in O(N). Two measures:

- the leader's distance to its goal (goal and aggregation missions), whoever
  leads at the time;
- the swarm's shape: the mean slot residual (`metrics.slot_residuals`) of the
  active agents in units of the pattern's nearest-slot distance; for
  aggregation, whose law forms no pattern, the spread instead: how far the
  farthest active agent is beyond the arrival radius (m).

An iteration makes progress when a measure falls below its best value since
the last progress by more than its tolerance: `PROGRESS_DISTANCE` (m), and
for the shape `PROGRESS_SHAPE` or `PROGRESS_SHAPE_SHARE` of its best,
whichever is larger: a formation converging at any useful rate gains a
share of its error per window, while a single file settling behind a held
leader creeps by less. The shape's best restarts whenever the leader advances:
while it advances the shape may give way (a single file through a gap), and
from where it stops the swarm must re-form.
After `round(stall_time / planner.dt)` iterations without progress the run is
stalled unless it is done: the leader within `mission.tolerance` of its goal
(formation missions: no goal to reach) and the formation error below
`REFORMED` (aggregation: every active agent within the arrival radius). Done
is judged only then, so its O(N^2) formation error costs at most once a
window. A tracking mission never stalls: its target moves on a clock, there is
no done to approach.

A stalled run also says what holds its leader: the known obstacles within
`HELD_SHARE` safety distances of it (`held_by`), and, where two of them are
closer to each other than twice the safety distance, that gap
(`narrow_gap`): the safety filter keeps every waypoint the safety distance
from each known obstacle, which such a gap has no room for (to within the
few centimetres the filter can fall short between two obstacles). A large vehicle's
scaled safety distance can close a gap a small one passes (a 0.5 m vehicle
keeps 1.33 m: the corridor's 1.6 m gap is shut to it).
"""

from __future__ import annotations

import numpy as np

from swarm_mj.planning.obstacles import narrow_pairs, signed_distances
from swarm_mj.planning.planner import Planner, obstacle_names
from swarm_mj.scenario import Scenario
from swarm_mj.sim.metrics import agent_formation_errors, slot_residuals

PROGRESS_DISTANCE = 0.05  # m: a swarm held at an obstacle jitters by less
PROGRESS_SHAPE = 0.005  # mean slot residual / nearest-slot distance: 0.5 %
# A share of the shape's best: an error that decays as exp(-t / tau) loses
# 5 % of itself in a window of stall_time for any tau up to 19.5 stall times.
PROGRESS_SHAPE_SHARE = 0.05
# Formation error below which a swarm at its goal counts as re-formed: the
# issue's criterion (final error < 0.05) and studies/flightcheck.py's limit.
REFORMED = 0.05
# An obstacle holds a stalled leader when the leader is within this many safety
# distances of it: the safety filter keeps its waypoint one away, and a vehicle
# hovers about its waypoint.
HELD_SHARE = 1.5
HELD_NAMED = 4  # at most this many obstacles named in held_by, nearest first


def arrival_radius(scenario: Scenario, slots: np.ndarray, leader: int) -> float:
    """m: `mission.radius`, or the pattern's reach from the leader's slot plus one
    spacing (aggregation: the communication range)."""
    ms, sw = scenario.mission, scenario.swarm
    if ms.radius is not None:
        return ms.radius
    if sw.formation == "none":
        return sw.comm_range
    return float(np.linalg.norm(slots - slots[leader], axis=1).max() + sw.spacing)


class StallWatch:
    """Watches one run for a stall: `update` after every iteration."""

    def __init__(self, scenario: Scenario, planner: Planner):
        ms = scenario.mission
        self.scenario, self.planner = scenario, planner
        self.window = max(1, round(ms.stall_time / scenario.planner.dt))  # iterations
        self.goal = None if ms.kind == "formation" else np.asarray(ms.goal, float)
        self.spread = ms.kind == "aggregation"
        desired = planner.desired[planner.desired > 0]
        self.scale = float(desired.min()) if desired.size else 1.0  # m, nearest slots
        self.best: tuple[float, float] | None = None  # (goal distance, shape) at the last progress
        self.last_progress = 0
        self.obstacle_names = obstacle_names(scenario)  # in the planner's order

    @classmethod
    def of(cls, scenario: Scenario, planner: Planner) -> StallWatch | None:
        """The watch for this run; None where a run cannot stall (tracking, or
        `mission.stall_time = 0`)."""
        ms = scenario.mission
        if ms.kind == "tracking" or not ms.stall_time:
            return None
        return cls(scenario, planner)

    def _target(self) -> np.ndarray:
        return self.goal + self.planner.offset

    @property
    def fits_slots(self) -> bool:
        """Whether the shape is the slot residuals (all but aggregation)."""
        return not self.spread

    def _measures(self, x: np.ndarray, residuals: np.ndarray | None) -> tuple[float, float]:
        """(leader's goal distance (m; 0 without a goal), shape) at x (N, 3)."""
        p, active = self.planner, self.planner.active
        goal = 0.0
        if self.goal is not None:
            d = x[p.leader] - self._target()
            goal = float(np.sqrt(d @ d))
        if self.spread:
            return goal, float(self._beyond_arrival(x).max())
        if residuals is None:
            residuals = slot_residuals(x, p.slots, active)
        return goal, float(residuals.sum() / np.count_nonzero(active) / self.scale)

    def _beyond_arrival(self, x: np.ndarray) -> np.ndarray:
        """(N,) m: how far each active agent is beyond the arrival radius (>= 0)."""
        p = self.planner
        radius = arrival_radius(self.scenario, p.slots, p.leader)
        beyond = np.linalg.norm(x - self._target(), axis=1) - radius
        return np.where(p.active, np.maximum(beyond, 0.0), 0.0)

    def _holding_back(self, x: np.ndarray) -> np.ndarray:
        """(N,) bool: the agents that keep the run from being done: the leader
        away from its goal, agents whose share of the formation error
        (`metrics.agent_formation_errors`) is at least REFORMED while the
        formation error is, or (aggregation) those beyond the arrival radius.
        None set: the run is done. A run not done names at least one (the
        formation error is the shares' mean)."""
        p = self.planner
        if self.spread:
            out = self._beyond_arrival(x) > 0.0
        else:
            # Over the active agents the shares' mean is the formation error.
            shares = agent_formation_errors(x, p.desired, p.active)
            formed = shares[p.active].mean() < REFORMED
            out = p.active & (shares >= REFORMED) & (not formed)
        if self.goal is not None:
            off = np.linalg.norm(x[p.leader] - self._target()) > self.scenario.mission.tolerance
            out[p.leader] |= bool(off)
        return out

    def update(
        self, iterations: int, x: np.ndarray, residuals: np.ndarray | None = None
    ) -> dict | None:
        """After `iterations` completed, with the agents at `x` (N, 3) m (true
        positions): None, or the run's status keys once it has stalled.
        `residuals`: `slot_residuals` at x, where the caller has them (a block
        of worlds fits all its swarms in one call)."""
        goal, shape = self._measures(x, residuals)
        # While the leader advances the shape may give way (a single file
        # through a gap): the shape is judged from where the leader last advanced.
        if self.best is None or goal < self.best[0] - PROGRESS_DISTANCE:
            self.best, self.last_progress = (goal, shape), iterations
            return None
        best_shape = self.best[1]
        tolerance = PROGRESS_DISTANCE
        if not self.spread:
            tolerance = max(PROGRESS_SHAPE, PROGRESS_SHAPE_SHARE * best_shape)
        if shape < best_shape - tolerance:
            self.best, self.last_progress = (self.best[0], shape), iterations
            return None
        if iterations - self.last_progress < self.window:
            return None
        holding = self._holding_back(x)
        if not holding.any():  # done: the clock starts again
            self.last_progress = iterations
            return None
        return {
            "status": "stalled",
            "stalled_at": iterations,
            "last_progress": self.last_progress,
            "iterations_completed": iterations,
            "time_s": round(iterations * self.planner.dt, 9),
            "place": [float(v) for v in x[self.planner.active].mean(axis=0)],
            # Not "agents": the metrics' "agents" is N.
            "stalled_agents": [int(i) for i in np.flatnonzero(holding)],
            **self._held_by(x[self.planner.leader]),
        }

    def _held_by(self, at: np.ndarray) -> dict:
        """{"held_by": the known obstacles (names) within HELD_SHARE safety
        distances of the leader at `at` (3,) m, nearest first, and
        "narrow_gap": {"between": two of them, "width_m": their distance}
        where two are nearer each other than twice the safety distance (the
        pair nearest the leader)}; {} where none is that near."""
        obstacles = self.planner.obstacles
        if not obstacles.count:
            return {}
        safety = self.scenario.swarm.safety_distance
        d = signed_distances(at[None, :], obstacles)[0]
        near = np.flatnonzero(d <= HELD_SHARE * safety)
        if not near.size:
            return {}
        near = near[np.argsort(d[near], kind="stable")]
        out: dict = {"held_by": [self.obstacle_names[i] for i in near[:HELD_NAMED]]}
        # Every near one: a gap may be the fifth's.
        i, j, width = narrow_pairs(obstacles, near, 2.0 * safety)
        if width.size:
            k = np.argmin(d[i] + d[j])
            out["narrow_gap"] = {
                "between": [self.obstacle_names[i[k]], self.obstacle_names[j[k]]],
                "width_m": round(float(width[k]), 9),
            }
        return out
