"""The columns of a run's rows, declared by the stages that write them.

Row k of a run holds what each stage wrote at step k, one group of columns after the other:
the plant's true state (q, dq), the torques the control stage commanded (u), with a signal
chain (``run.chain``) the torques that reached the joints (u_applied) and the state the
controller read (q_meas, dq_meas), then the controller's own columns: the neural
controller's diagnostics, a user's controller's signals, none for PD. Readers (the Result,
the summary, the logs) go by the declaration, never by position, so a PD run's rows and logs
carry PD's columns only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..columns import Columns, joint_columns


def state_columns(n: int) -> Columns:
    names = tuple(f"q[{i}]" for i in range(n)) + tuple(f"dq[{i}]" for i in range(n))
    return Columns("state", names, lambda part: {"q": part[:, :n], "dq": part[:, n:]})


def measured_columns(n: int) -> Columns:
    names = tuple(f"q_meas[{i}]" for i in range(n)) + tuple(f"dq_meas[{i}]" for i in range(n))
    return Columns("measured", names, lambda part: {"q_meas": part[:, :n], "dq_meas": part[:, n:]})


STAGE_GROUPS = ("state", "u", "u_applied", "measured")  # written by the engine's own stages


@dataclass(frozen=True)
class RowLayout:
    """The groups of a row, in order: where each starts and what it reads back as."""

    n: int
    groups: tuple[Columns, ...]

    @classmethod
    def of(cls, n: int, controller: Columns | None = None, chain: bool = False) -> RowLayout:
        """The plant's state, the commanded torques, the chain's columns (``chain``: a chain
        that is not ideal) and the controller's columns."""
        groups = (state_columns(n), joint_columns("u", n))
        if chain:
            groups += (joint_columns("u_applied", n), measured_columns(n))
        extra = (controller,) if controller is not None and controller.names else ()
        return cls(n, groups + extra)

    @property
    def names(self) -> list[str]:
        return [c for g in self.groups for c in g.names]

    @property
    def width(self) -> int:
        return sum(len(g.names) for g in self.groups)

    def start(self, name: str) -> int:
        """The first column of group ``name``."""
        at = 0
        for g in self.groups:
            if g.name == name:
                return at
            at += len(g.names)
        raise KeyError(name)

    def has(self, name: str) -> bool:
        return any(g.name == name for g in self.groups)

    def group(self, name: str) -> Columns:
        return next(g for g in self.groups if g.name == name)

    @property
    def controller(self) -> Columns | None:
        """The controller's own group, if it declared one."""
        last = self.groups[-1]
        return None if last.name in STAGE_GROUPS else last

    def arrays(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """The named arrays of these rows (views into them)."""
        out, at = {}, 0
        for g in self.groups:
            width = len(g.names)
            out.update(g.read(rows[:, at : at + width]))
            at += width
        return out
