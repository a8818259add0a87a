"""Scenarios: TOML files loaded and validated into frozen dataclasses.

A scenario is a built-in name (`swarm-mj list`) or a path to a TOML file.
Dotted overrides (`swarm.agents=6`) are applied to the raw table before
validation, the same way from the CLI (`--set`) and from Python.
Every problem raises `ScenarioError` with one line naming the file, the field
and what is wrong.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import math
import tomllib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm_mj.common.errors import ScenarioError
from swarm_mj.common.paths import scenarios_dir
from swarm_mj.planning.formations import PATTERNS
from swarm_mj.planning.methods import METHODS as PLANNER_METHODS
from swarm_mj.planning.trajectories import TRAJECTORIES

MISSIONS = ("formation", "aggregation", "tracking", "goal")
MAX_AGENTS = 2048  # the planner holds (N, N, 3) arrays; beyond this they outgrow memory
METHODS = tuple(PLANNER_METHODS)  # the registry's names (swarm_mj/planning/methods.py)
OBSTACLE_KINDS = ("box", "cylinder")

Vec3 = tuple[float, float, float]


# --------------------------------------------------------------------------- dataclasses


@dataclass(frozen=True)
class SwarmSpec:
    agents: int
    formation: str = "square"
    spacing: float = 2.0  # m, between neighbouring slots (the paper's d_ij)
    offsets: tuple[Vec3, ...] | None = None  # m, explicit slots for formation = "offsets"
    columns: int | None = None  # grid columns (formation = "grid")
    comm_range: float = 6.0  # m
    safety_distance: float = 0.5  # m, minimum centre-to-centre distance kept
    start: str | tuple[Vec3, ...] = "random"
    start_box: tuple[Vec3, Vec3] = ((-4.0, -4.0, 1.0), (4.0, 4.0, 3.0))  # m, corners
    vehicle: str = "crazyflie"  # built-in vehicle name or MJCF path


@dataclass(frozen=True)
class LeaderSpec:
    id: int = 0
    switch_every: int = 0  # iterations between random switches; 0 = fixed leader


@dataclass(frozen=True)
class MissionSpec:
    kind: str = "formation"
    trajectory: str | None = None  # tracking only
    start: Vec3 | None = None  # m; tracking path start (default: the leader's start)
    end: Vec3 | None = None  # m; tracking path end
    amplitude: float = 1.0  # m, lateral amplitude of sawtooth / sinusoidal paths
    period: float = 10.0  # s, of sawtooth / sinusoidal paths
    goal: Vec3 | None = None  # m; goal / aggregation point, optional formation goal
    speed: float = 0.5  # m/s, of the tracking reference or of a goal-seeking leader
    tolerance: float = 0.1  # m, leader distance that counts as goal reached
    radius: float | None = None  # m, arrival: every agent within it of the leader's target


@dataclass(frozen=True)
class PlannerSpec:
    method: str = "consensus"
    dt: float = 0.1  # s per iteration
    step: float | None = None  # consensus gain / paper lambda (or p when adaptive)
    adaptive: bool = False  # paper: adaptive step (eq 19-21)
    adaptive_limit: float = 0.5  # bound on the exponent of eq 20
    saturation: float = 0.5  # m, paper: Newton terms shrink linearly within this (0 = eq 10)
    potential_unit: float | None = None  # m, paper: unit of the polynomial (default spacing)
    flatten: bool = True  # paper: impose the pattern's plane once the shape is nearly formed
    max_speed: float | None = None  # m/s; unbounded when unset, as in the paper
    min_altitude: float | None = None  # m, waypoints never lower (default safety_distance)
    feedforward: float = (
        0.5  # consensus: weight of the neighbours last steps (0 = off; 1 is unstable)
    )
    repulsion_range: float | None = None  # m, eps_r of eq 17 (default 2 x safety_distance)
    repulsion_gain: float = 0.05  # m^3, scale of eq 17
    repulsion_cr: float = 1.0  # m, C_r of eq 17
    repulsion_mu: float = 2.0  # mu of eq 17
    obstacle_range: float | None = None  # m, obstacle repulsion range (default repulsion_range)
    reshape: bool = True  # fly single file while obstacles are near (time-varying pattern)
    reshape_range: float = 3.0  # m, obstacle distance that triggers the single file
    reshape_hold: int = 10  # iterations clear of obstacles before the pattern is restored


@dataclass(frozen=True)
class Obstacle:
    kind: str
    center: Vec3  # m
    size: Vec3 | None = None  # m, full edge lengths (box)
    radius: float | None = None  # m (cylinder)
    height: float | None = None  # m (cylinder)
    name: str | None = None
    # False: an unmapped obstacle, which the physics (and the collision count)
    # sees but the planner does not.
    known: bool = True


@dataclass(frozen=True)
class PhysicsSpec:
    timestep: float | None = None  # s, physics step of the physical model (default: the MJCF's)


@dataclass(frozen=True)
class Blackout:
    start: int  # iteration at which every link goes down
    length: int  # iterations it lasts


@dataclass(frozen=True)
class WindSpec:
    force: Vec3 = (0.0, 0.0, 0.0)  # N, steady, on every vehicle
    gust_std: float = 0.0  # N, standard deviation of each gust component
    gust_time: float = 2.0  # s, correlation time of the gusts (Gauss-Markov)


@dataclass(frozen=True)
class MotorDegradation:
    agent: int
    motor: int  # index among the vehicle's rotor actuators (MJCF order)
    factor: float  # thrust scale, 0 (dead) to 1 (healthy)


@dataclass(frozen=True)
class FaultSpec:
    """Injected faults (see README, "Faults"); the defaults are a healthy swarm."""

    leader_loss_iteration: int | None = None
    link_drop_probability: float = 0.0  # each link, independently, per iteration
    blackout: tuple[Blackout, ...] = ()  # whole-swarm communication losses
    # Iterations over which the union of the communication graphs must be
    # connected (joint connectivity); a run where it is not says so.
    connectivity_horizon: int = 10
    position_noise: float = 0.0  # m, standard deviation per axis of measured positions
    velocity_noise: float = 0.0  # m/s, of measured velocities (physical model)
    measurement_delay: float = 0.0  # s, age of the measured positions and velocities
    wind: WindSpec = WindSpec()  # physical model
    motor_degradation: tuple[MotorDegradation, ...] = ()  # physical model


@dataclass(frozen=True)
class Scenario:
    name: str
    iterations: int
    swarm: SwarmSpec
    seed: int = 0
    description: str = ""
    leader: LeaderSpec = LeaderSpec()
    mission: MissionSpec = MissionSpec()
    planner: PlannerSpec = PlannerSpec()
    obstacles: tuple[Obstacle, ...] = ()
    physics: PhysicsSpec = PhysicsSpec()
    faults: FaultSpec = FaultSpec()
    source: str = ""  # where it was loaded from (not part of the physics)

    @property
    def agents(self) -> int:
        return self.swarm.agents

    def to_dict(self) -> dict[str, Any]:
        """The fully resolved scenario, JSON-ready (tuples become lists); mission
        keys its kind does not use are null, so the dict loads back."""
        out = _jsonable(dataclasses.asdict(self))
        mission = out["mission"]
        for key in _MISSION_KEY_USE:
            if not _mission_uses(mission, key):
                mission[key] = None
        return out

    def replace(self, **changes: Any) -> Scenario:
        return dataclasses.replace(self, **changes)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


# --------------------------------------------------------------------------- field parsers


class _Check:
    """Parses one raw TOML value; raises ValueError with a short reason."""

    def __init__(self, parse: Callable[[Any], Any], describe: str):
        self.parse = parse
        self.describe = describe


def _number(value: Any, *, integer: bool) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        kind = "an integer" if integer else "a number"
        raise ValueError(f"expected {kind}, got {_show(value)}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"must be finite, got {value}")
    if integer:
        if isinstance(value, float):
            if not value.is_integer():
                raise ValueError(f"expected an integer, got {value}")
            value = int(value)
        return int(value)
    return float(value)


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def integer(lo: int | None = None, hi: int | None = None) -> _Check:
    def parse(v):
        n = _number(v, integer=True)
        if lo is not None and n < lo:
            raise ValueError(f"must be >= {lo}, got {n}")
        if hi is not None and n > hi:
            raise ValueError(f"must be <= {hi}, got {n}")
        return n

    return _Check(parse, "integer")


def real(lo: float | None = None, hi: float | None = None, *, positive: bool = False) -> _Check:
    def parse(v):
        x = _number(v, integer=False)
        if positive and x <= 0:
            raise ValueError(f"must be > 0, got {x:g}")
        if lo is not None and x < lo:
            raise ValueError(f"must be >= {lo:g}, got {x:g}")
        if hi is not None and x > hi:
            raise ValueError(f"must be <= {hi:g}, got {x:g}")
        return x

    return _Check(parse, "number")


def boolean() -> _Check:
    def parse(v):
        if not isinstance(v, bool):
            raise ValueError(f"expected true or false, got {_show(v)}")
        return v

    return _Check(parse, "boolean")


def text() -> _Check:
    def parse(v):
        if not isinstance(v, str):
            raise ValueError(f"expected a string, got {_show(v)}")
        return v

    return _Check(parse, "string")


def choice(options: Iterable[str]) -> _Check:
    options = tuple(options)

    def parse(v):
        if not isinstance(v, str):
            raise ValueError(f"expected one of {', '.join(options)}, got {_show(v)}")
        if v not in options:
            hint = difflib.get_close_matches(v, options, n=1)
            extra = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise ValueError(f"{v!r} is not one of {', '.join(options)}{extra}")
        return v

    return _Check(parse, "choice")


def vec3(*, positive: bool = False, bound: float = 1e6) -> _Check:
    def parse(v):
        if not isinstance(v, (list, tuple)) or len(v) != 3:
            raise ValueError(f"expected 3 numbers [x, y, z], got {_show(v)}")
        out = tuple(_number(x, integer=False) for x in v)
        if positive and min(out) <= 0:
            raise ValueError(f"every component must be > 0, got {list(out)}")
        if max(abs(x) for x in out) > bound:
            raise ValueError(f"every component must be within +-{bound:g}, got {list(out)}")
        return out

    return _Check(parse, "vector")


def vec3_list() -> _Check:
    one = vec3()

    def parse(v):
        if not isinstance(v, (list, tuple)) or not v:
            raise ValueError(f"expected a list of [x, y, z] positions, got {_show(v)}")
        out = []
        for i, row in enumerate(v):
            try:
                out.append(one.parse(row))
            except ValueError as exc:
                raise ValueError(f"row {i}: {exc}") from None
        return tuple(out)

    return _Check(parse, "positions")


def start_value() -> _Check:
    rows = vec3_list()

    def parse(v):
        if isinstance(v, str):
            if v != "random":
                raise ValueError(f'expected "random" or a list of positions, got {v!r}')
            return v
        return rows.parse(v)

    return _Check(parse, "start")


def box_corners() -> _Check:
    one = vec3()

    def parse(v):
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            raise ValueError(
                f"expected [[x, y, z], [x, y, z]] (low and high corners), got {_show(v)}"
            )
        lo, hi = one.parse(v[0]), one.parse(v[1])
        if any(h <= lo_ for lo_, h in zip(lo, hi, strict=True)):
            raise ValueError(
                f"high corner {list(hi)} must exceed low corner {list(lo)} in x, y and z"
            )
        return (lo, hi)

    return _Check(parse, "box")


class _FieldError(ValueError):
    """A problem inside a nested table: `path` is appended to the field's name."""

    def __init__(self, path: str, message: str):
        super().__init__(message)
        self.path = path


