"""The scenario reference, generated from the pydantic JSON schema of `Scenario`.

`scenario_reference` renders ``Scenario.model_json_schema()`` as Markdown: one table per
section (every field, its type and constraints, default, and its description with units
and the paper's equation numbers, from ``Field(description=...)``). ``hydroftc schema``
prints it and ``docs/scenario-reference.md`` is this text (``tests/test_reference.py``
compares them); regenerate the file with ``hydroftc schema > docs/scenario-reference.md``.
"""

from __future__ import annotations

import json
import math

__all__ = ["scenario_reference", "scenario_schema"]


def scenario_schema() -> dict:
    """The JSON schema of a scenario file (TOML keys: aliases, e.g. ``lambda``)."""
    from .scenario import Scenario

    return Scenario.model_json_schema(by_alias=True)


def _num(v) -> str:
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return json.dumps(v)


def _bounds(s: dict) -> str:
    out = []
    for key, sym in (("exclusiveMinimum", ">"), ("minimum", ">="), ("exclusiveMaximum", "<"),
                     ("maximum", "<=")):
        if key in s:
            out.append(f"{sym} {_num(s[key])}")
    if "minItems" in s and s.get("type") == "array" and "prefixItems" not in s:
        out.append(f"{s['minItems']}+ items")
    return f" ({', '.join(out)})" if out else ""


def _ref_name(ref: str) -> str:
    return ref.rsplit("/", 1)[-1]


def _type(s: dict) -> str:
    if "$ref" in s:
        name = _ref_name(s["$ref"])
        return f"[{name}](#{name.lower()})"
    for key in ("anyOf", "oneOf"):
        if key in s:
            parts = [p for p in s[key] if p.get("type") != "null"]
            text = " \\| ".join(_type(p) for p in parts)
            return text + (" \\| none" if len(parts) < len(s[key]) else "")
    if "enum" in s:
        return " \\| ".join(f"`{_num(v)}`" for v in s["enum"])
    if "const" in s:
        return f"`{_num(s['const'])}`"
    t = s.get("type")
    if t == "array":
        if "prefixItems" in s:
            return "[" + ", ".join(_type(p) for p in s["prefixItems"]) + "]"
        return f"list of {_type(s.get('items', {}))}" + _bounds(s)
    if t == "object":
        return f"table of {_type(s.get('additionalProperties', {}))}"
    name = {"number": "float", "integer": "int", "string": "string", "boolean": "bool"}.get(t, "any")
    return name + _bounds(s)


def _default(s: dict, required: bool) -> str:
    if required:
        return "required"
    if "default" not in s:
        return ""
    d = s["default"]
    if d is None:
        return "none"
    if isinstance(d, dict | list):
        text = json.dumps(d, separators=(", ", ": "))
        return f"`{text}`" if len(text) <= 40 else "(see the section)"
    return f"`{_num(d)}`"


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def _refs(s) -> list[str]:
    """Names of the definitions a (sub)schema refers to, in order."""
    out: list[str] = []
    if isinstance(s, dict):
        if "$ref" in s:
            out.append(_ref_name(s["$ref"]))
        for v in s.values():
            out.extend(_refs(v))
    elif isinstance(s, list):
        for v in s:
            out.extend(_refs(v))
    return out


def scenario_reference() -> str:
    """The Markdown reference of every scenario field (`hydroftc schema`)."""
    schema = scenario_schema()
    defs = schema.get("$defs", {})
    lines = [
        "# Scenario reference",
        "",
        "Generated from the pydantic JSON schema of `hydroftc.scenario.Scenario` by "
        "`hydroftc schema` (`hydroftc.reference.scenario_reference`); do not edit by hand: "
        "`hydroftc schema > docs/scenario-reference.md`. Units are in the field names "
        "(`_s`, `_deg`, `_m`, `_N`, `_Pa`) or in the description; numbers in parentheses "
        "are the paper's equations. A per-joint gain is one number for every joint or a "
        "list with one number per active joint (in the arm's joint order; index 0 is the "
        "first active joint). Unknown keys are refused.",
        "",
    ]
    sections = [("Scenario", schema)]
    seen = {"Scenario"}
    k = 0
    while k < len(sections):
        name, s = sections[k]
        k += 1
        lines.append(f"## {name}")
        lines.append("")
        doc = s.get("description", "")
        if doc:
            lines.append(" ".join(doc.split("\n\n")[0].split()))
            lines.append("")
        lines.append("| key | type | default | description |")
        lines.append("|---|---|---|---|")
        required = set(s.get("required", []))
        for key, prop in s.get("properties", {}).items():
            lines.append(f"| `{key}` | {_type(prop)} | {_default(prop, key in required)} | "
                         f"{_cell(prop.get('description', ''))} |")
            for ref in _refs(prop):
                if ref not in seen:
                    seen.add(ref)
                    sections.append((ref, defs[ref]))
        lines.append("")
    return "\n".join(lines)
