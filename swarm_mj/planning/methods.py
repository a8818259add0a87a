"""The built-in planning methods by name (`planner.method`): a registry, and the
lookup of a user's `package.module:ClassName`.

    cls = method("consensus")
    planner = cls(scenario, initial_positions, rng)
    waypoints = planner.step(obs)    # the interface of planning/interface.py

The built-ins are `Method`s: the interface's `step` is shared here (the
time-varying pattern that flies single file past obstacles, the aggregation
mission's law, the leader sent to its target, the speed-bounded combination
with repulsion); each subclass's `wanted` is its formation law: where the
agents want to go in one iteration, before all that.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from swarm_mj.planning import consensus, newton, repulsion, topology
from swarm_mj.planning.interface import Observation, SwarmPlanner
from swarm_mj.planning.obstacles import signed_distances

if TYPE_CHECKING:
    from swarm_mj.planning.topology import Graph
    from swarm_mj.scenario import Scenario


# Points checked along each agent's way to its slot (`Method._ways_clear`):
# 0.2 m apart over a 10 m way, finer than the thinnest generated wall.
_WAY_SAMPLES = 50


class Method(SwarmPlanner):
    """A built-in formation law, built once per run like any planner.

    Class attributes (besides the interface's):
      name: as `planner.method` spells it.
      default_step: `planner.step` where the scenario sets none.
      flown_step: the default step where the waypoints are flown by vehicles
        fed their measured positions (the physical model; less for a vehicle
        whose lag allows less, sim/physical.lagged_step); None: default_step.
    """

    name: ClassVar[str]
    default_step: ClassVar[float]
    flown_step: ClassVar[float | None] = None
    leader_tracks_path = True

    def __init__(
        self,
        scenario: Scenario,
        initial_positions: np.ndarray,
        rng: np.random.Generator | None = None,
        **params: Any,
    ):
        if params:
            raise TypeError(f"the built-in method {self.name!r} takes no params")
        super().__init__(scenario, initial_positions, rng)
        sw, pl, ms = scenario.swarm, scenario.planner, scenario.mission
        x0 = np.asarray(initial_positions, dtype=float)
        self.n = sw.agents
        self.step_size = pl.step if pl.step is not None else self.default_step
        self.eps_obstacle = repulsion.ranges(
            pl.repulsion_range, pl.obstacle_range, sw.safety_distance
        )[1]
        self.previous = x0.copy()  # m, x(k-1): measured positions of the last iteration
        self.leader = scenario.leader.id  # this iteration's (from the observation)
        self.active = np.ones(self.n, dtype=bool)
        # The time-varying pattern: a single file along the leader's trail.
        self.single_file = False
        self.file_order: np.ndarray | None = None
        self.file_arc = np.full(self.n, np.nan)  # m back along the trail; NaN: not in it
        self.file_heading = np.array([1.0, 0.0, 0.0])
        self.trail: list[np.ndarray] = []
        self.clear_for = 0
        self.let_go = np.zeros(self.n, dtype=bool)  # left the file for their slots
        anchor = x0[self.leader]
        path_start = np.array(ms.start if ms.start is not None else anchor, float)
        self.heading = _initial_heading(scenario, anchor, path_start)

    def step(self, obs: Observation) -> np.ndarray:
        """x(k+1) (N, 3): the law's wanted waypoints combined with the
        repulsion within the speed bound; the leader steps to its target."""
        x, target, leader = obs.positions, obs.leader_target, obs.leader
        self.leader, self.active = leader, obs.active
        slots = self._update_pattern(x, target, obs)
        push = obs.repulsion
        if self.scenario.mission.kind == "aggregation":
            wanted = consensus.aggregation_step(x, obs.graph, leader, target)
        else:
            graph = self._file_links(obs.graph) if self.single_file else obs.graph
            wanted, push = self.wanted(x, slots, graph, target, push)
            if self.single_file:
                self._led_by_the_pattern(x, wanted, slots, graph, obs)
        steps = repulsion.prioritised_step(wanted - x, push, obs.max_step)
        steps[leader] = repulsion.clip_norm(target - x[leader], obs.max_step)
        steps[~obs.active] = 0.0  # a lost vehicle no longer follows the plan (eq 2)
        self.previous = x.copy()
        return x + steps

    def wanted(
        self, x: np.ndarray, slots: np.ndarray, adj: Graph, target: np.ndarray, push: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """One iteration: (the waypoints wanted (N, 3), the repulsion `push` (N, 3)
        as the law scales it). x: positions (N, 3); slots: the pattern in
        force (N, 3); adj: the links that carried messages; target: the
        leader's target (3,); push: the repulsion, clipped to its range."""
        raise NotImplementedError

    # ------------------------------------------------------------------ pattern

    def _update_pattern(self, x: np.ndarray, target: np.ndarray, obs: Observation) -> np.ndarray:
        """The slots in force at this iteration.

        The nominal pattern, or, while any agent is within reshape_range of an
        obstacle, a single file along the leader's trail: the formation pattern
        is changed on-line so the swarm fits through passages the pattern does
        not (the paper's social foraging). Followers are ranked by how far behind
        the leader they are, so the file forms without crossings.
        """
        pl = self.scenario.planner
        self.heading = _horizontal_unit(target - x[self.leader], self.heading)
        if not (pl.reshape and obs.obstacles.count and self.scenario.mission.kind != "aggregation"):
            return obs.slots
        dist = obs.obstacle_distance.min(axis=1, initial=np.inf)[self.active]  # to the nearest
        near = dist.size and float(dist.min()) < pl.reshape_range
        # A leader parked on its target with the pattern's slots clear: each
        # agent whose straight way to its slot is clear leaves the file for its
        # slot, the others move up the trail behind the leader, and the file
        # dissolves once every way is clear (else it would stay for good when
        # the target is less than a file's length past the obstacles; released
        # all at once, an agent still behind a wall flew into its face and
        # stayed there). Let go, an agent stays let go while the leader stays
        # parked: flying to its slot past a pillar, whose repulsion took it to
        # where its way no longer counted as clear, an agent went back in the
        # file, behind an agent already in its slot, and stayed there
        # (obstacle study, ideal, pillars, N = 6, seed 18).
        commanded = x if obs.waypoints is None else obs.waypoints
        arrived = self._parked(commanded, target) and self._pattern_clear(target, obs)
        if arrived:
            self.let_go |= self._ways_clear(x, target, obs)
        else:
            self.let_go[:] = False
        released = self.let_go.copy()
        # The file holds while agents are cut off from the leader: it leads
        # them back (`_led_by_the_pattern`), where eq 2 would hold them.
        cut_off = self.single_file and bool(self._cut_off(self._file_links(obs.graph)).any())
        starts = self.single_file or self._leader_near(obs)
        if near and not released[self.active].all() and starts:
            self.clear_for = 0
            if not self.single_file or self.file_order[0] != self.leader:
                self._start_file(x, obs.velocities)
        elif cut_off:
            self.clear_for = 0
        elif self.single_file:
            self.clear_for += 1
            if self.clear_for >= pl.reshape_hold:
                self.single_file = False
        if not self.single_file:
            return obs.slots
        self.trail.append(target.copy())
        slots = self._pattern_on(target, obs)
        released[self.leader] = False  # it heads the file
        order = self.file_order[~released[self.file_order]]
        ranks = np.arange(order.size) * self.scenario.swarm.spacing
        slots[order] = _along_trail(np.asarray(self.trail), ranks, self.file_heading)
        self.file_arc[:] = np.nan  # the released and the leader
        self.file_arc[order[1:]] = ranks[1:]
        return slots

    def _file_links(self, graph: Graph) -> Graph:
        """The links a file flies on: a follower in it hears only the leader
        and the file ahead of it; the agents let go to their slots (which fly
        to them straight, `_led_by_the_pattern`) hear the leader and each
        other, so a chain through them to the leader counts (`_cut_off`:
        the file holds until none is cut off). With every link, consensus
        made the file one rigid, translated copy of the trail: the agents
        held by a pillar held back those ahead of them, and the file stopped,
        leader parked at the goal (pillars, N = 8, seed 0). Hearing the
        let-go, the file took on their offsets from their slots at the goal,
        tens of metres at N = 16, and flew back down the trail (pillars,
        N = 16, seed 0)."""
        in_file = ~np.isnan(self.file_arc)
        let_go = ~in_file
        let_go[self.leader] = False
        rank = np.where(in_file, self.file_arc + 1.0, 0.5)
        rank[self.leader] = 0.0
        keep = (rank[graph.dst] <= rank[graph.src]) & ~(in_file[graph.src] & let_go[graph.dst])
        return graph.subgraph(keep)

    def _cut_off(self, graph: Graph) -> np.ndarray:
        """(N,) bool: active agents with no chain of links, as `graph`'s
        messages flow, from the leader. Judged on the links the swarm flies
        on (`_file_links` in the file): on every link in range, the file,
        strung out of the leader's range, counted as reached through the
        let-go it no longer hears, and stood still (pillars, N = 16)."""
        return ~topology.reached_from(graph, self.leader) & self.active

    def _led_by_the_pattern(
        self, x: np.ndarray, wanted: np.ndarray, slots: np.ndarray, graph: Graph, obs: Observation
    ) -> None:
        """In place, while the file is in force. The pattern the leader imposes
        is known to all; only the agreement on it needs links. Three followers
        are led by it rather than by consensus:
        - one let go from the file: straight to its slot (that way is clear:
          it is why it was let go). By consensus among the let-go, those still
          far behind their slots drew the others back with them, out of the
          clear and back into the field (obstacle study, ideal, N = 16: 11 of
          75 fields, with agents let go for good, `_update_pattern`; before,
          the churn of pillars, N = 16, LQR, seed 32);
        - one in the file whose straight way to where consensus sends it does
          not keep the safety distance: one spacing up the leader's trail
          from where it is. Pressed against the obstacle, it stayed there
          (obstacle study, ideal, N = 8: wall seeds 10, 16, 18, maze 10);
        - one in the file cut off from the leader, with no chain of links to
          it (eq 2, or its group's own agreement, would hold it): up the
          trail (pillars seed 16)."""
        cut_off = self._cut_off(graph)
        in_file = ~np.isnan(self.file_arc)
        let_go = ~in_file & self.active
        let_go[self.leader] = False  # it heads the file, to its target
        wanted[let_go] = slots[let_go]
        followers = np.flatnonzero(in_file & self.active)
        safety = self.scenario.swarm.safety_distance
        blocked = ~self._clear(x[followers], wanted[followers], obs.obstacles, safety)
        lone = followers[blocked | cut_off[followers]]
        if not lone.size:
            return
        trail, spacing = np.asarray(self.trail), self.scenario.swarm.spacing
        behind = _arc_on_trail(trail, x[lone], self.file_heading)
        arcs = np.maximum(self.file_arc[lone], behind - spacing)
        wanted[lone] = _along_trail(trail, arcs, self.file_heading)

    def _leader_near(self, obs: Observation) -> bool:
        """The leader, the file's head, is within reshape_range of an obstacle:
        the file starts then, not when any agent is. Started by an agent
        ahead of the leader, the file drew every agent back behind it, out of
        range; it ended, formed again as they closed in, and the random
        switches between files churned the swarm in front of the obstacles
        until it stalled (obstacle study, ideal: pillars seed 36 at N = 6,
        seed 1 at N = 8)."""
        nearest = obs.obstacle_distance[self.leader].min(initial=np.inf)
        return bool(nearest < self.scenario.planner.reshape_range)

    def _parked(self, x: np.ndarray, target: np.ndarray) -> bool:
        """The leader's waypoint (`x`: obs.waypoints, (N, 3)) is its target. Not
        its measured position: a vehicle closes its last millimetre on integral
        action (the Crazyflie LQR's residual halves every 25 iterations), and
        the file waited at the goal 250-330 iterations for it to fall below
        1e-6 m (issue 16, item 3; docs/physical.md "Pace")."""
        return bool(np.linalg.norm(target - x[self.leader]) < 1e-6)

    def _pattern_on(self, target: np.ndarray, obs: Observation) -> np.ndarray:
        """(N, 3) m: the nominal pattern placed with the leader's slot on `target`."""
        return target + (obs.slots - obs.slots[self.leader])

    def _pattern_clear(self, target: np.ndarray, obs: Observation) -> bool:
        """The nominal pattern placed on the leader's target is outside obstacle repulsion."""
        slots = self._pattern_on(target, obs)
        d_slots = signed_distances(slots[self.active], obs.obstacles)
        return bool(d_slots.min() >= self.eps_obstacle)

    def _ways_clear(self, x: np.ndarray, target: np.ndarray, obs: Observation) -> np.ndarray:
        """(N,) bool: the agent's straight segment to its slot of the nominal
        pattern on the leader's target comes no nearer the obstacles than the
        agent is, unless it stays out of obstacle repulsion, and keeps the
        safety distance. Only such a way is flown straight: one that merely
        kept the safety distance led let-go agents into the same opening of a
        wall at once, where the repulsion of its edges and of each other held
        them for good (obstacle study, wall, N = 16: 8 of 50 fields). An agent
        already within repulsion, at the head of the file, may leave it by a
        way that moves off; held to the full range, the file by a wall just
        before the goal never let go of it."""
        here = obs.obstacle_distance.min(axis=1, initial=np.inf)
        margin = np.clip(here, self.scenario.swarm.safety_distance, self.eps_obstacle)
        return self._clear(x, self._pattern_on(target, obs), obs.obstacles, margin)

    def _clear(self, a: np.ndarray, b: np.ndarray, obstacles, margin) -> np.ndarray:
        """(R,) bool: the straight segments a -> b ((R, 3) each) keep `margin`
        (m; a number, or one per segment) from `obstacles`."""
        u = np.linspace(0.0, 1.0, _WAY_SAMPLES)[:, None, None]
        points = (a + u * (b - a)).reshape(-1, 3)  # (S * R, 3)
        d = signed_distances(points, obstacles)
        closest = d.min(axis=1, initial=np.inf).reshape(_WAY_SAMPLES, len(a)).min(axis=0)
        return closest >= margin

    def _start_file(self, x: np.ndarray, v: np.ndarray) -> None:
        self.file_heading = self._file_heading(x, v)
        behind = -(x - x[self.leader]) @ self.file_heading
        behind[self.leader] = -np.inf
        order = np.argsort(behind, kind="stable")
        self.file_order = order[self.active[order]]
        self.trail = [x[self.leader].copy()]
        self.single_file = True

    def _file_heading(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(3,) horizontal unit: the file lines up behind the leader, and goes
        on past the trail's start, along minus this. x, v: positions (N, 3) m
        and velocities (N, 3) m/s.

        The way the swarm came: from the leader back through the followers'
        centroid. Along the leader's heading, a file started where the route
        turns ran straight back into the field: tail slots across a box drew
        the last agents into a pocket behind it, cut off, and the swarm
        stalled (obstacle study, maze, N = 8, seed 5, PID). Followers ahead
        of the leader as the swarm moves (a hand-over to an agent at the
        back) turn back behind it along its heading, as before."""
        others = self.active.copy()
        others[self.leader] = False
        if not others.any():
            return self.heading.copy()
        back = x[others].mean(axis=0) - x[self.leader]
        moving = _horizontal_unit(v[self.active].mean(axis=0), self.heading)
        if back @ moving >= 0:
            return self.heading.copy()
        return -_horizontal_unit(back, -self.heading)


class Consensus(Method):
    """Formation consensus (eq 4) with the neighbours' velocity fed forward."""

    name = "consensus"
    default_step = 1.0  # the gain: 1 is eq 4's jump to the neighbour mean
    # Fed with measured positions that trail their waypoints, the full jump makes
    # followers answer each other's lag: two followers of a 3-vehicle swarm
    # ping-pong by about 10 cm every iteration (formation error over the last
    # quarter 0.086 after the corridor's leader is lost, LQR). At 0.7 it is
    # 0.000 (0.5 too), and over the built-in scenarios the tracking RMSE falls
    # 10-35% with both controllers (`python scripts/physical_check.py --set
    # planner.step=1.0` gives the numbers at the full jump).
    flown_step = 0.7
    # planner.feedforward where the scenario sets none (the physical model may
    # fly less: sim/physical.py, physical_defaults).
    default_feedforward = 0.5
    holds_orientation = True

    def wanted(self, x, slots, adj, target, push):
        p = self
        # Followers add their neighbours' last displacements x(k) - x(k-1): the
        # swarm's velocity, shared by consensus, so a moving formation does not
        # lag its leader. Measured motion, not commanded steps: a vehicle that
        # lags its waypoints must not feed its tracking error back. Both means
        # in one pass over the edges (columns sum independently: same bits).
        means, informed = consensus.neighbour_mean(
            np.concatenate([x - slots, x - p.previous], axis=1), adj
        )
        wanted = consensus.formation_consensus_update(
            x, slots, means[:, :3], informed, p.leader, target, gain=p.step_size
        )
        feedforward = p.scenario.planner.feedforward
        if feedforward is None:
            feedforward = self.default_feedforward
        wanted += feedforward * means[:, 3:]
        return wanted, push


class Paper(Method):
    """The paper's Newton-type attraction (eq 10-15), with an adaptive step
    (eq 19-21) and the pattern's plane imposed once the shape is nearly formed."""

    name = "paper"
    default_step = 0.6  # lambda (or p when adaptive), from scripts/convergence_study.py
    newton_repulsion = True

    # Relative distance error below which the formation starts flattening into
    # its plane (see newton.plane_step): earlier, the third dimension lets the
    # shape unfold past configurations that are local minima in the plane.
    PLANE_ONSET = 0.05

    def __init__(self, scenario, initial_positions, rng=None, **params):
        super().__init__(scenario, initial_positions, rng, **params)
        self.zeta_prev: np.ndarray | None = None

    def wanted(self, x, slots, adj, target, push):
        p = self
        pl, spacing = p.scenario.planner, p.scenario.swarm.spacing
        # d_ij of the slots in force, on the links only (as desired_distances).
        desired = topology.row_norms(slots[adj.src] - slots[adj.dst])
        lam = self._lambda(x, desired, adj)
        unit = pl.potential_unit or spacing
        wanted = x + lam * newton.attraction_step(x, desired, adj, pl.saturation, unit)
        if pl.flatten:
            zeta = newton.distance_error(x, desired, adj) / spacing
            onset = np.exp(-((zeta / self.PLANE_ONSET) ** 2))
            wanted[:, 2] += onset * newton.plane_step(x, slots, adj)
        return wanted, lam * push  # eq 15 scales both terms by lambda

    def _lambda(self, x: np.ndarray, desired: np.ndarray, adj: Graph) -> float | np.ndarray:
        """lambda_i, (N, 1): adaptive (eq 19-21), or fixed (then a scalar: the
        same products as a column of it); `desired` per link of `adj`."""
        p = self
        pl = p.scenario.planner
        if not pl.adaptive:
            return p.step_size
        zeta = newton.distance_error(x, desired, adj)
        prev = zeta if self.zeta_prev is None else self.zeta_prev
        self.zeta_prev = zeta
        lam = newton.adaptive_step(p.step_size, zeta, prev, exponent_limit=pl.adaptive_limit)
        return lam[:, None]


# name -> entry, in the order errors and `--help` list them.
METHODS: dict[str, type[Method]] = {m.name: m for m in (Consensus, Paper)}


def method(name: str) -> type[Method]:
    """The registered method `name`; ValueError (one line) for another name (a
    user's `package.module:ClassName` is imported above this room, by
    swarm_mj/scenario/planners.py, and handed to the runner as a class)."""
    try:
        return METHODS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"planner.method: {name!r} is not one of {', '.join(METHODS)}, nor a "
            "package.module:ClassName"
        ) from None


def method_name(planner: type | object) -> str:
    """What `planner.method` calls a planner class or instance: its registered
    name, or `module:ClassName`."""
    cls = planner if isinstance(planner, type) else type(planner)
    if METHODS.get(getattr(cls, "name", None)) is cls:
        return cls.name
    return f"{cls.__module__}:{cls.__qualname__}"


def _initial_heading(scenario: Scenario, anchor: np.ndarray, path_start: np.ndarray) -> np.ndarray:
    ms = scenario.mission
    if ms.kind == "tracking" and ms.end is not None:
        return _horizontal_unit(np.asarray(ms.end) - path_start, np.array([1.0, 0, 0]))
    if ms.goal is not None:
        return _horizontal_unit(np.asarray(ms.goal) - anchor, np.array([1.0, 0, 0]))
    return np.array([1.0, 0.0, 0.0])


def _horizontal_unit(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    h = np.array([v[0], v[1], 0.0])
    norm = np.sqrt(h.dot(h))  # np.linalg.norm(h) without its checks: the same bits
    return h / norm if norm > 1e-9 else fallback


def _backwards(trail: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`trail` (T, 3, oldest first) newest first, and each point's arc length
    back from the newest (T,)."""
    back = trail[::-1]
    seg = np.linalg.norm(np.diff(back, axis=0), axis=1)
    return back, np.concatenate([[0.0], np.cumsum(seg)])


def _arc_on_trail(trail: np.ndarray, points: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """(R,) arc lengths back along `trail` (T, 3, oldest first) from its newest
    point to its point nearest each of `points` (R, 3); past its oldest point
    the trail goes on straight back along -heading, as in `_along_trail`."""
    back, cum = _backwards(trail)
    # Segments back[s] -> back[s + 1], then the straight way on (unbounded, unit length).
    start = back
    d = np.concatenate([np.diff(back, axis=0), -heading[None]])
    seg = np.append(np.diff(cum), 1.0)
    u = np.einsum("rsk,sk->rs", points[:, None, :] - start, d) / np.maximum(seg, 1e-12) ** 2
    u = np.clip(u, 0.0, np.r_[np.ones(seg.size - 1), np.inf])
    gap = np.linalg.norm(points[:, None, :] - (start + u[..., None] * d), axis=2)
    k = np.argmin(gap, axis=1)
    return cum[k] + u[np.arange(points.shape[0]), k] * seg[k]


def _along_trail(trail: np.ndarray, arc: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Points (R, 3) at arc lengths `arc` (R,) back along `trail` (T, 3, oldest first)
    from its newest point; beyond its oldest point the trail is extended
    straight back along -heading."""
    back, cum = _backwards(trail)
    out = np.empty((arc.size, 3))
    for axis in range(3):
        out[:, axis] = np.interp(arc, cum, back[:, axis])
    beyond = arc > cum[-1]
    out[beyond] = back[-1] - (arc[beyond] - cum[-1])[:, None] * heading
    return out