def _sub_table(value: Any, fields: Mapping[str, _Check], cls: type, path: str = "") -> Any:
    """One nested table (e.g. [faults.wind]) parsed into `cls`."""
    if not isinstance(value, dict):
        raise _FieldError(path, f"expected a table, got {_show(value)}")
    out = {}
    for key, item in value.items():
        if key not in fields:
            hint = difflib.get_close_matches(key, list(fields), n=1)
            extra = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise _FieldError(f"{path}.{key}", f"unknown key{extra}")
        if item is None:
            continue
        try:
            out[key] = fields[key].parse(item)
        except ValueError as exc:
            raise _FieldError(f"{path}.{key}", str(exc)) from None
    try:
        return cls(**out)
    except TypeError:
        missing = [f.name for f in dataclasses.fields(cls) if f.name not in out]
        raise _FieldError(f"{path}.{missing[0]}", "missing (required)") from None


def nested_table(fields: Mapping[str, _Check], cls: type) -> _Check:
    return _Check(lambda v: _sub_table(v, fields, cls), "table")


def nested_tables(fields: Mapping[str, _Check], cls: type) -> _Check:
    """One table, or an array of tables (`[[faults.blackout]]`), as a tuple of `cls`."""

    def parse(v):
        if isinstance(v, dict):  # one table: named [0], as in the array it stands for
            return (_sub_table(v, fields, cls, "[0]"),)
        if not isinstance(v, (list, tuple)):
            raise ValueError(f"expected a table or an array of tables, got {_show(v)}")
        return tuple(_sub_table(item, fields, cls, f"[{i}]") for i, item in enumerate(v))

    return _Check(parse, "tables")


