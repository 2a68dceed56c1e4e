"""A run's outcome as numpy arrays, one row per control step (the last row: the final state)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import UserError
from ..scenario import Scenario


@dataclass
class Result:
    """Arrays share the first axis with ``t``; u and the cost terms are NaN on the last row.

    The neural controller's arrays (xhat .. l) are None for every other controller, whose
    rows carry no such columns; a user's controller's signals are ``signals``. With a signal
    chain, q_meas and dq_meas are what the controller read and u_applied the torque that
    reached the joints (u is what it commanded); None without one.

    Which rows they hold is ``kept`` (``simulate(keep=...)``): every step by default, every
    K-th, or none (then the arrays are None and only ``summary`` remains).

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
    diverged_at: int | None
    interrupted: bool
    wall_time_s: float
    ekf_resets: np.ndarray
    xhat: np.ndarray | None = None
    ident_error: np.ndarray | None = None
    weights: np.ndarray | None = None
    ptrace: np.ndarray | None = None
    V: np.ndarray | None = None
    dV: np.ndarray | None = None
    yu: np.ndarray | None = None
    l: np.ndarray | None = None  # noqa: E741 - the paper's name
    # with a signal chain (scenario.chain): what the controller read, the torque applied
    q_meas: np.ndarray | None = None
    dq_meas: np.ndarray | None = None
    u_applied: np.ndarray | None = None
    summary: dict = field(default_factory=dict)

    steps: int = 0  # control periods completed (rows of the run minus its final state)
    kept: str = "all"  # which rows the arrays hold: "all", "none" or "every K" (plus the last)
    step_index: np.ndarray | None = None  # the step of each kept row
    # A protocol controller's signals() per kept row (S, columns), named by signal_names
    signals: np.ndarray | None = None
    signal_names: tuple[str, ...] = ()

    def drop_arrays(self) -> None:
        """Free the per-step arrays, keeping the summary (for sweeps of many runs)."""
        for name in ARRAY_NAMES:
            setattr(self, name, None)
        self.step_index = None
        self.signals = None


ARRAY_NAMES = (
    "t",
    "q",
    "dq",
    "q_ref",
    "dq_ref",
    "u",
    "xhat",
    "ident_error",
    "weights",
    "ptrace",
    "V",
    "dV",
    "yu",
    "q_meas",
    "dq_meas",
    "u_applied",
    "l",
)
KEEP_LIMIT_BYTES = 256 * 2**20  # simulate() keeps every row by default up to this much


def keep_rule(keep: str | int | None, rows: int, width: int) -> int:
    """Rows kept: every K-th step (K >= 1), or 0 for none. ``None``: all, up to the limit.
    ``width``: the floats a kept row holds (its columns and both references)."""
    if keep is None:
        size = rows * width * 8
        if size > KEEP_LIMIT_BYTES:
            raise UserError(
                f"simulate: {rows} steps would keep {size / 2**20:.0f} MiB of per-step arrays "
                f"(default limit {KEEP_LIMIT_BYTES // 2**20} MiB); pass keep='none', keep=K "
                "(every K-th step) or keep='all'"
            )
        return 1
    if keep == "all":
        return 1
    if keep == "none":
        return 0
    if isinstance(keep, int) and not isinstance(keep, bool) and keep >= 1:
        return keep
    raise UserError(f"simulate: keep must be 'all', 'none' or a whole number >= 1, not {keep!r}")


class Keeper:
    """A loop observer that keeps every K-th row of a run (and its last) for the Result."""

    def __init__(self, every: int):
        self.every = every
        self._parts: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._last = None

    def __call__(self, block) -> None:
        count = block.hi - block.lo
        if self.every == 0:
            return
        if self.every == 1:
            pick = slice(None)
        else:
            pick = np.flatnonzero(block.steps % self.every == 0)
            last = count - 1
            self._last = (
                block.steps[last:],
                block.rows[last:].copy(),
                block.inputs.q_ref[last:count].copy(),
                block.inputs.dq_ref[last:count].copy(),
            )
        self._parts.append(
            (
                block.steps[pick],
                block.rows[pick],
                block.inputs.q_ref[:count][pick],
                block.inputs.dq_ref[:count][pick],
            )
        )

    def arrays(self, layout) -> dict[str, np.ndarray]:
        """The kept rows as a Result's arrays (``layout``: the run's ``run.rows.RowLayout``)."""
        n = layout.n
        parts = list(self._parts)
        if self._last is not None and (
            not parts or parts[-1][0].size == 0 or parts[-1][0][-1] != self._last[0][0]
        ):
            parts.append(self._last)
        if not parts:
            empty = np.zeros((0, n))
            parts = [(np.zeros(0, np.int64), np.zeros((0, layout.width)), empty, empty)]
        steps, rows, q_ref, dq_ref = (np.concatenate(x) for x in zip(*parts, strict=True))
        out = layout.arrays(rows)
        out["q_ref"], out["dq_ref"] = q_ref, dq_ref
        out["step_index"] = steps
        return out
