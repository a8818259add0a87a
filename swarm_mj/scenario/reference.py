"""The scenario reference, from the declarations in `schema.py`: the markdown page
docs/scenario.md, and a resolved scenario as TOML with each field's unit and doc
(`swarm-mj show --annotated`).

Regenerate the page with:

    python -m swarm_mj.scenario.reference > docs/scenario.md
"""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

from swarm_mj.scenario.schema import REQUIRED, Scenario, Spec, specs, used

COMMAND = "python -m swarm_mj.scenario.reference > docs/scenario.md"


# --------------------------------------------------------------------------- the page


def _tables() -> list[tuple[str, type, Spec | None]]:
    """(TOML header, dataclass, its Spec) of every table, in reading order."""
    out: list[tuple[str, type, Spec | None]] = [("(top level)", Scenario, None)]

    def walk(cls: type, path: str) -> None:
        for f, spec in specs(cls):
            if spec.kind in ("table", "tables"):
                where = f"{path}.{f.name}" if path else f.name
                header = f"[{where}]" if spec.kind == "table" else f"[[{where}]]"
                out.append((header, spec.table, spec))
                walk(spec.table, where)

    walk(Scenario, "")
    return out


def _default_text(f: dataclasses.Field) -> str:
    if f.default is REQUIRED and f.default_factory is not REQUIRED:
        return f"`{_toml(f.default_factory())}`"
    if f.default is REQUIRED:
        return "required"
    if f.default is None:
        return "unset"
    if dataclasses.is_dataclass(f.default):
        return "its defaults"
    return f"`{_toml(f.default)}`"


def _doc_text(spec: Spec) -> str:
    doc = spec.doc
    if spec.when is not None:
        other, values = spec.when
        if tuple(spec.required_for) == tuple(values):
            doc += f"; used, and required, with {other} = {_quoted(values)}"
        else:
            doc += f"; only used with {other} = {_quoted(values)}"
            if spec.required_for:
                doc += f", required with {other} = {_quoted(spec.required_for)}"
    return doc.replace("|", "\\|")


def _quoted(values: Any) -> str:
    return " or ".join(f'"{v}"' for v in values)


def markdown() -> str:
    """docs/scenario.md: every table and field, with type, default, range, unit and doc."""
    lines = [
        "# Scenario reference",
        "",
        "<!-- Generated from swarm_mj/scenario/schema.py; do not edit. Regenerate with:",
        f"     {COMMAND} -->",
        "",
        "A scenario is a TOML file (or a built-in name, `swarm-mj list`). Every key",
        "can be overridden with `--set TABLE.KEY=VALUE` (`--set faults.wind.gust_std=0.01`",
        "for a nested table). `swarm-mj show NAME` prints a scenario fully resolved",
        "(`--annotated`: as TOML with each field's unit and doc). Ranges reject the",
        "absurd, not the unusual; checks that involve more than one field (e.g.",
        "`leader.id < swarm.agents`, a formation that stays one communication graph)",
        "are listed in swarm_mj/scenario/checks.py.",
        "",
    ]
    for header, cls, spec in _tables():
        lines.append(f"## {header}")
        lines.append("")
        intro = cls.__doc__.strip().replace("\n", " ") if cls.__doc__ else ""
        if spec is not None and spec.lone:
            intro += " A lone table stands for an array of one."
        if intro:
            lines += [" ".join(intro.split()), ""]
        lines.append("| key | type | default | range or choices | unit | doc |")
        lines.append("|---|---|---|---|---|---|")
        for f, s in specs(cls):
            lines.append(
                f"| `{f.name}` | {s.type_text()} | {_default_text(f)} | {s.range_text()} "
                f"| {s.unit} | {_doc_text(s)} |"
            )
        lines.append("")
    return "\n".join(lines)


# --------------------------------------------------------------------------- annotated TOML


def _toml(value: Any) -> str:
    """A TOML value (no tables) of a resolved scenario's field."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("nan" if value != value else "inf")
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):  # an inline table (planner.params)
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"no TOML for {value!r}")


def _comment(spec: Spec) -> str:
    unit = f"[{spec.unit}] " if spec.unit else ""
    return f"  # {unit}{spec.doc}"


def annotated(scenario: Scenario) -> str:
    """The resolved scenario as TOML that loads back, each field with its unit and
    doc as a comment; unset fields and fields not used are commented out."""
    out = [f"# {scenario.source}"] if scenario.source else []
    _annotate(out, scenario, "", array=False)
    out += generated_lines(scenario)
    return "\n".join(out).strip() + "\n"


def generated_obstacles(scenario: Scenario) -> list[dict[str, Any]]:
    """The obstacles of `obstacle_fields` as resolved tables (what `show` prints)."""
    return [o.to_dict() for o in scenario.all_obstacles[len(scenario.obstacles) :]]


def generated_lines(scenario: Scenario) -> list[str]:
    """`generated_obstacles` as commented TOML: they are shown, and the file
    still loads back (the fields regenerate them)."""
    made = generated_obstacles(scenario)
    if not made:
        return []
    out = ["", f"# The {len(made)} obstacles of obstacle_fields (seed {scenario.seed}):"]
    for o in made:
        keys = ", ".join(f"{k} = {_toml(v)}" for k, v in o.items() if v is not None)
        out.append(f"# [[obstacles]] {keys}")
    return out


def _annotate(out: list[str], table: Any, path: str, *, array: bool) -> None:
    cls = type(table)
    values = {f.name: getattr(table, f.name) for f in dataclasses.fields(cls)}
    nested = []
    if path:
        out += ["", f"[[{path}]]" if array else f"[{path}]"]
    for f, spec in specs(cls):
        value = values[f.name]
        if spec.kind in ("table", "tables"):
            nested.append((f.name, spec, value))
            continue
        if value is None or not used(cls, f.name, values):
            out.append(f"# {f.name} = (unset){_comment(spec)}")
        else:
            out.append(f"{f.name} = {_toml(value)}{_comment(spec)}")
    for name, spec, value in nested:
        where = f"{path}.{name}" if path else name
        if spec.kind == "table":
            _annotate(out, value, where, array=False)
        elif not value:
            out += ["", f"# {where} = []  # {spec.doc}"]
        else:
            for item in value:
                _annotate(out, item, where, array=True)


if __name__ == "__main__":
    print(markdown(), end="")