# Tables and their fields. Ranges reject the absurd, not the unusual.
TOP = {
    "name": text(),
    "description": text(),
    "seed": integer(0, 2**63 - 1),
    "iterations": integer(1, 10_000_000),
}
TABLES: dict[str, dict[str, _Check]] = {
    "swarm": {
        "agents": integer(2, MAX_AGENTS),
        "formation": choice(PATTERNS),
        "spacing": real(positive=True, hi=1e4),
        "offsets": vec3_list(),
        "columns": integer(1, 100_000),
        "comm_range": real(positive=True, hi=1e6),
        "safety_distance": real(positive=True, hi=1e4),
        "start": start_value(),
        "start_box": box_corners(),
        "vehicle": text(),
    },
    "leader": {"id": integer(0), "switch_every": integer(0, 10_000_000)},
    "mission": {
        "kind": choice(MISSIONS),
        "trajectory": choice(TRAJECTORIES),
        "start": vec3(),
        "end": vec3(),
        "amplitude": real(lo=0.0, hi=1e5),
        "period": real(positive=True, hi=1e7),
        "goal": vec3(),
        "speed": real(positive=True, hi=1e3),
        "tolerance": real(positive=True, hi=1e5),
        "radius": real(positive=True, hi=1e6),
    },
    "planner": {
        "method": choice(METHODS),
        "dt": real(positive=True, hi=100.0),
        "step": real(positive=True, hi=100.0),
        "adaptive": boolean(),
        "adaptive_limit": real(lo=0.0, hi=10.0),
        "saturation": real(lo=0.0, hi=1e4),
        "potential_unit": real(positive=True, hi=1e4),
        "flatten": boolean(),
        "max_speed": real(positive=True, hi=1e3),
        "min_altitude": real(lo=0.0, hi=1e5),
        "feedforward": real(lo=0.0, hi=1.0),
        "repulsion_range": real(positive=True, hi=1e4),
        "repulsion_gain": real(lo=0.0, hi=1e6),
        "repulsion_cr": real(positive=True, hi=1e4),
        "repulsion_mu": real(positive=True, hi=100.0),
        "obstacle_range": real(positive=True, hi=1e4),
        "reshape": boolean(),
        "reshape_range": real(positive=True, hi=1e4),
        "reshape_hold": integer(0, 1_000_000),
    },
    "physics": {"timestep": real(positive=True, hi=0.05)},
    "faults": {
        "leader_loss_iteration": integer(0),
        "link_drop_probability": real(lo=0.0, hi=1.0),
        "blackout": nested_tables({"start": integer(0), "length": integer(1)}, Blackout),
        "connectivity_horizon": integer(1, 1_000_000),
        "position_noise": real(lo=0.0, hi=100.0),
        "velocity_noise": real(lo=0.0, hi=100.0),
        "measurement_delay": real(lo=0.0, hi=60.0),
        "wind": nested_table(
            {
                "force": vec3(bound=1e3),  # N
                "gust_std": real(lo=0.0, hi=1e3),
                "gust_time": real(positive=True, hi=1e4),
            },
            WindSpec,
        ),
        "motor_degradation": nested_tables(
            {"agent": integer(0), "motor": integer(0), "factor": real(lo=0.0, hi=1.0)},
            MotorDegradation,
        ),
    },
}
OBSTACLE = {
    "kind": choice(OBSTACLE_KINDS),
    "name": text(),
    "center": vec3(),
    "size": vec3(positive=True),
    "radius": real(positive=True, hi=1e5),
    "height": real(positive=True, hi=1e5),
    "known": boolean(),
}


