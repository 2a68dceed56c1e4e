"""What a stage declares of the columns it writes into a run's rows (``run.rows``).

Every stage of a period (the plant's state, the control stage's torques, a controller's
diagnostics or signals) names its columns and how they read back as arrays; the Result, the
summary and the logs follow the declarations.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Columns:
    """A stage's columns in a row: their names, and the named arrays they read back as.

    ``arrays`` maps a block of these columns, (S, len(names)), to a Result's arrays by name
    (e.g. ``{"u": ...}``); None reads them back as one array named ``name``.
    """

    name: str
    names: tuple[str, ...] = ()
    arrays: Callable[[np.ndarray], dict[str, np.ndarray]] | None = field(
        default=None, compare=False
    )

    def read(self, part: np.ndarray) -> dict[str, np.ndarray]:
        if not self.names:
            return {}
        return self.arrays(part) if self.arrays is not None else {self.name: part}


def joint_columns(name: str, n: int) -> Columns:
    """One column per joint, read back as the array ``name`` (S, n)."""
    return Columns(name, tuple(f"{name}[{i}]" for i in range(n)))
