"""The planner's formation laws by name (`planner.method`): a registry.

    law = method("consensus")(planner)  # one instance per planner: it may keep state
    wanted, push = law.wanted(x, slots, adj, target, push)

Each entry is a `Method` subclass. Its class attributes say what the rest of
the code needs to know of the law; `wanted` is the law itself: where the
agents want to go in one iteration, before the speed bound and the safety
filter (swarm_mj/planning/planner.py applies both, and the aggregation
mission's own law, the same for every method).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

import numpy as np

from swarm_mj.planning import consensus, newton, topology

if TYPE_CHECKING:
    from swarm_mj.planning.planner import Planner
    from swarm_mj.planning.topology import Graph


class Method:
    """A formation law, built once per planner (`Method(planner)`).

    Class attributes:
      name: as `planner.method` spells it.
      default_step: `planner.step` where the scenario sets none.
      flown_step: the default step where the waypoints are flown by vehicles
        fed their measured positions (the physical model); None: default_step.
      newton_repulsion: agents repel each other in the Newton form of eq 17.
      holds_orientation: the law holds the slots' orientation, not only their
        distances (renders draw the shape where the slots are, not where it
        best fits the swarm).
    """

    name: ClassVar[str]
    default_step: ClassVar[float]
    flown_step: ClassVar[float | None] = None
    newton_repulsion: ClassVar[bool] = False
    holds_orientation: ClassVar[bool] = False

    def __init__(self, planner: Planner):
        self.planner = planner

    def wanted(
        self, x: np.ndarray, slots: np.ndarray, adj: Graph, target: np.ndarray, push: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """One iteration: (the waypoints wanted (N, 3), the repulsion `push` (N, 3)
        as the law scales it). x: positions (N, 3); slots: the pattern in
        force (N, 3); adj: the links that carried messages; target: the
        leader's target (3,); push: the repulsion, clipped to its range."""
        raise NotImplementedError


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
    holds_orientation = True

    def wanted(self, x, slots, adj, target, push):
        p = self.planner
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
        wanted += p.scenario.planner.feedforward * means[:, 3:]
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

    def __init__(self, planner: Planner):
        super().__init__(planner)
        self.zeta_prev: np.ndarray | None = None

    def wanted(self, x, slots, adj, target, push):
        p = self.planner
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
        p = self.planner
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
    """The registered method `name`; ValueError (one line) for another name."""
    try:
        return METHODS[name]
    except KeyError:
        raise ValueError(f"planner.method: {name!r} is not one of {', '.join(METHODS)}") from None