# --------------------------------------------------------------------------- loading


def builtin_scenarios() -> list[str]:
    """Names of the built-in scenarios."""
    return sorted(p.stem for p in scenarios_dir().glob("*.toml"))


def resolve_path(name_or_path: str | Path) -> Path:
    """The TOML file of a built-in name or a user path."""
    text_ = str(name_or_path)
    builtin = scenarios_dir() / f"{text_}.toml"
    if builtin.is_file():
        return builtin
    path = Path(text_).expanduser()
    if path.is_file():
        return path
    if path.exists():
        raise ScenarioError(f"{path}: not a file")
    names = builtin_scenarios()
    hint = difflib.get_close_matches(text_, names, n=1)
    extra = f" (did you mean {hint[0]!r}?)" if hint else ""
    raise ScenarioError(
        f"{text_}: no such scenario file or built-in scenario{extra}; built-ins: {', '.join(names)}"
    )


def read_toml(path: Path) -> dict[str, Any]:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read: {exc.strerror}") from None
    try:
        content = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    try:
        return tomllib.loads(content)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None


def load_scenario(
    name_or_path: str | Path,
    overrides: Mapping[str, Any] | Iterable[str] | None = None,
) -> Scenario:
    """Load, override and validate a scenario.

    `overrides` is a mapping {"swarm.agents": 6} or strings "swarm.agents=6"
    (the value is read as a TOML value, or as a plain string if it is not one).
    """
    raw, label = read_scenario(name_or_path)
    return build_scenario(raw, overrides, label)


