"""The built-in controller kinds, stated once.

Each kind has the name ``control.kind`` gives it, the short name tuning labels it with (e.g.
``ct``, as in ``tuned_ct.toml``), the name a study's report gives it, the value of the C
engine's ``KIND_*`` (``run/kernel/engine.h``) and the name of the class that implements it
(``control.neural``, ``control.baselines``). The schema, the controllers' registry, the C
engine's binding and the tuning and study tools read their tables from here.

It imports nothing but the standard library, so the schema can read it.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Kind:
    """A built-in controller kind."""

    name: str  # control.kind
    short: str  # tuning's label
    display: str  # a study report's name
    engine: int  # engine.h's KIND_*
    class_name: str  # the Python class


KINDS = (
    Kind("inverse_optimal", "neural", "neural", 0, "InverseOptimalNeural"),
    Kind("pd", "pd", "PD", 1, "PD"),
    Kind("pid", "pid", "PID", 2, "PID"),
    Kind("computed_torque", "ct", "computed torque", 3, "ComputedTorque"),
    Kind("slotine_li", "sl", "Slotine-Li", 4, "SlotineLi"),
)
NAMES = tuple(k.name for k in KINDS)
BY_NAME = {k.name: k for k in KINDS}
BY_CLASS = {k.class_name: k for k in KINDS}
