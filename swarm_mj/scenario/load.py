"""Scenarios from TOML files: reading, dotted overrides, and validation derived
from the declarations in `schema.py`.

A scenario is a built-in name (`swarm-mj list`) or a path to a TOML file.
Dotted overrides (`swarm.agents=6`) are applied to the raw table before
validation, the same way from the CLI (`--set`) and from Python.
Every problem raises `ScenarioError` with one line naming the file, the field
and what is wrong.
"""

from __future__ import annotations

import copy
import dataclasses
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from swarm_mj.common.errors import ScenarioError
from swarm_mj.common.paths import scenarios_dir
from swarm_mj.scenario.checks import check_scenario
from swarm_mj.scenario.schema import (
    REQUIRED,
    Scenario,
    Spec,
    default_of,
    did_you_mean,
    show_value,
    specs,
    used,
)
from swarm_mj.scenario.vehicle_size import default_safety_distance, vehicle_radius

# --------------------------------------------------------------------------- files


def builtin_scenarios() -> list[str]:
    """Names of the built-in scenarios."""
    return sorted(p.stem for p in scenarios_dir().glob("*.toml"))


def resolve_path(name_or_path: str | Path) -> Path:
    """The TOML file of a built-in name or a user path."""
    text = str(name_or_path)
    builtin = scenarios_dir() / f"{text}.toml"
    if builtin.is_file():
        return builtin
    path = Path(text).expanduser()
    if path.is_file():
        return path
    if path.exists():
        raise ScenarioError(f"{path}: not a file")
    names = builtin_scenarios()
    raise ScenarioError(
        f"{text}: no such scenario file or built-in scenario{did_you_mean(text, names)}; "
        f"built-ins: {', '.join(names)}"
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


# --------------------------------------------------------------------------- overrides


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


def parse_value(text: str) -> Any:
    """A TOML value ('6', '2.5', 'true', '[1, 2, 3]', '"x"'), else the plain string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _fields(cls: type) -> dict[str, Spec]:
    return {f.name: spec for f, spec in specs(cls)}


def apply_overrides(raw: dict[str, Any], overrides: Mapping[str, Any], label: str) -> None:
    """Set dotted keys in the raw table, checking that each key exists: KEY (a
    top-level value), TABLE.KEY, or TABLE.KEY.SUBKEY (a key of a nested table)."""
    top = _fields(Scenario)
    scalars = [k for k, s in top.items() if s.kind not in ("table", "tables")]
    tables = {k: _fields(s.table) for k, s in top.items() if s.kind == "table"}
    for key, value in overrides.items():
        parts = key.split(".")
        if len(parts) == 1:
            _check_key(parts[0], scalars, label, "")
            raw[parts[0]] = value
            continue
        if len(parts) > 3:
            raise ScenarioError(
                f"{label}: override {key!r}: expected KEY, TABLE.KEY or TABLE.KEY.SUBKEY"
            )
        name, field = parts[:2]
        if name not in tables:
            _unknown(name, tables, label, "", what="table")
        _check_key(field, tables[name], label, name)
        section = raw.setdefault(name, {})
        if not isinstance(section, dict):
            raise ScenarioError(f"{label}: {name}: expected a table")
        if len(parts) == 2:
            section[field] = value
            continue
        # A key of a nested table: faults.wind.gust_std=0.01
        if tables[name][field].kind not in ("table", "tables", "params"):
            raise ScenarioError(f"{label}: {name}.{field}: not a table")
        nested = section.setdefault(field, {})
        if not isinstance(nested, dict):
            raise ScenarioError(
                f"{label}: {name}.{field}: an array of tables; set it whole, "
                f"e.g. {name}.{field}=[{{...}}, {{...}}]"
            )
        nested[parts[2]] = value


def _check_key(key: str, known: Iterable[str], label: str, table: str) -> None:
    if key not in known:
        _unknown(key, known, label, table)


def _unknown(key: str, known: Iterable[str], label: str, table: str, what: str = "key") -> None:
    where = f"{table}.{key}" if table else key
    raise ScenarioError(f"{label}: {where}: unknown {what}{did_you_mean(key, known)}")


# --------------------------------------------------------------------------- validation


def _fail(label: str, where: str, message: str) -> None:
    raise ScenarioError(f"{label}: {where}: {message}")


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def parse_table(cls: type, raw: Mapping[str, Any], label: str, path: str = "") -> Any:
    """One table (`path` names it in messages; "" is the file's top level) checked
    against the declarations of `cls` and built into it.

    Unknown keys first; then the values (null is unset, as in a resolved
    scenario's JSON), nested tables last in the order declared; then the missing
    required keys, and the keys that the other values make required or unused."""
    fields = _fields(cls)
    for key in raw:
        if key not in fields:
            _unknown(key, fields, label, path)
    values: dict[str, Any] = {}
    nested = [k for k, s in fields.items() if s.kind in ("table", "tables")]
    for key, value in raw.items():
        if value is not None and key not in nested:
            values[key] = _parse_value(fields[key], value, label, _join(path, key))
    for f, spec in specs(cls):
        required = f.default is REQUIRED and f.default_factory is REQUIRED
        if required and f.name not in values and f.name not in nested:
            what = f"one of {', '.join(spec.choices)}" if spec.choices else "required"
            _fail(label, _join(path, f.name), f"missing ({what})")
    for key in nested:
        value = raw.get(key)
        if value is not None or fields[key].kind == "table":
            value = {} if value is None else value
            values[key] = _parse_value(fields[key], value, label, _join(path, key))
    _check_conditions(cls, values, label, path)
    return cls(**values)


def _parse_value(spec: Spec, value: Any, label: str, where: str) -> Any:
    if spec.kind == "table":
        if not isinstance(value, dict):
            _fail(label, where, f"expected a table [{where}], got {show_value(value)}")
        return parse_table(spec.table, value, label, where)
    if spec.kind == "tables":
        if isinstance(value, dict) and spec.lone:  # one table: named [0], as in the array
            value = [value]
        if not isinstance(value, (list, tuple)):
            if spec.lone:
                _fail(
                    label, where, f"expected a table or an array of tables, got {show_value(value)}"
                )
            _fail(label, where, f"expected [[{where}]] tables")
        out = []
        for i, item in enumerate(value):
            if not isinstance(item, dict):
                _fail(label, f"{where}[{i}]", f"expected a table, got {show_value(item)}")
            out.append(parse_table(spec.table, item, label, f"{where}[{i}]"))
        return tuple(out)
    try:
        return spec.parse(value)
    except ValueError as exc:
        raise ScenarioError(f"{label}: {where}: {exc}") from None


def _check_conditions(cls: type, values: Mapping[str, Any], label: str, path: str) -> None:
    """Keys required by another's value (`Spec.required_for`), then keys set where
    another's value leaves them unused (`Spec.when`): they would be ignored."""
    for f, spec in specs(cls):
        if spec.required_for and f.name not in values:
            other = spec.when[0]
            value = values[other] if other in values else default_of(cls, other)
            if value in spec.required_for and used(cls, other, values):
                _fail(
                    label,
                    _join(path, f.name),
                    f"missing (required when {_join(path, other)} = {_quoted([value])})",
                )
    for f, spec in specs(cls):
        if spec.when is not None and f.name in values and not used(cls, f.name, values):
            other, allowed = spec.when
            _fail(
                label,
                _join(path, f.name),
                f"only used with {_join(path, other)} = {_quoted(allowed)}",
            )


def _quoted(values: Iterable[str]) -> str:
    return " or ".join(f'"{v}"' for v in values)


def from_dict(raw: Mapping[str, Any], *, source: str = "<dict>", imports: bool = True) -> Scenario:
    """Validate a raw scenario table into a `Scenario`. `imports`: import a user's
    planner class to check it (False for a saved run: see `check_scenario`)."""
    scenario = parse_table(Scenario, raw, source)
    scenario = scenario.replace(source=source)
    swarm = raw.get("swarm") or {}
    if swarm.get("safety_distance") is None:  # unset: scaled to the vehicle
        radius = vehicle_radius(scenario.swarm.vehicle, source)
        safety = default_safety_distance(radius)
        swarm = dataclasses.replace(scenario.swarm, safety_distance=safety)
        scenario = scenario.replace(swarm=swarm)
    check_scenario(scenario, source, imports=imports)
    return scenario