def read_scenario(name_or_path: str | Path) -> tuple[dict[str, Any], str]:
    """The raw TOML table of a built-in name or a path, and the label its errors name."""
    path = resolve_path(name_or_path)
    raw = read_toml(path)
    # Absolute, so the same file gives the same resolved scenario however it is named.
    label = str(path.resolve()) if path.parent != scenarios_dir() else f"{path.stem} (built-in)"
    return raw, label


def build_scenario(
    raw: Mapping[str, Any],
    overrides: Mapping[str, Any] | Iterable[str] | None,
    label: str,
) -> Scenario:
    """Override and validate a raw scenario table (left as it was)."""
    raw = copy.deepcopy(dict(raw))
    apply_overrides(raw, parse_overrides(overrides), label)
    return from_dict(raw, source=label)


def parse_overrides(overrides: Mapping[str, Any] | Iterable[str] | None) -> dict[str, Any]:
    """{'swarm.agents': 6} from a mapping or from 'KEY=VALUE' strings."""
    if overrides is None:
        return {}
    if isinstance(overrides, Mapping):
        return dict(overrides)
    out: dict[str, Any] = {}
    for item in overrides:
        if "=" not in item:
            raise ScenarioError(f"--set {item}: expected KEY=VALUE, e.g. swarm.agents=6")
        key, value = item.split("=", 1)
        out[key.strip()] = parse_value(value.strip())
    return out


def parse_value(text_: str) -> Any:
    """A TOML value ('6', '2.5', 'true', '[1, 2, 3]', '"x"'), else the plain string."""
    try:
        return tomllib.loads(f"v = {text_}")["v"]
    except tomllib.TOMLDecodeError:
        return text_


