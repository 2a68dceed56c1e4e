"""The reference of every scenario field, read from the schema: its value type, unit, default,
allowed values and description (``docs/reference/scenario.md``, ``ioc-mujoco check --fields``).

The units and descriptions are the ``unit`` and ``doc`` entries of each field's metadata in
``schema`` and ``reference``; the allowed values come from the same metadata that validation
reads, so the page says what ``build`` accepts.
"""

from __future__ import annotations

from dataclasses import MISSING, Field, dataclass, fields
from typing import Any

from . import reference as ref
from . import schema

# (table, class), in the order of a scenario file
SECTIONS = (
    ("plant", schema.PlantSpec),
    ("identifier", schema.IdentifierSpec),
    ("control", schema.ControlSpec),
    ("sensor", schema.SensorSpec),
    ("disturbance", schema.DisturbanceSpec),
    ("chain", schema.ChainSpec),
    ("evaluation", schema.EvaluationSpec),
)
# schema._check_consistency and build, in words
ACROSS = (
    "`control.period` is a whole number of `plant.timestep`s; the Euler plant "
    '(`plant.kind = "euler"`) steps once per period, so there they are equal.',
    "`duration` is a whole number of control periods, and at most 2^53 of them (a step's time "
    "k T is exact in a double only up to there).",
    "`evaluation.window`'s start is before its end.",
    'Every `[[event]]` applies before the run ends, and needs `plant.kind = "mujoco"`.',
    "`[[reference]]` has one table per joint.",
    "A key the schema does not know is refused, naming the allowed ones.",
)
UNIT_NOTE = (
    "Units are SI (rad, rad/s, N m, s, kg); `1` marks a dimensionless number, and a blank unit "
    "a name, a table or a design matrix without one unit. Where a joint slides rather than "
    "turns, rad reads m and N m reads N. Two units separated by a comma belong to a joint's two "
    "neurons (position, speed)."
)


@dataclass(frozen=True)
class FieldDoc:
    """One row of the page: a field by its dotted path, as ``--set`` takes it."""

    path: str
    value: str
    unit: str
    default: str
    allowed: str
    doc: str


def _value(f: Field) -> str:
    meta = f.metadata
    if "strings" in meta:
        return "array of strings" if meta["strings"] == 1 else "array of [string, string]"
    if "shape" in meta:
        dims = " × ".join(str(d) for d in meta["shape"])
        numbers = f"{dims} numbers" if len(meta["shape"]) == 1 else f"{dims} array"
        return f"a number, or {numbers}" if meta.get("broadcast") else numbers
    return {"str": "string", "int": "integer", "float": "number", "dict": "table"}.get(
        f.type, f.type
    )


def _toml(value: Any) -> str:
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{}" if not value else repr(value)
    return repr(value)


def _default(f: Field) -> str:
    if f.default is not MISSING:
        return f"`{_toml(f.default)}`"
    if f.default_factory is not MISSING:
        return f"`{_toml(f.default_factory())}`"
    return "required"


def _allowed(f: Field) -> str:
    meta, out = f.metadata, []
    if "choices" in meta:
        out.append("one of " + ", ".join(f"`{c}`" for c in meta["choices"]))
        if meta.get("or_class"):
            out.append('or a class `"package.module:Class"` or `"file.py:Class"`')
    if meta.get("positive"):
        out.append("> 0")
    if meta.get("nonnegative"):
        out.append("≥ 0")
    if meta.get("unit_interval"):
        out.append("in [0, 1]")
    if meta.get("pd"):
        out.append("each matrix symmetric positive definite")
    if meta.get("nonsingular"):
        out.append("each matrix nonsingular")
    if "strings" in meta:
        out.append("non-empty strings")
    if f.type == "float" or "shape" in meta:
        out.append("inf allowed" if meta.get("allow_inf") else "finite")
    return "; ".join(out)


def _row(path: str, f: Field) -> FieldDoc:
    return FieldDoc(
        path,
        _value(f),
        f.metadata.get("unit", ""),
        _default(f),
        _allowed(f),
        f.metadata.get("doc", ""),
    )


