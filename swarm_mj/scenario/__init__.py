"""Scenarios: the schema (`schema.py`: frozen dataclasses whose fields declare
their type, range, unit and doc), loading TOML files and overrides (`load.py`),
the cross-field checks (`checks.py`), the reference page (`reference.py`) and
the built-in scenario files (`builtins/`). Imports `planning` and `common` only."""

from swarm_mj.common.errors import ScenarioError
from swarm_mj.scenario.load import (
    apply_overrides,
    build_scenario,
    builtin_scenarios,
    from_dict,
    load_scenario,
    parse_overrides,
    parse_value,
    read_scenario,
    read_toml,
    resolve_path,
)
from swarm_mj.scenario.schema import (
    Blackout,
    FaultSpec,
    LeaderSpec,
    MissionSpec,
    MotorDegradation,
    Obstacle,
    PhysicsSpec,
    PlannerSpec,
    Scenario,
    SwarmSpec,
    WindSpec,
)

__all__ = [
    "Blackout",
    "FaultSpec",
    "LeaderSpec",
    "MissionSpec",
    "MotorDegradation",
    "Obstacle",
    "PhysicsSpec",
    "PlannerSpec",
    "Scenario",
    "ScenarioError",
    "SwarmSpec",
    "WindSpec",
    "apply_overrides",
    "build_scenario",
    "builtin_scenarios",
    "from_dict",
    "load_scenario",
    "parse_overrides",
    "parse_value",
    "read_scenario",
    "read_toml",
    "resolve_path",
]
