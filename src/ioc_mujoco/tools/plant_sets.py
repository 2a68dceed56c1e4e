"""The plants a tuning trains on and the test set it is judged on, for any arm.

Two instances:
- the Pelican (the two-link planar arm of the paper): ``PELICAN_TRAINING`` and the cases of
  ``studies/test_set.toml``, in newtons and kilograms, as they have always been;
- any other arm: the same kinds of perturbation stated **relative to the arm** (``ArmFacts``):
  a payload as a fraction of the arm's moving mass at its last body, masses and inertias +-,
  Coulomb friction and disturbance torques as fractions of each joint's torque scale (its
  torque limit), damping x, sensor noise, faster references (the sines' frequencies x), and a
  payload attached while the loop runs.

No test case is a training plant (``tests/test_study.py`` checks both instances).
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass

from ..resources import models_dir

# Plants for the Pelican's robust tuning: none of them is a case of studies/test_set.toml.
PELICAN_TRAINING = {
    "nominal": [],
    "payload 1 kg": ["plant.payload_mass=1.0"],
    "masses, inertias +15 %": ["plant.mass_scale=1.15", "plant.inertia_scale=1.15"],
    "masses, inertias -15 %": ["plant.mass_scale=0.85", "plant.inertia_scale=0.85"],
    "Coulomb friction 50 %": ["plant.coulomb_friction=[3.585, 0.867]"],
    "damping x 1.5": ["plant.damping_scale=1.5"],
    "sensor noise (small)": ["sensor.noise_std=[5e-5, 5e-3]", "seed=100"],
    "torque disturbance 10/1 N m": [
        "disturbance.kind=step",
        "disturbance.torque=[10.0, 1.0]",
        "disturbance.t0=8.0",
        "disturbance.duration=3.0",
    ],
}

# A joint without a torque limit: its torque scale is its effective inertia T / b_i times
# this acceleration (rad/s^2), what a 20 rad/s design spends on a 0.25 rad error.
UNLIMITED_ACCELERATION = 100.0
START_OFFSET = 0.02  # rad (or m): the plant starts this far from where the identifier expects it
NOISE_SEEDS = (0, 1, 2)  # the test cases that draw noise run on each of these seeds


@dataclass(frozen=True)
class ArmFacts:
    """What the testbed measures on an arm to state perturbations and spaces relative to it.

    ``b``: the identification experiment's one-period gains from torque to speed (derive.py);
    ``torque_scale``: each joint's torque limit (or, unlimited, T / b_i x 100 rad/s^2);
    ``mass``: the arm's moving mass (bodies not welded to the world), kg; ``omegas``: the
    references' frequencies (rad/s; None for a reference that is not a sine).
    """

    name: str
    b: tuple[float, ...]
    torque_scale: tuple[float, ...]
    mass: float
    omegas: tuple[float | None, ...]
    q0: tuple[float, ...] = ()
    pelican: bool = False

    @property
    def n(self) -> int:
        return len(self.b)


def arm_facts(scenario) -> ArmFacts:
    """Measure ``ArmFacts`` on a scenario's plant (its nominal model, at its start pose)."""
    from pathlib import Path

    from ..derive import identify
    from ..plants.mujoco_arm import MujocoArm, model_file

    data = scenario.to_dict()
    b = tuple(float(x) for x in identify(data))
    arm = MujocoArm(scenario)
    m = arm.model
    mass = float(sum(m.body_mass[i] for i in range(1, m.nbody) if m.body_weldid[i] != 0))
    period = scenario.control.period
    scale = tuple(
        float(lim) if math.isfinite(lim) else period / bi * UNLIMITED_ACCELERATION
        for lim, bi in zip(arm.torque_limit, b, strict=True)
    )
    omegas = tuple(getattr(r, "omega", None) for r in scenario.reference)  # sines have one
    path = model_file(scenario.plant.model)
    pelican = path.resolve() == (models_dir() / "two_link_planar.xml").resolve()
    q0 = tuple(float(q) for q in scenario.plant.initial_q)
    return ArmFacts(Path(path).stem, b, scale, mass, omegas, q0, pelican)


def _per_joint(values) -> str:
    return json.dumps([float(f"{v:.6g}") for v in values])


