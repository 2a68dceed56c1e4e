"""The Python API: ``simulate`` runs one scenario, with or without files."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from . import loop, reference
from . import scenario as scn
from .metrics import json_safe, summarize
from .neural_controller import InverseOptimalNeural
from .plants import make_plant
from .result import Result


def resolve(
    scenario: str | Path | dict | scn.Scenario = "default",
    duration: float | None = None,
    seed: int | None = None,
    overrides: list[str] | dict | None = None,
) -> scn.Scenario:
    """A validated Scenario from a name, path, dict or Scenario, with the run's overrides."""
    s = scenario if isinstance(scenario, scn.Scenario) else scn.load(scenario, overrides)
    if isinstance(scenario, scn.Scenario) and overrides:
        s = scn.load(s.to_dict(), overrides)
    changes = {}
    if duration is not None:
        changes["duration"] = float(duration)
    if seed is not None:
        changes["seed"] = int(seed)
    return scn.with_changes(s, **changes) if changes else s


def simulate(
    scenario: str | Path | dict | scn.Scenario = "default",
    duration: float | None = None,
    seed: int | None = None,
    out: str | Path | None = None,
    overrides: list[str] | dict | None = None,
    observers: tuple[Callable, ...] = (),
) -> Result:
    """Run a scenario in closed loop and return its Result (arrays + ``summary``).

    ``out=None`` writes nothing; ``out=DIR`` writes what the CLI writes (summary.json, ...).
    """
    s = resolve(scenario, duration, seed, overrides)
    plant = make_plant(s)
    controller = InverseOptimalNeural(s, plant.torque_limit)
    steps = s.steps
    t = np.arange(steps + 1) * s.control.period
    q_ref, dq_ref = reference.sample(list(s.reference), t)
    rec = loop.run(plant, controller, q_ref, dq_ref, steps, s.plant.max_speed, observers)
    resets = np.array(controller.resets).reshape(s.n_joints, 2)
    result = Result.from_record(s, plant.joint_names, rec, q_ref, dq_ref, resets)
    result.summary = summarize(result)
    if out is not None:
        write_summary(result, Path(out))
    return result


def write_summary(result: Result, out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    path = out / "summary.json"
    path.write_text(json.dumps(json_safe(result.summary), indent=2) + "\n")
    return path
