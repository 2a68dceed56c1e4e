"""The controller protocol: what any controller implements, and what it may know of the arm.

A controller is an object with

- ``reset(arm)``: called before a run; ``arm`` is an ``Arm`` (below);
- ``__call__(t, q, dq, q_ref, dq_ref) -> torques``: once a control period, at time t = k T,
  with the measured joint state and the reference at that step (numpy arrays of n floats);
  returns n torques (N m; N for a slide joint), held over the period and clipped to
  ``arm.torque_limit``;
- optionally ``signals() -> {name: float or array}``: read after each call (never before the
  first) and logged (MCAP topic ``/controller/signals``, Rerun ``controller/signals``); the
  names and sizes must be the same at every call, at most ``MAX_SIGNALS`` floats in all.

Before a run the testbed learns the signals' names and sizes from one call at t = 0 from the
start state, then resets the controller again: ``reset`` must start it afresh.

Every failure of a user's controller (its constructor, ``reset``, ``__call__``, ``signals``,
torques that are not n finite numbers) is a ``ControllerError``: one line, exit code 2.

A batched controller drives B arms at once, in lockstep (``simulate_batch``, the vector env):

- ``batched = True`` on the class;
- ``reset(arms)``: a list of B ``Arm``;
- ``__call__(t, q, dq, q_ref, dq_ref) -> torques``: arrays of shape (B, n), returns (B, n);
  t is the common time k T. An arm that has ended (its last step, or divergence) keeps
  appearing with its final measurement (its reference where that is not finite); its torques
  are ignored;
- optionally ``signals()``: {name: array of B rows}, row b the values of arm b.

The built-in controllers implement it too (``Builtin``), over the engine's internal interface
``step(q, dq, ref_now, ref_next, row)`` that the C engine transcribes (``kernel/controllers.c``).
``Adapter`` runs any protocol controller in that interface; ``BatchAdapter`` runs a batched one
in lockstep, and ``OneOfBatch`` runs it on one arm (``simulate``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from ..columns import Columns
from ..errors import UserError

# The neural controller's diagnostic columns per joint (NaN in every other controller's rows)
DIAGNOSTICS = (
    "xhat1",
    "xhat2",
    "err1",
    "err2",
    "w11",
    "w12",
    "w21",
    "w22",
    "ptrace1",
    "ptrace2",
    "V",
    "dV",
    "yu",
    "l",
)
N_DIAGNOSTICS = len(DIAGNOSTICS)
MAX_SIGNALS = 256  # floats a controller's signals() may return at each call, all names together


@dataclass(frozen=True)
class Arm:
    """What a controller may know of the arm: never its masses or its model."""

    n_joints: int
    joint_names: tuple[str, ...]
    period: float  # s, the control period T
    torque_limit: tuple[float, ...]  # per joint, inf where none
    # The reference trajectory, known ahead (tracking): times (m,) -> q, dq, ddq (m, n) each.
    # None when the caller gives only the reference at each step.
    reference: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]] | None = field(
        default=None, compare=False
    )


@runtime_checkable
class Controller(Protocol):
    def reset(self, arm: Arm) -> None: ...

    def __call__(
        self, t: float, q: np.ndarray, dq: np.ndarray, q_ref: np.ndarray, dq_ref: np.ndarray
    ) -> Sequence[float]: ...


class ControllerError(UserError):
    """A controller raised, or returned something that is not n finite-or-clipped torques."""


class Builtin:
    """The protocol on top of a built-in controller's ``step`` (mixin).

    ``__call__`` needs the reference's acceleration and its value one period ahead; it takes
    them from ``arm.reference`` when given, and otherwise assumes zero acceleration.
    """

    n: int
    period: float
    _preview = None
    _row: list[float] = []  # noqa: RUF012 - replaced, never changed in place

    def reset(self, arm: Arm | None = None) -> None:
        if arm is not None and arm.n_joints != self.n:
            raise ControllerError(
                f"controller: built for {self.n} joints, the arm has {arm.n_joints}"
            )
        self._preview = arm.reference if arm is not None else None
        self._row: list[float] = []
        self._restart()

    def _restart(self) -> None:  # the controller's own state; see each class
        pass

    def columns(self) -> Columns:
        """The columns it writes into each row after the torques (none by default)."""
        return Columns("controller")

    def __call__(self, t, q, dq, q_ref, dq_ref) -> list[float]:
        q, dq = [float(x) for x in q], [float(x) for x in dq]
        rq, rdq = [float(x) for x in q_ref], [float(x) for x in dq_ref]
        if self._preview is not None:
            rq2, rdq2, acc = self._preview(np.array([t, t + self.period]))
            ref_now = (rq, rdq, acc[0].tolist())
            ref_next = (rq2[1].tolist(), rdq2[1].tolist())
        else:
            ref_now = (rq, rdq, [0.0] * self.n)
            ref_next = ([a + self.period * b for a, b in zip(rq, rdq, strict=True)], rdq)
        self._row = []
        return self.step(q, dq, ref_now, ref_next, self._row)

    def signals(self) -> dict[str, np.ndarray]:
        """The diagnostics of the last call, per joint (NaN where a controller has none)."""
        row = np.full(N_DIAGNOSTICS * self.n, math.nan)
        row[: len(self._row)] = self._row
        ident = row[: 10 * self.n].reshape(self.n, 10)
        cost = row[10 * self.n :].reshape(self.n, 4)
        out = {c: ident[:, k] for k, c in enumerate(DIAGNOSTICS[:10])}
        out.update({c: cost[:, k] for k, c in enumerate(DIAGNOSTICS[10:])})
        return out


def signal_layout(values: dict) -> list[tuple[str, int]]:
    """(name, size) of each signal, from one ``signals()`` answer."""
    if not isinstance(values, dict):
        raise ControllerError(
            f"controller: signals() must return a dict, not {type(values).__name__}"
        )
    out = []
    for name, value in values.items():
        if not isinstance(name, str) or not name:
            raise ControllerError(f"controller: signal names must be strings, got {name!r}")
        size = int(np.size(value))
        if size == 0:
            raise ControllerError(f"controller: signal '{name}' is empty")
        out.append((name, size))
    total = sum(size for _, size in out)
    if total > MAX_SIGNALS:
        raise ControllerError(
            f"controller: signals() returned {total:,} floats, more than "
            f"the {MAX_SIGNALS} a step can log"
        )
    return out


def signal_columns(layout: list[tuple[str, int]]) -> list[str]:
    return [name if size == 1 else f"{name}[{i}]" for name, size in layout for i in range(size)]


class Adapter:
    """A protocol controller in the loop's internal interface.

    Its rows carry, after the torques, its signals (``extra_columns``, known after
    ``learn_signals``). The torques are clipped to the limits, as the built-ins clip theirs.
    """

    def __init__(self, controller, arm: Arm):
        self.inner, self.arm = controller, arm
        self.n, self.period = arm.n_joints, arm.period
        self.limit = [float(x) for x in arm.torque_limit]
        self.resets = [0] * (2 * self.n)
        self._name = user_class(controller).__name__
        self._signals = callable(getattr(controller, "signals", None))
        # None until the first call's signals() fixes the names and sizes
        self.signal_layout: list[tuple[str, int]] | None = None if self._signals else []
        self.extra_columns: list[str] = []
        self.extra: list[float] = []
        self.k = 0

    def _fail(self, what: str) -> ControllerError:
        return ControllerError(f"controller {self._name}: {what}")

    def reset(self) -> None:
        self.k = 0
        try:
            self.inner.reset(self.arm)
        except ControllerError:
            raise
        except Exception as exc:
            raise self._fail(f"reset raised {type(exc).__name__}: {exc}") from exc
        self.extra = [math.nan] * len(self.extra_columns)

    def learn_signals(self, q, dq, q_ref, dq_ref) -> list[tuple[str, int]]:
        """The signals' (name, size), from one call at t = 0 with this state and reference
        after a reset (signals() is read after a call, never before). The loop resets the
        controller again before its run."""
        self.reset()
        if self.signal_layout is None:
            self.step(list(q), list(dq), (list(q_ref), list(dq_ref), None), None, [])
        self.extra_columns = signal_columns(self.signal_layout or [])
        self.extra = [math.nan] * len(self.extra_columns)
        return self.signal_layout

    def _read_signals(self, t: float) -> list[float]:
        try:
            values = self.inner.signals()
            layout = signal_layout(values)
            out = []
            for v in values.values():
                out.extend(np.asarray(v, dtype=float).ravel().tolist())
        except ControllerError as exc:
            raise self._fail(f"{str(exc).removeprefix('controller: ')} (step {self.k})") from exc
        except Exception as exc:
            raise self._fail(
                f"signals() raised {type(exc).__name__} at step {self.k} (t = {t:g} s): {exc}"
            ) from exc
        if self.signal_layout is None:
            self.signal_layout = layout  # the first call fixes the names and sizes
        elif layout != self.signal_layout:
            raise self._fail(f"signals() changed its names or sizes at step {self.k}")
        return out

    def step(self, q, dq, ref_now, ref_next, row) -> list[float]:
        t = self.k * self.period
        try:
            u = self.inner(t, np.array(q), np.array(dq), np.array(ref_now[0]), np.array(ref_now[1]))
            if u is None:  # a forgotten return: say so, not "1 torque"
                raise self._fail(f"returned None at step {self.k}, not {self.n} torques")
            u = np.asarray(u, dtype=float).ravel()
        except ControllerError:
            raise
        except Exception as exc:
            raise self._fail(
                f"raised {type(exc).__name__} at step {self.k} (t = {t:g} s): {exc}"
            ) from exc
        if u.shape != (self.n,):
            raise self._fail(f"returned {u.size} torques at step {self.k}, not {self.n}")
        torques = u.tolist()
        if not all(map(math.isfinite, torques)):  # its fault, not the arm's divergence
            raise self._fail(
                f"returned non-finite torques {torques} at step {self.k} (t = {t:g} s)"
            )
        if self._signals:
            self.extra = self._read_signals(t)
        self.k += 1
        row += self.extra
        return [
            -lim if v < -lim else (lim if v > lim else v)
            for v, lim in zip(torques, self.limit, strict=True)
        ]

    def observe(self, q, dq, row) -> None:
        self.extra = [math.nan] * len(self.extra_columns)
        row += self.extra

    def columns(self) -> Columns:
        """Its signals, one column each (``extra_columns``), read back as ``signals``."""
        return Columns("signals", tuple(self.extra_columns))


def user_class(controller) -> type:
    """The class of the user's object, through the ``OneOfBatch`` wrapper."""
    return type(controller.inner if isinstance(controller, OneOfBatch) else controller)


