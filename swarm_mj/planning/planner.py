"""One planner iteration: the runner that hosts a planning method (a built-in or
a user's, planning/interface.py) for all agents at once.

The runner turns the agents' current positions x(k) into the next waypoints
x(k+1): it finds the communication graph (link drops, blackouts), switches
and hands over the lead, loses agents, computes the mission's leader target
and the repulsion, asks the method for its waypoints (`step(obs)`), and
guards them: speed bound, safety filter, altitude floor, speed bound. The
ideal model feeds the waypoints straight back (the integrator of eq 1); the
physical model flies them and feeds back the measured positions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from swarm_mj.planning import leader, repulsion, topology
from swarm_mj.planning.formations import desired_distances, pattern_offsets
from swarm_mj.planning.interface import Observation, StepError, waypoints_of
from swarm_mj.planning.methods import METHODS, method, method_name
from swarm_mj.planning.obstacles import ObstacleSet, narrow_pairs, nearest_points, push_out
from swarm_mj.planning.route import Route
from swarm_mj.planning.topology import Graph, JointConnectivity
from swarm_mj.planning.trajectories import step_towards, trajectory_point

if TYPE_CHECKING:  # the planning layer reads scenarios but does not load them
    from swarm_mj.scenario import Obstacle, Scenario

# Rounds of the safety filter (agent separation, then obstacle margin).
_FILTER_ROUNDS = 3
# m: how far down its route a goal-seeking leader aims (swarm_mj/planning/route.py);
# a few iterations' steps at the default speed, short enough to turn a corner on.
ROUTE_LOOKAHEAD = 1.0

# Missions whose target is a path the formation carries (relative hand-over)
# rather than a point the leader must reach itself (absolute hand-over).
RELATIVE_HANDOVER = ("formation", "tracking")


@dataclass(frozen=True)
class PlannerStep:
    """What one iteration produced."""

    positions: np.ndarray  # (N, 3) m, waypoints x(k+1)
    leader: int  # leader during this iteration
    leader_target: np.ndarray  # (3,) m, x*_l(k+1)
    links: int  # number of undirected links within communication range at k
    connected: bool  # the graph of active agents within range at k is connected
    single_file: bool  # the time-varying single-file pattern was in force
    links_up: int = -1  # links that carried messages (after link drops and blackouts)
    # (links_up, 2) the agents (i < j) of each link that carried messages, in order.
    delivered: np.ndarray | None = None
    # The union of the graphs over the last faults.connectivity_horizon
    # iterations is connected (None until that many iterations have passed).
    jointly_connected: bool | None = None


def speed_bound(scenario: Scenario) -> float | None:
    """m/s: the bound on the waypoints' speed (`planner.max_speed`); None when
    the scenario sets none: unbounded, the paper's jumps. The one reader of the
    field; a model that needs a bound fills it in before the run (the physical
    model's `physical_defaults`)."""
    return scenario.planner.max_speed


def obstacle_set(scenario: Scenario, *, known_only: bool = True) -> ObstacleSet:
    """Array form of the scenario's obstacles: those the planner knows, or all
    (`known_only=False`: what the physics and the collision count see)."""
    obstacles = [o for o in scenario.all_obstacles if o.known or not known_only]
    boxes = [o for o in obstacles if o.kind == "box"]
    cyls = [o for o in obstacles if o.kind == "cylinder"]
    return ObstacleSet(
        box_center=np.array([o.center for o in boxes], float).reshape(-1, 3),
        box_half=np.array([o.size for o in boxes], float).reshape(-1, 3) / 2.0,
        cyl_center=np.array([o.center for o in cyls], float).reshape(-1, 3),
        cyl_radius=np.array([o.radius for o in cyls], float),
        cyl_half_height=np.array([o.height for o in cyls], float) / 2.0,
    )


def _known_in_order(scenario: Scenario) -> list[tuple[int, Obstacle]]:
    """(index in `scenario.all_obstacles`, obstacle) of the known ones, in
    `obstacle_set`'s order: boxes, then cylinders."""
    known = [(k, o) for k, o in enumerate(scenario.all_obstacles) if o.known]
    return [(k, o) for kind in ("box", "cylinder") for k, o in known if o.kind == kind]


def obstacle_names(scenario: Scenario) -> list[str]:
    """The known obstacles' names in `obstacle_set`'s order: each one's
    `name`, or for an unnamed one `obstacle<k>`, the scene's name of its geom
    (k its index in `scenario.all_obstacles`)."""
    return [_name(k, o) for k, o in _known_in_order(scenario)]


def _name(k: int, o: Obstacle) -> str:
    return o.name or f"obstacle{k}"


# Above this many listed obstacles their pairs are not checked for gaps (the
# check is O(M^2) in memory); generated fields check their own gaps.
GAP_CHECK_MAX = 300


def narrow_gaps(scenario: Scenario, width: float) -> list[tuple[str, str, float]]:
    """(name, name, m) for each two known listed obstacles (`[[obstacles]]`,
    not fields) closer than `width` m but not touching, narrowest first."""
    order = _known_in_order(scenario)
    listed = np.flatnonzero([k < len(scenario.obstacles) for k, _ in order])
    if not 2 <= listed.size <= GAP_CHECK_MAX:
        return []
    names = [_name(k, o) for k, o in order]
    i, j, apart = narrow_pairs(obstacle_set(scenario), listed, width)
    return [(names[i[k]], names[j[k]], float(apart[k])) for k in np.argsort(apart, kind="stable")]


class Planner:
    """The runner of one swarm's planning layer, hosting its method.

    Args:
      scenario: the validated scenario.
      initial_positions: (N, 3) m, x(0).
      rng: the generator for random leader switching.
      link_rng: the generator for link drops (`faults.link_drop_probability`).
      method: the planning method: None (the scenario's `planner.method`,
        built with `[planner.params]`), a class (built so), or an instance.
      method_rng: the method's own generator (its constructor's `rng`).
    """

    def __init__(
        self,
        scenario: Scenario,
        initial_positions: np.ndarray,
        rng: np.random.Generator,
        link_rng: np.random.Generator | None = None,
        *,
        method: type | object | None = None,
        method_rng: np.random.Generator | None = None,
    ):
        sw, pl, ms = scenario.swarm, scenario.planner, scenario.mission
        self.scenario = scenario
        self.n = sw.agents
        self.dt = pl.dt
        bound = speed_bound(scenario)
        self.max_step = None if bound is None else bound * pl.dt  # m per iteration
        self.min_altitude = (
            scenario.swarm.safety_distance if pl.min_altitude is None else pl.min_altitude
        )
        # How far vehicles closing on each other run on past their waypoints:
        # (delay s, deceleration m/s^2, the room for it m: the safety distance
        # less a vehicle's diameter); None: not at all (integrators).
        self.braking = (
            None
            if pl.braking_deceleration is None
            else (pl.braking_delay or 0.0, pl.braking_deceleration, pl.braking_room or 0.0)
        )
        self.slots = pattern_offsets(
            sw.formation,
            self.n,
            sw.spacing,
            offsets=None if sw.offsets is None else np.array(sw.offsets),
            columns=sw.columns,
        )
        self.slots.flags.writeable = False  # shared with the method through its observations
        self.desired = desired_distances(self.slots)  # (N, N), for the metrics
        self.eps_r, self.eps_obstacle = repulsion.ranges(
            pl.repulsion_range, pl.obstacle_range, sw.safety_distance
        )
        self.rep = dict(gain=pl.repulsion_gain, c_r=pl.repulsion_cr, mu=pl.repulsion_mu)
        self.obstacles = obstacle_set(scenario)  # the known ones
        self.routes: dict[tuple, Route] = {}  # goal point -> the leader's way there
        self.rng = rng
        faults = scenario.faults
        if faults.link_drop_probability > 0 and link_rng is None:
            raise ValueError("faults.link_drop_probability needs a link_rng")
        self.link_rng = link_rng
        self.joint = JointConnectivity(self.n, faults.connectivity_horizon)

        x0 = np.asarray(initial_positions, dtype=float)
        self.iteration = 0
        self.notes: list[str] = []  # what the run's warnings must tell (the lead's changes)
        self.may_lead = self._fitting_leaders()
        self.leader = self._first_leader(scenario.leader.id)
        self.active = np.ones(self.n, dtype=bool)
        self.offset = np.zeros(3)  # hand-over offset added to the mission reference
        self.anchor = x0[self.leader].copy()  # formation mission: the held point
        self.path_start = np.array(ms.start if ms.start is not None else x0[self.leader], float)
        self.previous = x0.copy()  # m, x(k-1): measured positions of the last iteration
        self.previous_waypoints = x0.copy()  # m, the waypoints given at the last iteration
        self.switch_pending = False
        # (graph in range, active agents, connected) of the last iteration.
        self._last_connectivity: tuple[Graph, np.ndarray, bool] | None = None
        if method_rng is None:
            method_rng = np.random.default_rng(scenario.seed)
        self.method = self._build_method(method, x0, method_rng)
        self.method_name = method_name(self.method)
        # The built-ins are trusted (their output is not checked, nor wrapped).
        self.user_method = METHODS.get(self.method_name) is not type(self.method)
        self._open: _Open | None = None  # the iteration observed, until advanced

    def _build_method(self, given, x0: np.ndarray, rng: np.random.Generator):
        """The method instance: `given` as is, or built from a class (the given
        one, or the scenario's registered method) with `[planner.params]`."""
        if given is not None and not isinstance(given, type):
            return given
        cls = method(self.scenario.planner.method) if given is None else given
        return cls(self.scenario, x0.copy(), rng, **self.scenario.planner.params)

    @property
    def single_file(self) -> bool:
        """The method flies the swarm single file (built-ins, past obstacles)."""
        return bool(getattr(self.method, "single_file", False))

    # ------------------------------------------------------------------ roles

    def _fitting_leaders(self) -> np.ndarray:
        """(N,) bool: the agents that may lead. On a goal mission past known
        obstacles, those whose slot put on the goal keeps the pattern out of
        obstacle repulsion, where the swarm can re-form; else all. A leader
        drawn at random whose pattern overlapped a pillar parked at the goal
        with the file strung out behind it for good (obstacle study, N = 16:
        27 of 150 fields)."""
        ms, everyone = self.scenario.mission, np.ones(self.n, dtype=bool)
        if ms.kind != "goal" or not self.obstacles.count or self.scenario.swarm.formation == "none":
            return everyone
        goal = np.asarray(ms.goal, float)
        fits = leader.fitting(goal, self.slots, self.obstacles, self.eps_obstacle)
        if not fits.any():
            self.notes.append(
                "mission.goal: with any agent's slot on the goal, the pattern comes within "
                f"planner.obstacle_range ({self.eps_obstacle:g} m) of an obstacle: the swarm "
                "cannot re-form there"
            )
            return everyone
        return fits

    def _first_leader(self, designated: int) -> int:
        """`leader.id`, or, when its pattern does not fit at the goal, the agent
        that may lead whose slot is nearest its slot (lowest id on ties)."""
        if self.may_lead[designated]:
            return designated
        candidates = np.flatnonzero(self.may_lead)
        gap = topology.row_norms(self.slots[candidates] - self.slots[designated])
        chosen = int(candidates[np.argmin(gap)])
        self.notes.append(
            f"leader.id: with agent {designated}'s slot on mission.goal the pattern comes "
            f"within planner.obstacle_range ({self.eps_obstacle:g} m) of an obstacle; "
            f"agent {chosen} leads instead"
        )
        return chosen

    def _candidates(self) -> np.ndarray:
        """(N,) bool: the active agents that may lead (any active one when none may)."""
        allowed = self.active & self.may_lead
        return allowed if allowed.any() else self.active

    def lose_agent(self, agent: int, positions: np.ndarray) -> None:
        """Remove an agent (a lost vehicle); re-elect and hand over if it led."""
        self.active[agent] = False
        if agent == self.leader:
            self._hand_over(leader.reelect(positions, agent, self._candidates()))

    def _hand_over(self, new: int) -> None:
        """Give the lead, and the target, to `new`.

        The relative hand-over shifts the path by the displacement between the
        two leaders' last waypoints, not their measured positions: in the
        physical model those carry tracking errors, which would otherwise pile
        up in the path at every switch (the same thing in the ideal model).
        """
        relative = self.scenario.mission.kind in RELATIVE_HANDOVER
        w = self.previous_waypoints
        self.offset = leader.hand_over(self.offset, w[self.leader], w[new], relative=relative)
        self.leader = new

    # ------------------------------------------------------------------ references

    def _goal_reached(self, x: np.ndarray) -> bool:
        """A goal or aggregation leader at its point: the mission is done and the
        leader role no longer switches (each switch would move the swarm again)."""
        ms = self.scenario.mission
        if ms.kind not in ("goal", "aggregation"):
            return False
        goal = np.asarray(ms.goal, float) + self.offset
        return bool(np.linalg.norm(x[self.leader] - goal) <= ms.tolerance)

    def reference(self, k: int) -> np.ndarray:
        """The mission's path point at iteration k, before the hand-over offset."""
        ms = self.scenario.mission
        if ms.kind == "tracking":
            return trajectory_point(
                ms.trajectory,
                k * self.dt,
                start=self.path_start,
                end=np.asarray(ms.end, float),
                speed=ms.speed,
                amplitude=ms.amplitude,
                period=ms.period,
            )
        return self.anchor.copy()

    def _leader_target(self, x: np.ndarray, push_obstacles: np.ndarray) -> np.ndarray:
        ms = self.scenario.mission
        lead = self.leader
        if ms.kind == "tracking":
            return self.reference(self.iteration + 1) + self.offset
        if ms.kind == "formation":
            if ms.goal is not None:
                self.anchor = step_towards(self.anchor, np.asarray(ms.goal), ms.speed * self.dt)
            return self.anchor + self.offset
        # goal / aggregation: the leader flies to the point (round the known
        # obstacles, planner.route) and is pushed off them; the others make room.
        goal = np.asarray(ms.goal, float) + self.offset
        # An aggregation leader steps on from its last waypoint, not from where
        # its vehicle is: it flies to the point at the mission's speed whatever
        # its vehicle's lag (the same in the ideal model, where the two
        # coincide). Stepping from a vehicle that lags each step took the leader
        # at about 0.7 of the speed, too slow to arrive between two hand-overs:
        # seeds 0-29, goal reached 8, 5 and 2 times (LQR, PID, SE(3)) against
        # the ideal model's 18; now 14, 15 and 10 (`swarm-mj sweep aggregation
        # --seeds 0:30 --model physical --controller pid`: "goal reached").
        start = self.previous_waypoints[lead] if ms.kind == "aggregation" else x[lead]
        aim = self._route_aim(start, goal, x)
        return step_towards(start, aim, ms.speed * self.dt) + push_obstacles[lead]

    def _route_aim(self, position: np.ndarray, goal: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Where the leader at `position` steers for `goal`: down the `Route`
        round the known obstacles (one per goal point, built when first
        needed), or straight at the goal (planner.route = "direct", no
        obstacles, or no way found)."""
        if self.scenario.planner.route == "direct" or not self.obstacles.count:
            return goal
        key = tuple(goal)
        if key not in self.routes:
            clearance = self.scenario.swarm.safety_distance
            self.routes[key] = Route(goal, self.obstacles, clearance, x)
        aim = self.routes[key].aim(position, ROUTE_LOOKAHEAD)
        return goal if aim is None else aim

    # ------------------------------------------------------------------ step

    def step(self, positions: np.ndarray, velocities: np.ndarray | None = None) -> PlannerStep:
        """Compute x(k+1) from x(k) (N, 3) m and advance the iteration counter:
        `observe`, the method's `step(obs)`, then `advance`. `velocities`
        (N, 3) m/s: measured; None: (x(k) - x(k-1)) / dt."""
        obs = self.observe(positions, velocities)
        return self.advance(self.ask(obs))

    def observe(self, positions: np.ndarray, velocities: np.ndarray | None = None) -> Observation:
        """Iteration k's observation from x(k): the roles, links, leader target
        and repulsion of this iteration. `advance` then takes the waypoints
        proposed for it (by the method, or by a policy: swarm_mj/env)."""
        if self._open is not None:
            k = self._open.obs.iteration
            raise RuntimeError(f"iteration {k} was observed but not advanced")
        x = np.asarray(positions, dtype=float)
        k = self.iteration
        faults = self.scenario.faults
        if faults.leader_loss_iteration is not None and k == faults.leader_loss_iteration:
            self.lose_agent(self.leader, x)
        # A random switch that falls due while the swarm flies single file waits
        # until the file dissolves: handing the lead to an agent in the middle of
        # a narrow passage would turn the file around inside it.
        due = leader.switch_due(k, self.scenario.leader.switch_every)
        self.switch_pending = (self.switch_pending or due) and not self._goal_reached(x)
        if self.switch_pending and not self.single_file:
            self.switch_pending = False
            self._hand_over(leader.random_successor(self.rng, self.leader, self._candidates()))

        # Graphs as edge lists: one k-d tree serves the communication range and
        # the repulsion range, so the iteration costs O(links), not O(N^2).
        comm_range = self.scenario.swarm.comm_range
        near = topology.near_graph(x, max(comm_range, self.eps_r))
        in_range = topology.communication_graph(x, comm_range, self.active, candidates=near)
        adj = self._communication(k, in_range)
        # Nearest obstacle surfaces, once per iteration for repulsion and reshaping.
        surface, obstacle_dist = nearest_points(x, self.obstacles)
        push_agents, push_obstacles = self._repulsion(x, surface, obstacle_dist, near)
        push = repulsion.clip_norm(push_agents + push_obstacles, self.eps_r)
        target = self._leader_target(x, push_obstacles)
        delivered = np.stack([adj.src, adj.dst], axis=1)[adj.src < adj.dst]
        if velocities is None:
            velocities = (x - self.previous) / self.dt
        obs = Observation(
            iteration=k,
            dt=self.dt,
            positions=_frozen(x),
            velocities=_frozen(velocities),
            active=_frozen(self.active),
            links=_frozen(delivered),
            graph=adj,
            leader=self.leader,
            leader_target=_frozen(target),
            obstacles=self.obstacles,
            obstacle_distance=_frozen(obstacle_dist),
            max_step=self.max_step,
            slots=self.slots,
            repulsion=_frozen(push),
            waypoints=_frozen(self.previous_waypoints),
        )
        self._open = _Open(obs, x, target, in_range, adj, delivered)
        return obs

    def advance(self, proposed: np.ndarray) -> PlannerStep:
        """x(k+1) from the waypoints (N, 3) m proposed for the observed iteration,
        through the guard (speed bound, safety filter, altitude floor), and the
        iteration counter advanced."""
        if self._open is None:
            raise RuntimeError("advance before observe: no iteration is open")
        k = self.iteration
        obs, x, target, in_range, adj, delivered = self._open
        self._open = None
        nxt = self._guard(x, np.asarray(proposed, dtype=float), target, obs.velocities)
        self.previous = x.copy()
        self.previous_waypoints = nxt.copy()
        self.iteration += 1
        connected = self._is_connected(in_range)
        return PlannerStep(
            positions=nxt,
            leader=self.leader,
            leader_target=target,
            links=in_range.links,
            connected=connected,
            single_file=self.single_file,
            links_up=adj.links,
            delivered=delivered,
            jointly_connected=self.joint.update(
                k, adj, self.active, connected=connected if adj is in_range else None
            ),
        )

    def ask(self, obs: Observation) -> np.ndarray:
        """The method's waypoints (N, 3). A user's method that raises, or returns
        anything but N finite waypoints, stops the run (StepError)."""
        if not self.user_method:
            return np.asarray(self.method.step(obs), dtype=float)
        try:
            return waypoints_of(self.method.step(obs), self.n)
        except Exception as exc:  # noqa: BLE001 - the user's code: the run reports it
            raise StepError(self.method_name, obs.iteration, exc) from exc

    def _guard(
        self, x: np.ndarray, proposed: np.ndarray, target: np.ndarray, v: np.ndarray
    ) -> np.ndarray:
        """The waypoints as flown, whatever the method proposed: lost agents stay,
        each waypoint within the speed bound, then the safety filter, the
        altitude floor and the speed bound again (the filter may push an agent
        further), and a leader that holds its way gives way where the others
        could not make it room. v: the vehicles' velocities (N, 3) m/s."""
        proposed = proposed.copy()
        proposed[~self.active] = x[~self.active]  # a lost vehicle no longer follows the plan
        if self.max_step is not None:
            step = proposed - x
            # Rows beyond the bound by more than rounding are brought back to it
            # (the built-ins already propose steps within it, left as they are).
            over = topology.row_norms(step) > self.max_step * (1.0 + 1e-9)
            if over.any():
                proposed[over] = x[over] + repulsion.clip_norm(step[over], self.max_step)
        on_path = self._leader_on_path(target)
        if on_path is not None:
            # Before the filter, which holds the leader and makes the others
            # room about the waypoint it will fly, not about its vehicle.
            proposed[self.leader] = on_path
        margins = self._run_on_margin(x, v)  # once for the filter and the leader's way
        safe = self._safety_filter(proposed, x, v, margins=margins)
        # The ground is a constraint like any obstacle: a hand-over or a sagging
        # neighbour must never steer the swarm into it.
        safe[self.active, 2] = np.maximum(safe[self.active, 2], self.min_altitude)
        nxt = x + repulsion.clip_norm(safe - x, self.max_step)
        if on_path is not None:
            nxt[self.leader] = on_path
        if self.scenario.mission.kind != "goal" and self.active[self.leader]:
            base = x if on_path is None else self.previous_waypoints
            nxt[self.leader] = self._leader_gives_way(nxt, base[self.leader], x, v, margins)
        return nxt

    def _leader_gives_way(
        self, waypoints: np.ndarray, base: np.ndarray, at: np.ndarray, v: np.ndarray, margins
    ) -> np.ndarray:
        """The waypoint (3,) m of a leader that holds its path or point: as it
        is in `waypoints`, unless an agent could not make it room within the
        speed bound (its vehicle lags its waypoints, and the bound holds it to
        a step from where its vehicle is); then the leader gives way by the
        rest (the safety filter with it alone movable), within the speed bound
        from `base`, where its step starts. In tracking-sinusoidal, seed 1,
        PID, a new leader flew at its path through a follower: their
        waypoints came to 0.31 m, the vehicles to 0.15 m; in aggregation,
        seed 11, SE(3), a leader flying to its point at 1 m/s met a follower
        head-on: waypoints 0.28 m, a collision (the safety distance 0.5)."""
        lead = waypoints[self.leader]
        others = self.active.copy()
        others[self.leader] = False
        dst = np.flatnonzero(others)
        apart = topology.row_norms(waypoints[dst] - lead)
        safety = self.scenario.swarm.safety_distance
        margin, margin_max = margins
        # Short by more than the filter's rounding (a follower that could make
        # room did, to within 1e-4 of the distance). No edge's margin exceeds
        # margin_max (to rounding), so where every follower is beyond it the
        # per-edge margins cannot find one short: the usual iteration.
        if np.all(apart >= (safety + margin_max) * (1.0 - 1e-3) + 1e-9):
            return lead
        to_others = Graph(self.n, np.full(dst.size, self.leader), dst)
        need = safety + (0.0 if margin is None else margin(to_others))
        if not np.any(apart < need * (1.0 - 1e-3)):
            return lead
        alone = np.zeros(self.n, dtype=bool)
        alone[self.leader] = True
        moved = self._safety_filter(waypoints, at, v, movable=alone, margins=margins)[self.leader]
        moved[2] = max(moved[2], self.min_altitude)
        return base + repulsion.clip_norm(moved - base, self.max_step)

    def _leader_on_path(self, target: np.ndarray) -> np.ndarray | None:
        """A tracking leader's next waypoint (3,) m where the method has it
        track its path; None where it does not.

        It steps from its last waypoint, not from where its vehicle is: its
        waypoints are the path (within the speed bound) whatever the vehicle's
        lag, instead of a path slowed by it, which at the bound never catches
        up (identical in the ideal model, where the two coincide). Leader
        tracking RMSE on tracking-sinusoidal, seeds 1 and 3, PID: 0.20 and
        0.17 m before, 0.07 and 0.06 after."""
        lead_on_path = getattr(self.method, "leader_tracks_path", False)
        if not (
            lead_on_path and self.scenario.mission.kind == "tracking" and self.active[self.leader]
        ):
            return None
        last = self.previous_waypoints[self.leader]
        return last + repulsion.clip_norm(target - last, self.max_step)

    def _is_connected(self, in_range: Graph) -> bool:
        """topology.is_connected(in_range, self.active), kept from the last
        iteration while the graph and the active agents are the same: a
        formation mostly keeps its neighbours, and comparing the edge lists
        costs a fraction of finding the components."""
        last = self._last_connectivity
        if (
            last is None
            or not in_range.same_edges(last[0])
            or np.count_nonzero(self.active != last[1])
        ):
            last = (in_range, self.active.copy(), topology.is_connected(in_range, self.active))
            self._last_connectivity = last
        return last[2]

    def _communication(self, k: int, in_range: Graph) -> Graph:
        """The links that carry messages at iteration k: those in range, less the
        dropped ones, and none during a blackout. Repulsion and the safety filter
        do not use them: they stand for on-board sensing of nearby vehicles."""
        faults = self.scenario.faults
        if any(b.start <= k < b.start + b.length for b in faults.blackout):
            return Graph.empty(self.n)
        if faults.link_drop_probability > 0:
            return topology.drop_links(in_range, faults.link_drop_probability, self.link_rng)
        return in_range

    def _safety_filter(
        self,
        x: np.ndarray,
        at: np.ndarray,
        v: np.ndarray,
        movable: np.ndarray | None = None,
        margins: tuple | None = None,
    ) -> np.ndarray:
        """Keep waypoints at least the safety distance from obstacles and each other.

        A leader holding a path or point (formation, tracking, aggregation) is
        not moved and the others make room; a goal-seeking leader, which flies
        its own way round obstacles, gives way like everyone else. The speed
        bound still applies afterwards, so in a squeeze the distance can fall
        a little short (the metrics report it), and a leader that holds its
        way gives way by what the others could not (`_leader_gives_way`).
        x: the waypoints (N, 3) m; at, v: the vehicles' positions (N, 3) m and
        velocities (N, 3) m/s; movable: who may move (default: as above); margins:
        `_run_on_margin(at, v)`, where the caller has it.
        """
        if movable is None:
            movable = self.active.copy()
            if self.scenario.mission.kind != "goal":
                movable[self.leader] = False  # it holds its path or point; the others make room
        safety = self.scenario.swarm.safety_distance
        margin, margin_max = self._run_on_margin(at, v) if margins is None else margins
        # Alternate: pushing an agent out of an obstacle can push it into another agent.
        for _ in range(_FILTER_ROUNDS):
            x = repulsion.separate(
                x, safety, movable=movable, active=self.active, margin=margin, margin_max=margin_max
            )
            if not self.obstacles.count:
                break
            x = push_out(x, self.obstacles, safety, movable)
        return x

    def _run_on_margin(self, at: np.ndarray, v: np.ndarray):
        """(margin, margin_max) for `repulsion.separate`: per edge, what the
        vehicles at `at` (N, 3) m flying at `v` (N, 3) m/s run on past their
        waypoints towards each other (`repulsion.run_on_margin`), and its
        bound; (None, 0.0) where the scenario has no run-on (integrators)."""
        if self.braking is None:
            return None, 0.0
        delay, deceleration, room = self.braking
        fastest = float(topology.row_norms(v[self.active]).max(initial=0.0))
        run_on = repulsion.stopping_distance(fastest, delay, deceleration)

        def margin(g: Graph) -> np.ndarray:
            return repulsion.run_on_margin(g, at, v, delay, deceleration, room)

        return margin, max(2.0 * run_on - room, 0.0)

    def _repulsion(
        self,
        x: np.ndarray,
        surface: np.ndarray,
        obstacle_dist: np.ndarray,
        near: Graph | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Delta x_r (N, 3) from other agents and from obstacles."""
        agents = repulsion.agent_repulsion(
            x,
            self.eps_r,
            active=self.active,
            newton=bool(getattr(self.method, "newton_repulsion", False)),
            candidates=near,
            **self.rep,
        )
        obstacles = repulsion.obstacle_repulsion(
            x, surface, obstacle_dist, self.eps_obstacle, **self.rep
        )
        return agents, obstacles


class _Open(NamedTuple):
    """What `observe` found for the iteration `advance` completes."""

    obs: Observation
    x: np.ndarray
    target: np.ndarray
    in_range: Graph
    adj: Graph
    delivered: np.ndarray


def _frozen(a: np.ndarray) -> np.ndarray:
    """A read-only copy: the method cannot change what the runner goes on with."""
    out = np.array(a, dtype=None)
    out.flags.writeable = False
    return out
