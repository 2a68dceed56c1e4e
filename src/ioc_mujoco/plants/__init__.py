"""Plants: the "unknown" systems the controller drives. One small interface for all.

A plant steps one control period at a time under a zero-order hold of the torque u, and reports
the joint state at the start of each period, as Python lists (the Python engine does float math
on them).
"""

from __future__ import annotations

from typing import Protocol

from ..scenario import Scenario


class Plant(Protocol):
    joint_names: tuple[str, ...]
    torque_limit: tuple[float, ...]
    xml: str  # the exact MJCF simulated (overrides and timestep applied)
    model: object  # its compiled mujoco.MjModel (for drawing and logs)

    def reset(self) -> None: ...

    def state(self) -> tuple[list[float], list[float]]: ...

    def step(self, u: list[float]) -> None: ...

    def external_torque(self, tau: list[float]) -> None: ...

    def apply_event(self, event) -> None: ...


def make_plant(scenario: Scenario) -> Plant:
    """Build the plant a scenario names; its MJCF is compiled with the scenario applied."""
    from .euler_arm import EulerArm
    from .mujoco_arm import MujocoArm

    arm = MujocoArm(scenario)
    return arm if scenario.plant.kind == "mujoco" else EulerArm(scenario, arm)


def make_plants(scenarios: list[Scenario]) -> list:
    """One MuJoCo plant per scenario; scenarios with equal plant sections and control periods,
    and no events (which change a model), share one compiled model (``MujocoArm.twin``)."""
    from .mujoco_arm import MujocoArm

    out, made = [], []
    for s in scenarios:
        key = (s.plant, s.control.period, s.n_joints)
        same = None if s.event else next((a for k, a in made if k == key), None)
        if same is not None:
            out.append(same.twin())
            continue
        arm = MujocoArm(s)
        out.append(arm)
        if not s.event:
            made.append((key, arm))
    return out


def nominal_model(scenario: Scenario):
    """The MJCF compiled without the scenario's perturbations: what a model-based controller
    is given (its torque limits and timestep are the scenario's)."""
    from .mujoco_arm import build_spec

    return build_spec(scenario, perturbed=False)[0].compile()