def is_batched(controller) -> bool:
    return getattr(controller, "batched", False) is True


class OneOfBatch:
    """A batched controller driving one arm: the single protocol, over arrays of one row."""

    def __init__(self, controller):
        self.inner = controller

    def reset(self, arm: Arm) -> None:
        self.inner.reset([arm])

    def __call__(self, t, q, dq, q_ref, dq_ref):
        u = self.inner(t, q[None], dq[None], q_ref[None], dq_ref[None])
        return np.asarray(u, dtype=float).reshape(1, -1)[0]

    def __getattr__(self, name):  # signals() only where the batched controller has it
        if name == "signals" and callable(getattr(self.inner, "signals", None)):
            return lambda: {
                k: np.asarray(v, dtype=float).reshape(1, -1)[0]
                for k, v in self.inner.signals().items()
            }
        raise AttributeError(name)


class BatchAdapter:
    """A batched controller in lockstep: one call per period for B arms, writing the torques
    and the signals into the arrays the engine reads (``run.arms.Arms``: ``u``, ``extra``)."""

    def __init__(self, controller, arms: list[Arm]):
        self.inner, self.arms = controller, list(arms)
        self.B, self.n = len(arms), arms[0].n_joints
        self._name = type(controller).__name__
        self._signals = callable(getattr(controller, "signals", None))
        self.signal_layout: list[tuple[str, int]] = []
        self.extra_columns: list[str] = []

    def _fail(self, what: str) -> ControllerError:
        return ControllerError(f"controller {self._name}: {what}")

    def _per_arm(self, values) -> dict:
        if not isinstance(values, dict):
            signal_layout(values)  # the same one-line error as a single controller's
        out = {}
        for name, v in values.items():
            a = np.asarray(v, dtype=float)
            if a.size % self.B or a.shape[:1] != (self.B,):
                raise self._fail(
                    f"signal '{name}' must have {self.B} rows (one per arm), has shape {a.shape}"
                )
            out[name] = a.reshape(self.B, -1)
        return out

    def reset(self) -> None:
        try:
            self.inner.reset(self.arms)
            if self._signals:
                values = self._per_arm(self.inner.signals())
                self.signal_layout = signal_layout({k: v[0] for k, v in values.items()})
        except ControllerError:
            raise
        except Exception as exc:
            raise self._fail(f"reset raised {type(exc).__name__}: {exc}") from exc
        self.extra_columns = signal_columns(self.signal_layout)

    def columns(self) -> Columns:
        """Its signals, one column each (``extra_columns``), read back as ``signals``."""
        return Columns("signals", tuple(self.extra_columns))

    def __call__(
        self,
        k: int,
        t: float,
        obs: np.ndarray,
        u_out: np.ndarray,
        extra_out: np.ndarray,
        live: np.ndarray | None = None,
    ) -> None:
        """Step k: torques for the (B, 4n) observations (q, dq, q_ref, dq_ref) into u_out.

        A non-finite torque for an arm still running (``live``, B bools; default all) is the
        controller's fault, as for a single controller, not that arm's divergence."""
        n = self.n
        q, dq, qr, dqr = (obs[:, i * n : (i + 1) * n].copy() for i in range(4))
        try:
            u = np.asarray(self.inner(t, q, dq, qr, dqr), dtype=float)
            if self._signals:
                values = self._per_arm(self.inner.signals())
                if signal_layout({k: v[0] for k, v in values.items()}) != self.signal_layout:
                    raise self._fail("signals() changed its names or sizes")
                if values:
                    extra_out[:, : len(self.extra_columns)] = np.concatenate(
                        list(values.values()), axis=1
                    )
        except ControllerError:
            raise
        except Exception as exc:
            raise self._fail(
                f"raised {type(exc).__name__} at step {k} (t = {t:g} s): {exc}"
            ) from exc
        if u.shape != (self.B, n):
            raise self._fail(f"returned torques of shape {u.shape} at step {k}, not {(self.B, n)}")
        bad = ~np.isfinite(u).all(axis=1)
        if live is not None:
            bad &= live
        if bad.any():
            b = int(np.flatnonzero(bad)[0])
            raise self._fail(
                f"returned non-finite torques {u[b].tolist()} for arm {b} at step {k} (t = {t:g} s)"
            )
        u_out[:] = u
