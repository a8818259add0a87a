"""The scenario schema, declared once: each table is a frozen dataclass and each
field carries its type, range or choices, unit and doc (a `Spec` in the field's
metadata, made by `integer()`, `real()`, `choice()`, `vec3()`...).

Validation (`load.py`), `swarm-mj show --annotated` and the reference page
docs/scenario.md (`reference.py`) all read these declarations. Ranges reject the
absurd, not the unusual. Checks that involve more than one field are in
`checks.py`.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from swarm_mj.common.userclass import is_class_name
from swarm_mj.planning.formations import PATTERNS
from swarm_mj.planning.methods import METHODS as PLANNER_METHODS
from swarm_mj.planning.trajectories import TRAJECTORIES
from swarm_mj.scenario.fields import generate_fields

MISSIONS = ("formation", "aggregation", "tracking", "goal")
MAX_AGENTS = 2048  # the planner holds (N, N, 3) arrays; beyond this they outgrow memory
METHODS = tuple(PLANNER_METHODS)  # the registry's names (swarm_mj/planning/methods.py)
OBSTACLE_KINDS = ("box", "cylinder")
FIELD_KINDS = ("pillars", "wall", "maze")  # generated obstacles (swarm_mj/scenario/fields.py)

Vec3 = tuple[float, float, float]

SCHEMA = "schema"  # the key of a field's `Spec` in its metadata
REQUIRED = dataclasses.MISSING


# --------------------------------------------------------------------------- field specs


@dataclass(frozen=True)
class Spec:
    """What one field accepts, and what the reference page says of it."""

    # integer, number, boolean, string, choice, method, params, vec3, positions,
    # start, box, interval, numbers, table, tables
    kind: str
    doc: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    positive: bool = False  # numbers: > 0; vectors: every component > 0
    bound: float = 1e6  # vectors: |component| <= bound
    choices: tuple[str, ...] = ()
    table: type | None = None  # table, tables: the dataclass of the nested table
    lone: bool = False  # tables: a lone table stands for an array of one
    # Only used when the sibling field `when[0]` is one of `when[1]`; set otherwise
    # it is an error (it would be silently ignored). Required for `required_for`.
    when: tuple[str, tuple[str, ...]] | None = None
    required_for: tuple[str, ...] = ()
    # Left out of the resolved scenario when empty, so the records of runs from
    # before the key existed stay as they were (it loads back as its default).
    omit_empty: bool = False

    def parse(self, value: Any) -> Any:
        """The checked value of a raw (TOML) one; ValueError with a short reason."""
        return _PARSERS[self.kind](self, value)

    def type_text(self) -> str:
        if self.kind == "tables":
            return f"array of [{self.table.__name__}] tables"
        if self.kind == "table":
            return "table"
        return _TYPES[self.kind]

    def range_text(self) -> str:
        """Range or choices, for people."""
        if self.kind == "choice":
            return "one of " + ", ".join(self.choices)
        if self.kind == "method":
            return "one of " + ", ".join(self.choices) + ", or package.module:ClassName"
        if self.kind == "integer":
            if self.lo is not None and self.hi is not None:
                return f"{self.lo} to {self.hi}"
            return f">= {self.lo}" if self.lo is not None else ""
        if self.kind == "number":
            parts = ["> 0"] if self.positive else []
            parts += [f">= {self.lo:g}"] if self.lo is not None else []
            parts += [f"<= {self.hi:g}"] if self.hi is not None else []
            return ", ".join(parts)
        if self.kind in ("interval", "numbers"):
            return "each > 0" if self.positive else ""
        if self.kind in ("vec3", "positions", "start", "box"):
            each = "each > 0, " if self.positive else ""
            return f"{each}each within +-{self.bound:g}"
        return ""


_TYPES = {
    "integer": "integer",
    "number": "number",
    "boolean": "boolean",
    "string": "string",
    "choice": "string",
    "method": "string",
    "params": "table (any keys)",
    "vec3": "[x, y, z]",
    "positions": "list of [x, y, z]",
    "start": '"random" or list of [x, y, z]',
    "box": "[[x, y, z], [x, y, z]]",
    "interval": "[low, high]",
    "numbers": "list of numbers",
}


def _field(default: Any, spec: Spec) -> Any:
    if default is REQUIRED:
        return dataclasses.field(metadata={SCHEMA: spec})
    return dataclasses.field(default=default, metadata={SCHEMA: spec})


def integer(default: Any = REQUIRED, *, lo: int | None = None, hi: int | None = None, **spec):
    return _field(default, Spec("integer", lo=lo, hi=hi, **spec))


def real(default: Any = REQUIRED, *, lo=None, hi=None, positive=False, **spec):
    return _field(default, Spec("number", lo=lo, hi=hi, positive=positive, **spec))


def boolean(default: Any = REQUIRED, **spec):
    return _field(default, Spec("boolean", **spec))


def text(default: Any = REQUIRED, **spec):
    return _field(default, Spec("string", **spec))


def choice(options: tuple[str, ...], default: Any = REQUIRED, **spec):
    return _field(default, Spec("choice", choices=tuple(options), **spec))


def method_name(options: tuple[str, ...], default: str, **spec):
    """A registered name, or a user's class as `package.module:ClassName`
    (imported and checked when the scenario is: checks.py)."""
    return _field(default, Spec("method", choices=tuple(options), **spec))


def params(**spec):
    """A table of any keys, passed through (to a user's class); {} by default."""
    spec = Spec("params", omit_empty=True, **spec)
    return dataclasses.field(default_factory=dict, metadata={SCHEMA: spec})


def vec3(default: Any = None, *, positive: bool = False, bound: float = 1e6, **spec):
    return _field(default, Spec("vec3", positive=positive, bound=bound, **spec))


def positions(default: Any = None, **spec):
    return _field(default, Spec("positions", **spec))


def start_positions(default: Any = "random", **spec):
    return _field(default, Spec("start", **spec))


def corners(default: Any, **spec):
    return _field(default, Spec("box", **spec))


def interval(default: Any = None, *, positive: bool = False, **spec):
    return _field(default, Spec("interval", positive=positive, **spec))


def numbers(default: Any = None, *, positive: bool = False, **spec):
    return _field(default, Spec("numbers", positive=positive, **spec))


def table(cls: type, default: Any = None, **spec):
    """A nested table; its default is `cls()` unless REQUIRED."""
    return _field(cls() if default is None else default, Spec("table", table=cls, **spec))


def tables(cls: type, *, lone: bool = False, **spec):
    """An array of tables ([[faults.blackout]]), as a tuple of `cls`."""
    return _field((), Spec("tables", table=cls, lone=lone, **spec))


def specs(cls: type) -> Iterator[tuple[dataclasses.Field, Spec]]:
    """The declared fields of a table, in order (fields without a Spec are not input)."""
    for f in dataclasses.fields(cls):
        if SCHEMA in f.metadata:
            yield f, f.metadata[SCHEMA]


# --------------------------------------------------------------------------- the tables


@dataclass(frozen=True)
class SwarmSpec:
    """The vehicles and the formation they hold."""

    agents: int = integer(lo=2, hi=MAX_AGENTS, doc="number of vehicles")
    formation: str = choice(PATTERNS, "square", doc="the pattern of the slots")
    spacing: float = real(
        2.0, positive=True, hi=1e4, unit="m", doc="between neighbouring slots (the paper's d_ij)"
    )
    offsets: tuple[Vec3, ...] | None = positions(
        unit="m",
        doc="explicit slots, one per agent",
        when=("formation", ("offsets",)),
        required_for=("offsets",),
    )
    columns: int | None = integer(
        None,
        lo=1,
        hi=100_000,
        doc="grid columns (default: square-ish)",
        when=("formation", ("grid",)),
    )
    comm_range: float = real(
        6.0, positive=True, hi=1e6, unit="m", doc="communication range of every link"
    )
    safety_distance: float = real(
        0.5,
        positive=True,
        hi=1e4,
        unit="m",
        doc="minimum centre-to-centre distance kept (default: 0.5, or, for a vehicle wider "
        "than 0.2 m, its diameter + 0.3: swarm_mj/scenario/vehicle_size.py)",
    )
    start: str | tuple[Vec3, ...] = start_positions(
        unit="m", doc="start positions, one per agent, or random within start_box"
    )
    start_box: tuple[Vec3, Vec3] = corners(
        ((-4.0, -4.0, 1.0), (4.0, 4.0, 3.0)),
        unit="m",
        doc="low and high corners of the random start",
    )
    vehicle: str = text("crazyflie", doc="built-in vehicle name or MJCF path")


@dataclass(frozen=True)
class LeaderSpec:
    """The agent that follows the mission; the others follow it."""

    id: int = integer(0, lo=0, doc="the leader's index (< swarm.agents)")
    switch_every: int = integer(
        0, lo=0, hi=10_000_000, doc="iterations between random leader switches; 0 = fixed leader"
    )


@dataclass(frozen=True)
class MissionSpec:
    """What the swarm does."""

    kind: str = choice(MISSIONS, "formation", doc="the mission")
    trajectory: str | None = choice(
        TRAJECTORIES,
        None,
        doc="the leader's reference path",
        when=("kind", ("tracking",)),
        required_for=("tracking",),
    )
    start: Vec3 | None = vec3(
        unit="m",
        doc="tracking path start (default: the leader's start)",
        when=("kind", ("tracking",)),
    )
    end: Vec3 | None = vec3(
        unit="m",
        doc="tracking path end",
        when=("kind", ("tracking",)),
        required_for=("tracking",),
    )
    amplitude: float = real(
        1.0,
        lo=0.0,
        hi=1e5,
        unit="m",
        doc="lateral amplitude of the path",
        when=("trajectory", ("sawtooth", "sinusoidal")),
    )
    period: float = real(
        10.0,
        positive=True,
        hi=1e7,
        unit="s",
        doc="period of the path",
        when=("trajectory", ("sawtooth", "sinusoidal")),
    )
    goal: Vec3 | None = vec3(
        unit="m",
        doc="goal / aggregation point; optional formation goal",
        when=("kind", ("formation", "aggregation", "goal")),
        required_for=("aggregation", "goal"),
    )
    speed: float = real(
        0.5,
        positive=True,
        hi=1e3,
        unit="m/s",
        doc="of the tracking reference, or of a goal-seeking or aggregation leader",
    )
    tolerance: float = real(
        0.1, positive=True, hi=1e5, unit="m", doc="leader distance that counts as goal reached"
    )
    radius: float | None = real(
        None,
        positive=True,
        hi=1e6,
        unit="m",
        doc="arrival: every agent within it of the leader's target",
    )
    stall_time: float = real(
        20.0,
        lo=0.0,
        hi=1e7,
        unit="s",
        doc="planner time without progress to the goal or the formation after which "
        "the run ends with status `stalled` (docs/metrics.md); 0 = never",
        when=("kind", ("formation", "aggregation", "goal")),
    )


@dataclass(frozen=True)
class PlannerSpec:
    """The formation planner, which turns the swarm's positions into waypoints."""

    method: str = method_name(
        METHODS,
        "consensus",
        doc="the planning law: a built-in, or a user's planner class (docs/methods.md)",
    )
    params: dict[str, Any] = params(
        doc="a user planner's own keys, passed to its constructor (not for the built-ins)"
    )
    dt: float = real(0.1, positive=True, hi=100.0, unit="s", doc="per iteration")
    step: float | None = real(
        None,
        positive=True,
        hi=100.0,
        doc="consensus gain (<= 1) / paper lambda (or p when adaptive); default: the method's",
    )
    adaptive: bool = boolean(False, doc="paper: adaptive step (eq 19-21)")
    adaptive_limit: float = real(0.5, lo=0.0, hi=10.0, doc="bound on the exponent of eq 20")
    saturation: float = real(
        0.5,
        lo=0.0,
        hi=1e4,
        unit="m",
        doc="paper: Newton terms shrink linearly within this (0 = eq 10)",
    )
    potential_unit: float | None = real(
        None,
        positive=True,
        hi=1e4,
        unit="m",
        doc="paper: unit of the polynomial (default: spacing)",
    )
    flatten: bool = boolean(
        True, doc="paper: impose the pattern's plane once the shape is nearly formed"
    )
    max_speed: float | None = real(
        None, positive=True, hi=1e3, unit="m/s", doc="unbounded when unset, as in the paper"
    )
    min_altitude: float | None = real(
        None, lo=0.0, hi=1e5, unit="m", doc="waypoints never lower (default: safety_distance)"
    )
    braking_deceleration: float | None = real(
        None,
        positive=True,
        hi=1e4,
        unit="m/s^2",
        doc="vehicles closing on each other run on past their waypoints, braking at this: "
        "their waypoints are kept that much further apart (unset: no run-on, as for "
        "integrators; physical model: the reference's acceleration bound)",
    )
    braking_delay: float | None = real(
        None,
        lo=0.0,
        hi=100.0,
        unit="s",
        doc="how long a vehicle flies on at its speed before it brakes (default: 0; physical "
        "model: its tilt time)",
    )
    braking_room: float | None = real(
        None,
        lo=0.0,
        hi=1e4,
        unit="m",
        doc="run-on the safety distance already leaves a closing pair (default: 0; physical "
        "model: safety_distance less the vehicle's diameter)",
    )
    feedforward: float | None = real(
        None,
        lo=0.0,
        hi=1.0,
        doc="consensus: weight of the neighbours' last steps (0 = off; < 1, as 1 is unstable); "
        "default: 0.5 (physical model: less for a vehicle whose tracking filter is slowed)",
    )
    repulsion_range: float | None = real(
        None, positive=True, hi=1e4, unit="m", doc="eps_r of eq 17 (default: 2 x safety_distance)"
    )
    repulsion_gain: float = real(0.05, lo=0.0, hi=1e6, unit="m^3", doc="scale of eq 17")
    repulsion_cr: float = real(1.0, positive=True, hi=1e4, unit="m", doc="C_r of eq 17")
    repulsion_mu: float = real(2.0, positive=True, hi=100.0, doc="mu of eq 17")
    obstacle_range: float | None = real(
        None,
        positive=True,
        hi=1e4,
        unit="m",
        doc="obstacle repulsion range (default: repulsion_range)",
    )
    reshape: bool = boolean(
        True, doc="fly single file while obstacles are near (time-varying pattern)"
    )
    reshape_range: float = real(
        3.0,
        positive=True,
        hi=1e4,
        unit="m",
        doc="the leader's obstacle distance that starts the single file (it holds while any "
        "agent is this near)",
    )
    reshape_hold: int = integer(
        10, lo=0, hi=1_000_000, doc="iterations clear of obstacles before the pattern is restored"
    )
    route: str = choice(
        ("direct", "planned"),
        "direct",
        doc="a goal-seeking leader's way to its point: direct (the paper's: straight at it, "
        "pushed off obstacles by repulsion) or planned round the known obstacles",
    )


@dataclass(frozen=True)
class Obstacle:
    """One [[obstacles]] table: a box or an upright cylinder."""

    kind: str = choice(OBSTACLE_KINDS, doc="the shape")
    center: Vec3 = vec3(REQUIRED, unit="m", doc="the centre")
    size: Vec3 | None = vec3(
        positive=True,
        unit="m",
        doc="full edge lengths",
        when=("kind", ("box",)),
        required_for=("box",),
    )
    radius: float | None = real(
        None,
        positive=True,
        hi=1e5,
        unit="m",
        doc="of the cylinder",
        when=("kind", ("cylinder",)),
        required_for=("cylinder",),
    )
    height: float | None = real(
        None,
        positive=True,
        hi=1e5,
        unit="m",
        doc="of the cylinder",
        when=("kind", ("cylinder",)),
        required_for=("cylinder",),
    )
    name: str | None = text(None, doc="a name for the scene and the messages")
    known: bool = boolean(
        True,
        doc="false: an unmapped obstacle, which the physics (and the collision count) "
        "sees but the planner does not",
    )

    def to_dict(self) -> dict[str, Any]:
        return _resolved(self)


_PILLARS, _WALL, _MAZE = ("kind", ("pillars",)), ("kind", ("wall",)), ("kind", ("maze",))


@dataclass(frozen=True)
class ObstacleField:
    """One [[obstacle_fields]] table: obstacles generated from the scenario's
    seed (swarm_mj/scenario/fields.py). Walls and mazes are axis-aligned boxes,
    pillars upright cylinders."""

    kind: str = choice(FIELD_KINDS, doc="what is generated")
    region: tuple[Vec3, Vec3] | None = corners(
        None,
        unit="m",
        doc="low and high corners: the pillars stand inside it, from its floor to its top",
        when=_PILLARS,
        required_for=("pillars",),
    )
    count: int | None = integer(
        None, lo=1, hi=100_000, doc="pillars (or set density)", when=_PILLARS
    )
    density: float | None = real(
        None,
        positive=True,
        hi=100.0,
        unit="1/m^2",
        doc="pillars per m^2 of the region's floor",
        when=_PILLARS,
    )
    radius: tuple[float, float] | None = interval(
        None,
        positive=True,
        unit="m",
        doc="pillar radii, drawn uniformly",
        when=_PILLARS,
        required_for=("pillars",),
    )
    min_gap: float | None = real(
        None,
        positive=True,
        hi=1e4,
        unit="m",
        doc="between pillar surfaces (default: 2 x swarm.safety_distance, the narrowest "
        "passage the safety filter lets a vehicle through)",
        when=_PILLARS,
    )
    center: Vec3 | None = vec3(
        unit="m", doc="the wall's centre", when=_WALL, required_for=("wall",)
    )
    along: str | None = choice(("x", "y"), "y", doc="the axis the wall runs along", when=_WALL)
    length: float | None = real(
        None,
        positive=True,
        hi=1e5,
        unit="m",
        doc="of the wall",
        when=_WALL,
        required_for=("wall",),
    )
    thickness: float | None = real(
        0.2, positive=True, hi=1e4, unit="m", doc="of the wall", when=_WALL
    )
    gaps: tuple[float, ...] | None = numbers(
        None,
        positive=True,
        unit="m",
        doc="the widths of the wall's openings",
        when=_WALL,
        required_for=("wall",),
    )
    gap_centers: tuple[float, ...] | None = numbers(
        None,
        unit="m",
        doc="each opening's centre along the wall, from its centre (default: evenly spaced)",
        when=_WALL,
    )
    grid: str | None = text(
        None,
        doc="rows of '#' (a box) and '.' (free), the first row at the highest y; "
        "columns run along x",
        when=_MAZE,
        required_for=("maze",),
    )
    origin: Vec3 | None = vec3(
        unit="m",
        doc="the grid's corner at the lowest x and y, on its floor",
        when=_MAZE,
        required_for=("maze",),
    )
    cell: float | None = real(
        1.0, positive=True, hi=1e4, unit="m", doc="edge of a grid cell", when=_MAZE
    )
    height: float | None = real(
        3.0,
        positive=True,
        hi=1e5,
        unit="m",
        doc="of the wall or maze",
        when=("kind", ("wall", "maze")),
    )


@dataclass(frozen=True)
class PhysicsSpec:
    """The physical model (`--model physical`)."""

    timestep: float = real(
        0.002,
        positive=True,
        hi=0.05,
        unit="s",
        doc="physics step, whatever the vehicle MJCF declares (a run whose vehicle "
        "file declares another says so in its warnings); refused if too coarse for the "
        "controller's fastest closed-loop pole (docs/physical.md)",
    )


@dataclass(frozen=True)
class Blackout:
    """One whole-swarm communication loss."""

    start: int = integer(lo=0, doc="iteration at which every link goes down (< iterations)")
    length: int = integer(lo=1, doc="iterations it lasts")


@dataclass(frozen=True)
class WindSpec:
    """Wind on every vehicle (physical model)."""

    force: Vec3 = vec3((0.0, 0.0, 0.0), bound=1e3, unit="N", doc="steady, on every vehicle")
    gust_std: float = real(
        0.0, lo=0.0, hi=1e3, unit="N", doc="standard deviation of each gust component"
    )
    gust_time: float = real(
        2.0, positive=True, hi=1e4, unit="s", doc="correlation time of the gusts (Gauss-Markov)"
    )


@dataclass(frozen=True)
class MotorDegradation:
    """One weakened rotor (physical model)."""

    agent: int = integer(lo=0, doc="the vehicle (< swarm.agents)")
    motor: int = integer(lo=0, doc="index among the vehicle's rotor actuators (MJCF order)")
    factor: float = real(lo=0.0, hi=1.0, doc="thrust scale, 0 (dead) to 1 (healthy)")


@dataclass(frozen=True)
class FaultSpec:
    """Injected faults (docs/faults.md); the defaults are a healthy swarm."""

    leader_loss_iteration: int | None = integer(
        None, lo=0, doc="iteration at which the leader is lost (< iterations)"
    )
    link_drop_probability: float = real(
        0.0, lo=0.0, hi=1.0, doc="each link, independently, per iteration"
    )
    blackout: tuple[Blackout, ...] = tables(
        Blackout, lone=True, doc="whole-swarm communication losses"
    )
    connectivity_horizon: int = integer(
        10,
        lo=1,
        hi=1_000_000,
        doc="iterations over which the union of the communication graphs must be "
        "connected (joint connectivity); a run where it is not says so",
    )
    position_noise: float = real(
        0.0, lo=0.0, hi=100.0, unit="m", doc="standard deviation per axis of measured positions"
    )
    velocity_noise: float = real(
        0.0, lo=0.0, hi=100.0, unit="m/s", doc="of measured velocities (physical model)"
    )
    measurement_delay: float = real(
        0.0, lo=0.0, hi=60.0, unit="s", doc="age of the measured positions and velocities"
    )
    wind: WindSpec = table(WindSpec, doc="physical model")
    motor_degradation: tuple[MotorDegradation, ...] = tables(
        MotorDegradation, lone=True, doc="physical model"
    )


@dataclass(frozen=True)
class Scenario:
    """A scenario file: top-level keys, then its tables."""

    name: str = text(doc="the scenario's name")
    iterations: int = integer(lo=1, hi=10_000_000, doc="planner iterations to run")
    swarm: SwarmSpec = table(SwarmSpec, REQUIRED, doc="the vehicles and their formation")
    seed: int = integer(0, lo=0, hi=2**63 - 1, doc="random seed (random starts, faults, gusts)")
    description: str = text("", doc="one line, for `swarm-mj list`")
    leader: LeaderSpec = table(LeaderSpec, doc="the leader")
    mission: MissionSpec = table(MissionSpec, doc="what the swarm does")
    planner: PlannerSpec = table(PlannerSpec, doc="the formation planner")
    obstacles: tuple[Obstacle, ...] = tables(Obstacle, doc="boxes and cylinders")
    obstacle_fields: tuple[ObstacleField, ...] = tables(
        ObstacleField,
        doc="generated obstacles: pillar forests, walls with gaps, box mazes",
        omit_empty=True,
    )
    physics: PhysicsSpec = table(PhysicsSpec, doc="the physical model")
    faults: FaultSpec = table(FaultSpec, doc="injected faults")
    source: str = ""  # where it was loaded from (not part of the physics; not input)

    @property
    def agents(self) -> int:
        return self.swarm.agents

    def to_dict(self) -> dict[str, Any]:
        """The fully resolved scenario, JSON-ready (tuples become lists); keys
        the scenario does not use (see `Spec.when`) are null, so the dict loads back."""
        return _resolved(self)

    @functools.cached_property
    def all_obstacles(self) -> tuple[Obstacle, ...]:
        """The listed obstacles, then those of `obstacle_fields`, generated from
        `seed` (each field its own stream: swarm_mj/scenario/fields.py)."""
        return self.obstacles + tuple(Obstacle(**o) for o in generate_fields(self))

    def replace(self, **changes: Any) -> Scenario:
        return dataclasses.replace(self, **changes)


def used(cls: type, name: str, values: Mapping[str, Any]) -> bool:
    """Whether field `name` of table `cls` is used, given the table's `values` (its
    set keys; the others take their defaults): its `when` holds, and the field
    `when` names is itself used."""
    spec = _spec_of(cls, name)
    if spec is None or spec.when is None:
        return True
    other, allowed = spec.when
    value = values[other] if other in values else default_of(cls, other)
    return value in allowed and used(cls, other, values)


def _omit_empty(cls: type, name: str) -> bool:
    spec = _spec_of(cls, name)
    return spec is not None and spec.omit_empty


def _spec_of(cls: type, name: str) -> Spec | None:
    return next((spec for f, spec in specs(cls) if f.name == name), None)


def default_of(cls: type, name: str) -> Any:
    return next(f.default for f in dataclasses.fields(cls) if f.name == name)


def _resolved(value: Any) -> Any:
    if dataclasses.is_dataclass(value):
        values = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
        cls = type(value)
        values = {k: v for k, v in values.items() if v or not _omit_empty(cls, k)}
        return {k: _resolved(v) if used(cls, k, values) else None for k, v in values.items()}
    if isinstance(value, (list, tuple)):
        return [_resolved(v) for v in value]
    if isinstance(value, dict):  # planner.params: a copy, so the scenario keeps its own
        return {k: _resolved(v) for k, v in value.items()}
    return value


# --------------------------------------------------------------------------- parsers


def show_value(value: Any) -> str:
    text_ = repr(value)
    return text_ if len(text_) <= 40 else text_[:37] + "..."


def _number(value: Any, *, integer: bool) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        kind = "an integer" if integer else "a number"
        raise ValueError(f"expected {kind}, got {show_value(value)}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"must be finite, got {value}")
    if integer:
        if isinstance(value, float):
            if not value.is_integer():
                raise ValueError(f"expected an integer, got {value}")
            value = int(value)
        return int(value)
    return float(value)


def _integer(spec: Spec, v: Any) -> int:
    n = _number(v, integer=True)
    if spec.lo is not None and n < spec.lo:
        raise ValueError(f"must be >= {spec.lo}, got {n}")
    if spec.hi is not None and n > spec.hi:
        raise ValueError(f"must be <= {spec.hi}, got {n}")
    return n


def _real(spec: Spec, v: Any) -> float:
    x = _number(v, integer=False)
    if spec.positive and x <= 0:
        raise ValueError(f"must be > 0, got {x:g}")
    if spec.lo is not None and x < spec.lo:
        raise ValueError(f"must be >= {spec.lo:g}, got {x:g}")
    if spec.hi is not None and x > spec.hi:
        raise ValueError(f"must be <= {spec.hi:g}, got {x:g}")
    return x


def _boolean(spec: Spec, v: Any) -> bool:
    if not isinstance(v, bool):
        raise ValueError(f"expected true or false, got {show_value(v)}")
    return v


def _string(spec: Spec, v: Any) -> str:
    if not isinstance(v, str):
        raise ValueError(f"expected a string, got {show_value(v)}")
    return v


def _choice(spec: Spec, v: Any) -> str:
    options = spec.choices
    if not isinstance(v, str):
        raise ValueError(f"expected one of {', '.join(options)}, got {show_value(v)}")
    if v not in options:
        raise ValueError(f"{v!r} is not one of {', '.join(options)}{did_you_mean(v, options)}")
    return v


def did_you_mean(word: str, options: Any) -> str:
    hint = difflib.get_close_matches(word, list(options), n=1)
    return f" (did you mean {hint[0]!r}?)" if hint else ""


def _method(spec: Spec, v: Any) -> str:
    if isinstance(v, str) and (v in spec.choices or is_class_name(v)):
        return v
    raise ValueError(
        f"{show_value(v)} is not one of {', '.join(spec.choices)}, nor a "
        f"package.module:ClassName{did_you_mean(v, spec.choices) if isinstance(v, str) else ''}"
    )


def _params(spec: Spec, v: Any) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise ValueError(f"expected a table, got {show_value(v)}")
    return {key: _plain(value, key) for key, value in v.items()}


def _plain(value: Any, where: str) -> Any:
    """A TOML value that goes into JSON as it is (a date or time does not)."""
    if isinstance(value, dict):
        return {k: _plain(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{where}: must be finite, got {value}")
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    raise ValueError(
        f"{where}: expected a string, number, boolean, array or table, got "
        f"{type(value).__name__} {show_value(value)}"
    )


def _vec3(spec: Spec, v: Any) -> Vec3:
    if not isinstance(v, (list, tuple)) or len(v) != 3:
        raise ValueError(f"expected 3 numbers [x, y, z], got {show_value(v)}")
    out = tuple(_number(x, integer=False) for x in v)
    if spec.positive and min(out) <= 0:
        raise ValueError(f"every component must be > 0, got {list(out)}")
    if max(abs(x) for x in out) > spec.bound:
        raise ValueError(f"every component must be within +-{spec.bound:g}, got {list(out)}")
    return out


def _positions(spec: Spec, v: Any) -> tuple[Vec3, ...]:
    if not isinstance(v, (list, tuple)) or not v:
        raise ValueError(f"expected a list of [x, y, z] positions, got {show_value(v)}")
    out = []
    for i, row in enumerate(v):
        try:
            out.append(_vec3(spec, row))
        except ValueError as exc:
            raise ValueError(f"row {i}: {exc}") from None
    return tuple(out)


def _start(spec: Spec, v: Any) -> str | tuple[Vec3, ...]:
    if isinstance(v, str):
        if v != "random":
            raise ValueError(f'expected "random" or a list of positions, got {v!r}')
        return v
    return _positions(spec, v)


def _box(spec: Spec, v: Any) -> tuple[Vec3, Vec3]:
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise ValueError(
            f"expected [[x, y, z], [x, y, z]] (low and high corners), got {show_value(v)}"
        )
    lo, hi = _vec3(spec, v[0]), _vec3(spec, v[1])
    if any(h <= lo_ for lo_, h in zip(lo, hi, strict=True)):
        raise ValueError(f"high corner {list(hi)} must exceed low corner {list(lo)} in x, y and z")
    return (lo, hi)


def _interval(spec: Spec, v: Any) -> tuple[float, float]:
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise ValueError(f"expected [low, high], got {show_value(v)}")
    lo, hi = (_number(x, integer=False) for x in v)
    if spec.positive and lo <= 0:
        raise ValueError(f"must be > 0, got {lo:g}")
    if hi < lo:
        raise ValueError(f"high {hi:g} is below low {lo:g}")
    return (lo, hi)


def _numbers(spec: Spec, v: Any) -> tuple[float, ...]:
    if not isinstance(v, (list, tuple)) or not v:
        raise ValueError(f"expected a list of numbers, got {show_value(v)}")
    out = tuple(_number(x, integer=False) for x in v)
    if spec.positive and min(out) <= 0:
        raise ValueError(f"every number must be > 0, got {list(out)}")
    return out


_PARSERS = {
    "integer": _integer,
    "number": _real,
    "boolean": _boolean,
    "string": _string,
    "choice": _choice,
    "method": _method,
    "params": _params,
    "vec3": _vec3,
    "positions": _positions,
    "start": _start,
    "box": _box,
    "interval": _interval,
    "numbers": _numbers,
}
