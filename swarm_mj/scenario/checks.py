"""Checks that involve more than one field of a scenario, on the built `Scenario`.

The checks one field's declaration can state (type, range, choices, and the
keys another key's value makes required or unused) are in `schema.py`; these
are the rest. Each raises `ScenarioError` with one line naming the field.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from swarm_mj.common.errors import ScenarioError

if TYPE_CHECKING:
    from swarm_mj.scenario.schema import Scenario


def _fail(label: str, field: str, message: str) -> None:
    raise ScenarioError(f"{label}: {field}: {message}")


def check_scenario(s: Scenario, label: str, *, imports: bool = True) -> None:
    """Every check that involves more than one field. `imports`: import a user's
    planner class to check it (False: a saved run, read where it may not be)."""
    n = s.swarm.agents
    sw, ms, pl = s.swarm, s.mission, s.planner
    if s.leader.id >= n:
        _fail(label, "leader.id", f"must be < swarm.agents ({n}), got {s.leader.id}")
    if sw.formation == "offsets" and len(sw.offsets) != n:
        _fail(label, "swarm.offsets", f"expected {n} rows (one per agent), got {len(sw.offsets)}")
    if sw.formation == "none" and ms.kind != "aggregation":
        _fail(label, "swarm.formation", '"none" is only valid for mission.kind = "aggregation"')
    if sw.formation == "offsets":
        import numpy as np

        from swarm_mj.planning.formations import desired_distances, pattern_offsets

        d = desired_distances(
            pattern_offsets("offsets", n, sw.spacing, offsets=np.array(sw.offsets))
        )
        np.fill_diagonal(d, np.inf)
        if d.min() < sw.safety_distance:
            _fail(
                label,
                "swarm.offsets",
                f"two slots are {d.min():.3g} m apart, closer than "
                f"swarm.safety_distance ({sw.safety_distance:g} m)",
            )
    elif sw.formation != "none" and sw.spacing < sw.safety_distance:
        _fail(
            label,
            "swarm.spacing",
            f"{sw.spacing:g} m is less than swarm.safety_distance "
            f"({sw.safety_distance:g} m): the formation would violate it",
        )
    if isinstance(sw.start, tuple) and len(sw.start) != n:
        _fail(label, "swarm.start", f"expected {n} positions (one per agent), got {len(sw.start)}")
    for key in ("start", "end", "goal"):
        point = getattr(ms, key)
        if point is not None and point[2] <= 0.0:
            _fail(label, f"mission.{key}", f"z = {point[2]:g} m is not above the floor (z = 0)")
    if ms.kind != "tracking" and 0.0 < ms.stall_time < pl.dt:
        _fail(
            label,
            "mission.stall_time",
            f"{ms.stall_time:g} s is shorter than one planner iteration "
            f"(planner.dt = {pl.dt:g} s); 0 turns the stall check off",
        )
    if pl.feedforward is not None and pl.feedforward >= 1.0:
        _fail(
            label,
            "planner.feedforward",
            f"must be < 1 (at 1 the formation oscillates), got {pl.feedforward:g}",
        )
    _check_method(s, label, imports)
    if pl.method == "consensus" and pl.step is not None and pl.step > 1.0:
        _fail(label, "planner.step", f"the consensus gain must be in (0, 1], got {pl.step:g}")
    if pl.repulsion_range is not None and pl.repulsion_range < sw.safety_distance:
        _fail(
            label,
            "planner.repulsion_range",
            f"{pl.repulsion_range:g} m is less than "
            f"swarm.safety_distance ({sw.safety_distance:g} m)",
        )
    if sw.columns is not None and sw.columns > n:
        _fail(label, "swarm.columns", f"more columns ({sw.columns}) than agents ({n})")
    if sw.formation not in ("none", "offsets") or sw.offsets is not None:
        _check_formation_graph(s, label)
    _check_faults(s, label)
    _check_fields(s, label)


def _check_method(s: Scenario, label: str, imports: bool) -> None:
    """A built-in takes no `[planner.params]`; a user's class must import and be
    a planner class (UserClassError, one line)."""
    from swarm_mj.planning.methods import METHODS
    from swarm_mj.scenario.planners import planner_class

    pl = s.planner
    if pl.method in METHODS:
        if pl.params:
            _fail(
                label,
                "planner.params",
                f"the built-in method {pl.method!r} takes no params (its settings are "
                f"[planner] keys); got {', '.join(pl.params)}",
            )
    elif imports:
        planner_class(pl.method, f"{label}: planner.method")


def _check_formation_graph(s: Scenario, label: str) -> None:
    """The formation, once formed, must be one communication graph: agents out of
    every neighbour's range could not hold their slots."""
    import numpy as np

    from swarm_mj.planning.formations import pattern_offsets
    from swarm_mj.planning.topology import adjacency, is_connected

    sw = s.swarm
    slots = pattern_offsets(
        sw.formation,
        sw.agents,
        sw.spacing,
        offsets=None if sw.offsets is None else np.array(sw.offsets),
        columns=sw.columns,
    )
    if not is_connected(adjacency(slots, sw.comm_range)):
        _fail(
            label,
            "swarm.comm_range",
            f"{sw.comm_range:g} m: the {sw.formation} formation of {sw.agents} agents "
            f"(spacing {sw.spacing:g} m) would not be one connected graph",
        )


def _check_fields(s: Scenario, label: str) -> None:
    """Each pillar field sets one of count and density; every field can be built
    (generating them raises the one-line reason: swarm_mj/scenario/fields.py)."""
    for i, f in enumerate(s.obstacle_fields):
        if f.kind == "pillars" and (f.count is None) == (f.density is None):
            _fail(label, f"obstacle_fields[{i}]", "set one of count and density")
    s.all_obstacles  # noqa: B018 (generated once here, cached on the scenario)


def _check_faults(s: Scenario, label: str) -> None:
    f = s.faults
    loss = f.leader_loss_iteration
    if loss is not None and loss >= s.iterations:
        _fail(
            label,
            "faults.leader_loss_iteration",
            f"must be < iterations ({s.iterations}), got {loss}",
        )
    for i, b in enumerate(f.blackout):
        if b.start >= s.iterations:
            _fail(
                label,
                f"faults.blackout[{i}].start",
                f"must be < iterations ({s.iterations}), got {b.start}",
            )
    seen = set()
    for i, d in enumerate(f.motor_degradation):
        where = f"faults.motor_degradation[{i}]"
        if d.agent >= s.agents:
            _fail(label, f"{where}.agent", f"must be < swarm.agents ({s.agents}), got {d.agent}")
        if (d.agent, d.motor) in seen:
            _fail(label, where, f"agent {d.agent} motor {d.motor} is degraded twice")
        seen.add((d.agent, d.motor))
