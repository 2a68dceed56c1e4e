"""The generated reference pages are current: docs/reference/scenario.md is what the schema
gives, docs/reference/api.md what the code's signatures and docstrings give."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

from ioc_mujoco.scenario import field_docs, reference, schema

ROOT = Path(__file__).resolve().parents[1]
PAGES = ROOT / "docs" / "reference"


def test_the_scenario_page_is_generated_from_the_schema() -> None:
    page = (PAGES / "scenario.md").read_text()
    assert page == field_docs.markdown(), (
        "docs/reference/scenario.md is stale: "
        "ioc-mujoco check --fields > docs/reference/scenario.md"
    )


def test_check_fields_prints_the_page() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "ioc_mujoco", "check", "--fields"], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout == (PAGES / "scenario.md").read_text()


def test_the_api_page_is_generated_from_the_code() -> None:
    pytest.importorskip("gymnasium")
    from ioc_mujoco.tools import api_reference

    page = (PAGES / "api.md").read_text()
    assert page == api_reference.markdown(), (
        "docs/reference/api.md is stale: "
        "python -m ioc_mujoco.tools.api_reference > docs/reference/api.md"
    )


SECTIONS = [schema.Scenario, *(cls for _, cls in field_docs.SECTIONS), schema.EventSpec]


@pytest.mark.parametrize("cls", [*SECTIONS, *reference.SHAPES.values()], ids=lambda c: c.__name__)
def test_every_field_has_a_unit_and_a_description(cls) -> None:
    for f in dataclasses.fields(cls):
        if f.name == "source" or f.type.endswith("Spec") or f.name in ("reference", "event"):
            continue  # internal, or a table whose own fields carry them
        assert "unit" in f.metadata and f.metadata.get("doc"), f"{cls.__name__}.{f.name}"


def test_the_page_lists_every_field() -> None:
    rows = {r.path for r in field_docs.top_level()}
    for name, cls in field_docs.SECTIONS:
        rows |= {r.path for r in field_docs.section(name)}
        assert {f"{name}.{f.name}" for f in dataclasses.fields(cls)} <= rows
    top = {f.name for f in dataclasses.fields(schema.Scenario)}
    assert top - {"source", "reference", "event", *dict(field_docs.SECTIONS)} <= rows


def test_allowed_values_follow_the_validation() -> None:
    rows = {r.path: r for name, _ in field_docs.SECTIONS for r in field_docs.section(name)}
    assert rows["plant.torque_limit"].allowed == "> 0; inf allowed"
    assert rows["identifier.eta"].allowed == "in [0, 1]; finite"
    assert rows["control.P"].allowed.startswith("each matrix symmetric positive definite")
    assert (
        rows["plant.payload_mass"].default == "`0.0`" and rows["plant.kind"].default == "required"
    )