def apply_overrides(raw: dict[str, Any], overrides: Mapping[str, Any], label: str) -> None:
    """Set dotted keys in the raw table, checking that each key exists."""
    for key, value in overrides.items():
        parts = key.split(".")
        if len(parts) == 1:
            _check_key(parts[0], TOP, label, "")
            raw[parts[0]] = value
        elif len(parts) == 2:
            table, field = parts
            if table not in TABLES:
                _unknown(table, TABLES, label, "", what="table")
            _check_key(field, TABLES[table], label, table)
            section = raw.setdefault(table, {})
            if not isinstance(section, dict):
                raise ScenarioError(f"{label}: {table}: expected a table")
            section[field] = value
        elif len(parts) == 3:
            # A key of a nested table: faults.wind.gust_std=0.01
            table, field, sub = parts
            if table not in TABLES:
                _unknown(table, TABLES, label, "", what="table")
            _check_key(field, TABLES[table], label, table)
            if TABLES[table][field].describe not in ("table", "tables"):
                raise ScenarioError(f"{label}: {table}.{field}: not a table")
            section = raw.setdefault(table, {})
            nested = section.setdefault(field, {}) if isinstance(section, dict) else None
            if not isinstance(nested, dict):
                raise ScenarioError(
                    f"{label}: {table}.{field}: an array of tables; set it whole, "
                    f"e.g. {table}.{field}=[{{...}}, {{...}}]"
                )
            nested[sub] = value
        else:
            raise ScenarioError(
                f"{label}: override {key!r}: expected KEY, TABLE.KEY or TABLE.KEY.SUBKEY"
            )


def _check_key(key: str, known: Mapping[str, Any], label: str, table: str) -> None:
    if key not in known:
        _unknown(key, known, label, table)


def _unknown(key: str, known: Iterable[str], label: str, table: str, what: str = "key") -> None:
    where = f"{table}.{key}" if table else key
    hint = difflib.get_close_matches(key, list(known), n=1)
    extra = f" (did you mean {hint[0]!r}?)" if hint else ""
    raise ScenarioError(f"{label}: {where}: unknown {what}{extra}")


def _parse_table(
    raw: Mapping[str, Any], fields: Mapping[str, _Check], label: str, table: str
) -> dict[str, Any]:
    out = {}
    for key, value in raw.items():
        if key not in fields:
            _unknown(key, fields, label, table)
        if value is None:  # unset, as in a resolved scenario's JSON
            continue
        try:
            out[key] = fields[key].parse(value)
        except ValueError as exc:
            where = (f"{table}.{key}" if table else key) + getattr(exc, "path", "")
            raise ScenarioError(f"{label}: {where}: {exc}") from None
    return out


def _fail(label: str, field: str, message: str) -> None:
    raise ScenarioError(f"{label}: {field}: {message}")


def from_dict(raw: Mapping[str, Any], *, source: str = "<dict>") -> Scenario:
    """Validate a raw scenario table into a `Scenario`."""
    label = source
    top_raw = {k: v for k, v in raw.items() if k not in TABLES and k != "obstacles"}
    for key in top_raw:
        if key not in TOP:
            _unknown(key, [*TOP, *TABLES, "obstacles"], label, "")
    top = _parse_table(top_raw, TOP, label, "")
    for key in ("name", "iterations"):
        if key not in top:
            _fail(label, key, "missing (required)")
    sections = {}
    for table, fields in TABLES.items():
        value = raw.get(table, {})
        if not isinstance(value, dict):
            _fail(label, table, f"expected a table [{table}], got {_show(value)}")
        sections[table] = _parse_table(value, fields, label, table)
    if "agents" not in sections["swarm"]:
        _fail(label, "swarm.agents", "missing (required)")

    obstacles_raw = raw.get("obstacles", [])
    if not isinstance(obstacles_raw, list):
        _fail(label, "obstacles", "expected [[obstacles]] tables")
    obstacles = []
    for i, item in enumerate(obstacles_raw):
        where = f"obstacles[{i}]"
        if not isinstance(item, dict):
            _fail(label, where, "expected a table")
        fields = _parse_table(item, OBSTACLE, label, where)
        obstacles.append(_obstacle(fields, label, where))

    _check_mission_keys(sections["mission"], label)
    swarm = SwarmSpec(**sections["swarm"])
    scenario = Scenario(
        name=top["name"],
        iterations=top["iterations"],
        seed=top.get("seed", 0),
        description=top.get("description", ""),
        swarm=swarm,
        leader=LeaderSpec(**sections["leader"]),
        mission=MissionSpec(**sections["mission"]),
        planner=PlannerSpec(**sections["planner"]),
        obstacles=tuple(obstacles),
        physics=PhysicsSpec(**sections["physics"]),
        faults=FaultSpec(**sections["faults"]),
        source=source,
    )
    _cross_check(scenario, label)
    return scenario


