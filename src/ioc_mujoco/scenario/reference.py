"""Reference trajectories with analytic time derivatives.

The paper's references (section VI-D) are chi1_ref = 1.4 sin(0.25 t) and 1.4 sin(0.34 t); the
velocity reference chi2_ref is read as their analytic derivative. Each shape maps a time array to
(position, velocity) arrays; the loop evaluates the whole run at once, before it starts.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Sine:
    """offset + amplitude sin(omega t + phase); omega in rad/s."""

    amplitude: float = field(default=1.0, metadata={"unit": "rad", "doc": "the amplitude"})
    omega: float = field(default=1.0, metadata={"unit": "rad/s", "doc": "the angular frequency"})
    phase: float = field(default=0.0, metadata={"unit": "rad", "doc": "the phase at t = 0"})
    offset: float = field(default=0.0, metadata={"unit": "rad", "doc": "the centre position"})

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        arg = self.omega * t + self.phase
        return (
            self.offset + self.amplitude * np.sin(arg),
            self.amplitude * self.omega * np.cos(arg),
        )

    def acceleration(self, t: np.ndarray) -> np.ndarray:
        return -self.amplitude * self.omega**2 * np.sin(self.omega * t + self.phase)


@dataclass(frozen=True)
class Constant:
    """A constant position, zero velocity."""

    value: float = field(default=0.0, metadata={"unit": "rad", "doc": "the position"})

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.full_like(t, self.value, dtype=float), np.zeros_like(t, dtype=float)

    def acceleration(self, t: np.ndarray) -> np.ndarray:
        return np.zeros_like(t, dtype=float)


@dataclass(frozen=True)
class SmoothStep:
    """From ``start`` to ``end`` over [t0, t0 + duration] along a quintic with zero end slopes
    and curvatures (C2), so the velocity reference is continuous."""

    start: float = field(default=0.0, metadata={"unit": "rad", "doc": "the position before t0"})
    end: float = field(default=1.0, metadata={"unit": "rad", "doc": "the position at the end"})
    t0: float = field(default=1.0, metadata={"unit": "s", "doc": "when the step starts"})
    duration: float = field(default=1.0, metadata={"unit": "s", "doc": "how long it takes"})

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = np.clip((t - self.t0) / self.duration, 0.0, 1.0)
        shape = s**3 * (10.0 - 15.0 * s + 6.0 * s * s)
        slope = 30.0 * s * s * (1.0 - s) ** 2 / self.duration
        span = self.end - self.start
        return self.start + span * shape, span * slope

    def acceleration(self, t: np.ndarray) -> np.ndarray:
        s = np.clip((t - self.t0) / self.duration, 0.0, 1.0)
        return (self.end - self.start) * 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / self.duration**2


SHAPES = {"sine": Sine, "constant": Constant, "smooth_step": SmoothStep}


def sample(shapes: list, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Evaluate one shape per joint on times t: arrays (len(t), n_joints) of q_ref, dq_ref."""
    pairs = [shape(np.asarray(t, dtype=float)) for shape in shapes]
    return np.stack([p for p, _ in pairs], axis=1), np.stack([v for _, v in pairs], axis=1)


def sample_acceleration(shapes: list, t: np.ndarray) -> np.ndarray:
    """Second derivatives of the references, (len(t), n_joints), for model-based baselines."""
    return np.stack([shape.acceleration(np.asarray(t, dtype=float)) for shape in shapes], axis=1)


def blend_from(
    q0: np.ndarray, t: np.ndarray, tb: float, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Start at rest at q0 and blend into the reference (q, dq, ddq) over [0, tb].

    r = q0 + s(t) (q - q0) with the quintic s of ``SmoothStep`` (s = s' = s'' = 0 at 0,
    s = 1, s' = s'' = 0 at tb), so position, velocity and acceleration are continuous, the
    reference starts where the arm is (zero velocity) and equals the given one from tb on.
    Arrays are (len(t), n); tb = 0 returns them unchanged.
    """
    if tb <= 0:
        return q, dq, ddq
    s = np.clip(np.asarray(t, dtype=float) / tb, 0.0, 1.0)[:, None]
    shape = s**3 * (10.0 - 15.0 * s + 6.0 * s * s)
    slope = 30.0 * s * s * (1.0 - s) ** 2 / tb
    curve = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / tb**2
    gap = q - np.asarray(q0, dtype=float)[None, :]
    return (
        q0 + shape * gap,
        slope * gap + shape * dq,
        curve * gap + 2.0 * slope * dq + shape * ddq,
    )
