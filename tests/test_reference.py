"""`hydroftc schema` and docs/scenario-reference.md: one generator, every field described."""

import json
from pathlib import Path

from typer.testing import CliRunner

from hydroftc.cli import app
from hydroftc.reference import scenario_reference, scenario_schema

DOC = Path(__file__).resolve().parents[1] / "docs" / "scenario-reference.md"


def test_docs_reference_is_the_generated_one():
    """docs/scenario-reference.md is what `scenario_reference` generates now (regenerate
    it with `hydroftc schema > docs/scenario-reference.md` after changing a field)."""
    assert DOC.read_text() == scenario_reference() + "\n"


def test_cli_schema_prints_the_reference():
    res = CliRunner().invoke(app, ["schema"])
    assert res.exit_code == 0
    assert res.output == scenario_reference() + "\n"
    res = CliRunner().invoke(app, ["schema", "--json"])
    assert json.loads(res.output) == json.loads(json.dumps(scenario_schema()))


def test_every_field_is_described_and_listed():
    """Every property of every section of the schema has a description, and appears in
    the reference as a table row of its section."""
    schema = scenario_schema()
    text = scenario_reference()
    sections = {"Scenario": schema, **schema["$defs"]}
    for name, s in sections.items():
        assert f"## {name}\n" in text, name
        body = text.split(f"## {name}\n", 1)[1].split("\n## ", 1)[0]
        for key, prop in s.get("properties", {}).items():
            assert prop.get("description"), f"{name}.{key} has no description"
            assert f"| `{key}` |" in body, f"{name}.{key} missing from the reference"


def test_reference_states_units_and_equations():
    """Spot checks of content taken from the field descriptions and constraints."""
    text = scenario_reference()
    assert "| `lambda` |" in text and "(27); per joint" in text
    assert "| `stiffness_N_per_m` | float (>= 0) | `0.0` | K_e, N/m, (1) |" in text
    assert "| `joint` | string \\| none | none |" in text