# Mission keys that only some kinds (or trajectories) use: set elsewhere they
# would be silently ignored, so they are rejected.
_MISSION_KEY_USE = {
    "trajectory": ("tracking",),
    "start": ("tracking",),
    "end": ("tracking",),
    "amplitude": ("sawtooth", "sinusoidal"),
    "period": ("sawtooth", "sinusoidal"),
    "goal": ("formation", "aggregation", "goal"),
}


def _mission_uses(mission: Mapping[str, Any], key: str) -> bool:
    kind = mission.get("kind") or MissionSpec.kind
    used = {kind, mission.get("trajectory")} if kind == "tracking" else {kind}
    return bool(used.intersection(_MISSION_KEY_USE[key]))


def _check_mission_keys(mission: dict[str, Any], label: str) -> None:
    for key, users in _MISSION_KEY_USE.items():
        if key in mission and not _mission_uses(mission, key):
            where = " or ".join(users)
            what = "trajectory" if users[0] in TRAJECTORIES else "mission.kind"
            _fail(label, f"mission.{key}", f"only used with {what} = {where}")


def _obstacle(fields: dict[str, Any], label: str, where: str) -> Obstacle:
    if "kind" not in fields:
        _fail(label, f"{where}.kind", f"missing (one of {', '.join(OBSTACLE_KINDS)})")
    if "center" not in fields:
        _fail(label, f"{where}.center", "missing (required)")
    needed = {"box": ("size",), "cylinder": ("radius", "height")}[fields["kind"]]
    unused = {"box": ("radius", "height"), "cylinder": ("size",)}[fields["kind"]]
    for key in needed:
        if key not in fields:
            _fail(label, f"{where}.{key}", f"missing (required for a {fields['kind']})")
    for key in unused:
        if key in fields:
            _fail(label, f"{where}.{key}", f"not used by a {fields['kind']}")
    return Obstacle(**fields)


def _cross_check(s: Scenario, label: str) -> None:
    """Checks that involve more than one field."""
    n = s.swarm.agents
    sw, ms, pl = s.swarm, s.mission, s.planner
    if s.leader.id >= n:
        _fail(label, "leader.id", f"must be < swarm.agents ({n}), got {s.leader.id}")
    if sw.formation == "offsets":
        if sw.offsets is None:
            _fail(label, "swarm.offsets", 'required when swarm.formation = "offsets"')
        if len(sw.offsets) != n:
            _fail(
                label, "swarm.offsets", f"expected {n} rows (one per agent), got {len(sw.offsets)}"
            )
    elif sw.offsets is not None:
        _fail(label, "swarm.offsets", 'only used with swarm.formation = "offsets"')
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
    if ms.kind == "tracking":
        if ms.trajectory is None:
            _fail(label, "mission.trajectory", 'required for mission.kind = "tracking"')
        if ms.end is None:
            _fail(label, "mission.end", 'required for mission.kind = "tracking"')
    for key in ("start", "end", "goal"):
        point = getattr(ms, key)
        if point is not None and point[2] <= 0.0:
            _fail(label, f"mission.{key}", f"z = {point[2]:g} m is not above the floor (z = 0)")
    if sw.columns is not None and sw.formation != "grid":
        _fail(label, "swarm.columns", 'only used with swarm.formation = "grid"')
    if pl.feedforward >= 1.0:
        _fail(
            label,
            "planner.feedforward",
            f"must be < 1 (at 1 the formation oscillates), got {pl.feedforward:g}",
        )
    if ms.kind in ("goal", "aggregation") and ms.goal is None:
        _fail(label, "mission.goal", f'required for mission.kind = "{ms.kind}"')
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
