"""A run's outcome as numpy arrays, one row per control step (the last row: the final state)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .loop import Record
from .scenario import Scenario


@dataclass
class Result:
    """Arrays share the first axis with ``t``; u and the cost terms are NaN on the last row.

    Shapes, for N joints and S rows:
    - q, dq, q_ref, dq_ref, u: (S, N);
    - xhat, ident_error, ptrace: (S, N, 2), per neuron;
    - weights: (S, N, 2, 2), [joint, neuron, weight];
    - V, dV, yu, l: (S, N), Theorem 1's terms on the identifier model.
    """

    scenario: Scenario
    joint_names: tuple[str, ...]
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    q_ref: np.ndarray
    dq_ref: np.ndarray
    u: np.ndarray
    xhat: np.ndarray
    ident_error: np.ndarray
    weights: np.ndarray
    ptrace: np.ndarray
    V: np.ndarray
    dV: np.ndarray
    yu: np.ndarray
    l: np.ndarray  # noqa: E741 - the paper's name
    diverged_at: int | None
    interrupted: bool
    wall_time_s: float
    ekf_resets: np.ndarray
    summary: dict = field(default_factory=dict)

    @property
    def steps(self) -> int:
        """Control periods completed (rows minus the final state)."""
        return len(self.t) - 1

    def drop_arrays(self) -> None:
        """Free the per-step arrays, keeping the summary (for sweeps of many runs)."""
        for name in ("t", "q", "dq", "q_ref", "dq_ref", "u", "xhat", "ident_error", "weights",
                     "ptrace", "V", "dV", "yu", "l"):  # fmt: skip
            setattr(self, name, None)

    @classmethod
    def from_record(
        cls,
        scenario: Scenario,
        joint_names: tuple[str, ...],
        rec: Record,
        q_ref: np.ndarray,
        dq_ref: np.ndarray,
        ekf_resets: np.ndarray,
    ) -> Result:
        s = len(rec.rows)
        return cls(
            scenario=scenario,
            joint_names=joint_names,
            t=np.arange(s) * scenario.control.period,
            **block_arrays(rec.rows, 0, s, len(joint_names), q_ref, dq_ref),
            diverged_at=rec.diverged_at,
            interrupted=rec.interrupted,
            wall_time_s=rec.wall_time_s,
            ekf_resets=ekf_resets,
        )


def split_rows(rows: np.ndarray, n: int) -> dict[str, np.ndarray]:
    """Views of the loop's rows (see ``loop.run``) as the named arrays of a Result."""
    s = len(rows)
    ident = rows[:, 2 * n : 12 * n].reshape(s, n, 10)
    cost = rows[:, 12 * n : 16 * n].reshape(s, n, 4)
    return {
        "q": rows[:, :n],
        "dq": rows[:, n : 2 * n],
        "u": rows[:, 16 * n : 17 * n],
        "xhat": ident[:, :, 0:2],
        "ident_error": ident[:, :, 2:4],
        "weights": ident[:, :, 4:8].reshape(s, n, 2, 2),
        "ptrace": ident[:, :, 8:10],
        "V": cost[:, :, 0],
        "dV": cost[:, :, 1],
        "yu": cost[:, :, 2],
        "l": cost[:, :, 3],
    }


def block_arrays(
    rows: np.ndarray, lo: int, hi: int, n: int, q_ref: np.ndarray, dq_ref: np.ndarray
) -> dict[str, np.ndarray]:
    """The named arrays of rows[lo:hi] with their references: what sinks and Result read."""
    arrays = split_rows(rows[lo:hi], n)
    arrays["q_ref"], arrays["dq_ref"] = q_ref[lo:hi], dq_ref[lo:hi]
    return arrays
