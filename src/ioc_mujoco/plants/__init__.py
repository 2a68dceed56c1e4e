"""Plants: the "unknown" systems the controller drives. One small interface for all.

A plant steps one control period at a time under a zero-order hold of the torque u, and reports
the joint state at the start of each period, as Python lists (the loop does float math on them).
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


def make_plant(scenario: Scenario) -> Plant:
    """Build the plant a scenario names; its MJCF is compiled with the scenario applied."""
    from .euler_arm import EulerArm
    from .mujoco_arm import MujocoArm

    arm = MujocoArm(scenario)
    return arm if scenario.plant.kind == "mujoco" else EulerArm(scenario, arm)