def _payload(facts: ArmFacts, fraction: float) -> list[str]:
    return [f"plant.payload_mass={fraction * facts.mass:.6g}"]


def _friction(facts: ArmFacts, fraction: float) -> list[str]:
    return [f"plant.coulomb_friction={_per_joint(fraction * s for s in facts.torque_scale)}"]


def _disturbance(facts: ArmFacts, fraction: float, t0: float, duration: float) -> list[str]:
    return [
        "disturbance.kind=step",
        f"disturbance.torque={_per_joint(fraction * s for s in facts.torque_scale)}",
        f"disturbance.t0={t0}",
        f"disturbance.duration={duration}",
    ]


def _faster(facts: ArmFacts, factor: float) -> list[str]:
    return [
        f"reference.{i}.omega={factor * w:.6g}" for i, w in enumerate(facts.omegas) if w is not None
    ]


def _scaled(mass: float) -> list[str]:
    return [f"plant.mass_scale={mass}", f"plant.inertia_scale={mass}"]


def training(facts: ArmFacts) -> dict[str, list[str]]:
    """The robust tuning's plants: name -> overrides (the first is the nominal plant)."""
    if facts.pelican:
        return dict(PELICAN_TRAINING)
    return {
        "nominal": [],
        "payload 10 % of the arm's mass": _payload(facts, 0.10),
        "masses, inertias +15 %": _scaled(1.15),
        "masses, inertias -15 %": _scaled(0.85),
        "Coulomb friction 2 % of the limits": _friction(facts, 0.02),
        "damping x 1.5": ["plant.damping_scale=1.5"],
        "sensor noise (small)": ["sensor.noise_std=[5e-5, 5e-3]", "seed=100"],
        "torque disturbance 5 % of the limits": _disturbance(facts, 0.05, 8.0, 3.0),
    }


# Every arm's test set ends with a real arm's signal chain (chains/lab.toml), as it is and with
# twice its command delay; the Pelican's are in studies/test_set.toml
CHAIN_CASES = (
    ("lab chain", ('chain="lab"',)),
    ("lab chain, twice its delay", ('chain="lab"', "chain.command_delay=2")),
)


@dataclass(frozen=True)
class TestCase:
    name: str
    overrides: tuple[str, ...]
    seeds: tuple[int, ...] = (0,)


def test_set(facts: ArmFacts) -> list[TestCase]:
    """The cases neither tuning saw. The Pelican's are studies/test_set.toml's."""
    if facts.pelican:
        from ..resources import studies_dir

        spec = tomllib.loads((studies_dir() / "test_set.toml").read_text())
        return [
            TestCase(
                c["name"], tuple(c.get("set", [])), NOISE_SEEDS if "noise" in c["name"] else (0,)
            )
            for c in spec["case"]
        ]
    m = facts.mass
    cases = [
        ("nominal", []),
        (
            f"start {START_OFFSET} off the start pose",
            [f"plant.initial_q={_per_joint(q + START_OFFSET for q in facts.q0)}"],
        ),
        ("payload 5 % of the arm's mass", _payload(facts, 0.05)),
        ("payload 25 % of the arm's mass", _payload(facts, 0.25)),
        ("masses, inertias +30 %", _scaled(1.3)),
        ("masses, inertias -30 %", _scaled(0.7)),
        ("Coulomb friction 5 % of the limits", _friction(facts, 0.05)),
        ("damping x 2", ["plant.damping_scale=2.0"]),
        ("damping x 0.5", ["plant.damping_scale=0.5"]),
        ("sensor noise", ["sensor.noise_std=[1e-4, 1e-2]"]),
        ("torque disturbance 10 % of the limits", _disturbance(facts, 0.10, 10.0, 2.0)),
        ("faster references x 2", _faster(facts, 2.0)),
        ("faster references x 4", _faster(facts, 4.0)),
        (
            "payload 25 % attached at 10 s",
            [f'event=[{{kind = "payload", t = 10.0, mass = {0.25 * m:.6g}}}]'],
        ),
    ]
    cases += [(name, list(ov)) for name, ov in CHAIN_CASES]
    return [
        TestCase(name, tuple(ov), NOISE_SEEDS if "noise" in name else (0,)) for name, ov in cases
    ]