def top_level() -> list[FieldDoc]:
    """The scenario's own fields, its tables and arrays of tables left out."""
    skip = {*dict(SECTIONS), "reference", "event", "source"}
    return [_row(f.name, f) for f in fields(schema.Scenario) if f.name not in skip]


def section(name: str) -> list[FieldDoc]:
    """The fields of one table, e.g. ``section("plant")``."""
    return [_row(f"{name}.{f.name}", f) for f in fields(dict(SECTIONS)[name])]


def events() -> list[FieldDoc]:
    return [_row(f"event.i.{f.name}", f) for f in fields(schema.EventSpec)]


def references() -> list[tuple[str, FieldDoc]]:
    """(shape kind, row) for each parameter of each reference shape."""
    out = []
    for kind, cls in ref.SHAPES.items():
        for f in fields(cls):
            row = _row(f"reference.j.{f.name}", f)
            allowed = "> 0; finite" if (kind, f.name) == ("smooth_step", "duration") else "finite"
            out.append(
                (kind, FieldDoc(row.path, "number", row.unit, row.default, allowed, row.doc))
            )
    return out


def _sentence(text: str) -> str:
    return text[:1].upper() + text[1:] + "."


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _table(rows: list[FieldDoc]) -> list[str]:
    out = [
        "| field | value | unit | default | allowed | what it is |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        cells = (f"`{r.path}`", r.value, r.unit, r.default, r.allowed, r.doc)
        out.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return out


def markdown() -> str:
    """The whole reference page, as committed in docs/reference/scenario.md."""
    docs = {f.name: f.metadata.get("doc", "") for f in fields(schema.Scenario)}
    lines = [
        "# Scenario fields",
        "",
        "<!-- Generated from src/ioc_mujoco/scenario/schema.py by `ioc-mujoco check --fields`;"
        " edit the schema, not this page. -->",
        "",
        "A scenario is a TOML file, a shipped name (`src/ioc_mujoco/scenarios/`) or a run's MCAP "
        "log; a file may name a `base` scenario and give only what differs. Every field is "
        "validated, and an error names the field by its path. A field's path is what `--set` "
        "takes: `--set plant.payload_mass=0.5`, `--set reference.1.omega=0.5` (j is a joint's "
        "index from 0, i an event's). N is the number of joints, the length of "
        '`plant.initial_q`; a value of "a number, or N numbers" takes one number for every '
        "joint.",
        "",
        UNIT_NOTE,
        "",
        "The page is generated from the schema, and a test checks that it is current. After a "
        "change to the schema:",
        "",
        "```text",
        "ioc-mujoco check --fields > docs/reference/scenario.md",
        "```",
        "",
        "## Top level",
        "",
        *_table(top_level()),
    ]
    for name, cls in SECTIONS:
        optional = all(f.default is not MISSING for f in fields(cls))
        note = " Optional: every field has a default." if optional else ""
        lines += ["", f"## `[{name}]`", "", f"{_sentence(docs[name])}{note}", ""]
        lines += _table(section(name))
    lines += ["", "## `[[reference]]`", "", _sentence(docs["reference"]), ""]
    lines += [
        "Each table has a `kind`, one of " + ", ".join(f"`{k}`" for k in ref.SHAPES) + ", and "
        "that shape's fields:",
        "",
    ]
    for kind, cls in ref.SHAPES.items():
        doc = " ".join((cls.__doc__ or "").split()).replace("``", "`")
        lines += [f"- `{kind}`: {doc}"]
    lines += [
        "",
        "| kind | field | unit | default | allowed | what it is |",
        "|---|---|---|---|---|---|",
    ]
    for kind, r in references():
        cells = (f"`{kind}`", f"`{r.path}`", r.unit, r.default, r.allowed, r.doc)
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    lines += ["", "## `[[event]]`", "", _sentence(docs["event"]), ""]
    lines += _table(events())
    lines += ["", "## Checks across fields", ""]
    lines += [f"- {text}" for text in ACROSS]
    return "\n".join(lines) + "\n"
