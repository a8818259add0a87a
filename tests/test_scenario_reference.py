"""The scenario schema is declared once (swarm_mj/scenario/schema.py): every
field documents itself, docs/scenario.md is what the declarations generate, and
`swarm-mj show --annotated` prints TOML that loads back to the same scenario."""

import dataclasses
import tomllib
from pathlib import Path

import pytest

from swarm_mj.scenario import Scenario, builtin_scenarios, from_dict, load_scenario
from swarm_mj.scenario.reference import COMMAND, annotated, markdown
from swarm_mj.scenario.schema import SCHEMA, specs

ROOT = Path(__file__).resolve().parents[1]


def test_docs_scenario_md_is_what_the_schema_generates():
    page = ROOT / "docs" / "scenario.md"
    assert page.is_file(), f"docs/scenario.md is missing; generate it with: {COMMAND}"
    assert page.read_text() == markdown(), (
        f"docs/scenario.md is stale (the schema changed); regenerate it with: {COMMAND}"
    )


def _tables(cls=Scenario):
    yield cls
    for _, spec in specs(cls):
        if spec.table is not None:
            yield from _tables(spec.table)


def test_every_field_is_declared_with_a_doc_and_a_known_kind():
    for cls in _tables():
        for f in dataclasses.fields(cls):
            if cls is Scenario and f.name == "source":
                assert SCHEMA not in f.metadata  # not input
                continue
            spec = f.metadata[SCHEMA]
            assert spec.doc, f"{cls.__name__}.{f.name} has no doc"
            assert spec.type_text(), f"{cls.__name__}.{f.name}"
            if spec.when is not None:
                assert spec.when[0] in {g.name for g in dataclasses.fields(cls)}
                assert set(spec.required_for) <= set(spec.when[1])


def test_every_table_and_field_is_on_the_page():
    page = markdown()
    for cls in _tables():
        for f, _ in specs(cls):
            assert f"| `{f.name}` |" in page
    for header in ("## [swarm]", "## [[obstacles]]", "## [faults.wind]", "## [[faults.blackout]]"):
        assert header in page


FAULTY = {
    "obstacles": [
        {"kind": "box", "center": [0, 0, 1], "size": [1, 1, 1], "name": "b"},
        {"kind": "cylinder", "center": [5, 5, 1], "radius": 0.5, "height": 2, "known": False},
    ],
    "faults.blackout": [{"start": 3, "length": 2}],
    "faults.wind.gust_std": 0.01,
    "faults.motor_degradation": [{"agent": 1, "motor": 2, "factor": 0.5}],
}


@pytest.mark.parametrize("name", builtin_scenarios())
def test_annotated_toml_loads_back_to_the_same_scenario(name):
    scenarios = [load_scenario(name)]
    raw = tomllib.loads(annotated(scenarios[0]))
    raw["obstacles"] = FAULTY["obstacles"]
    overrides = {k: v for k, v in FAULTY.items() if k != "obstacles"}
    scenarios.append(load_scenario(name, overrides).replace(obstacles=from_dict(raw).obstacles))
    for s in scenarios:
        again = from_dict(tomllib.loads(annotated(s)), source=s.source)
        assert again == s
        assert again.to_dict() == s.to_dict()


def test_annotated_toml_carries_units_and_docs():
    text = annotated(load_scenario("tracking-sinusoidal"))
    assert "spacing = 2.0  # [m] between neighbouring slots" in text
    assert "# goal = (unset)" in text  # not used by tracking
    assert "\n[faults.wind]\n" in text
