"""Extended Kalman filter training of one RHONN neuron, eq. (32)-(33).

Each neuron has two adjustable weights [w1, w2] and regressor H = [h1, h2] = [S(chi_j), 1].
Its 2x2 covariance P is stored as the upper triangle (p11, p12, p22). Like ``rhonn``, every function
is plain arithmetic and works on Python floats and elementwise on numpy arrays.

Boundedness, which the paper requires of H, K and P (end of section IV-D):
- H is bounded because S is (|S| <= max(|alpha - gamma|, |gamma|)) and the bias regressor is 1.
- P is updated as P - M (PH)(PH)' + Q, which is symmetric by construction and positive
  semi-definite before Q is added (a rank-one downdate that cannot cross zero, M = 1/(R + H'PH)).
- Where H does not excite a direction, Q makes P grow by q per step without bound, so P is reset to
  P(0) whenever its trace exceeds ``trace_max``. Then |K| <= |P||H| / R stays bounded too.
"""

from __future__ import annotations

import numpy as np

Num = float | np.ndarray  # elementwise: floats in the loop, arrays in tests


def ekf_update(
    w1: Num,
    w2: Num,
    p11: Num,
    p12: Num,
    p22: Num,
    h1: Num,
    h2: Num,
    e: Num,
    eta: Num,
    q: float,
    r: float,
) -> tuple[Num, Num, Num, Num, Num, Num, Num]:
    """One step of eq. (32) for one neuron.

    M = 1 / (R + H'PH),  K = P H M,  w += eta K e,  P = P - K H'P + Q (Q = q I).

    Returns (w1, w2, p11, p12, p22, k1, k2).
    """
    ph1 = p11 * h1 + p12 * h2
    ph2 = p12 * h1 + p22 * h2
    m = 1.0 / (r + h1 * ph1 + h2 * ph2)
    k1 = ph1 * m
    k2 = ph2 * m
    ke = eta * e
    # K H' P = M (PH)(PH)' because P is symmetric: the update keeps P exactly symmetric.
    return (
        w1 + k1 * ke,
        w2 + k2 * ke,
        p11 - k1 * ph1 + q,
        p12 - k1 * ph2,
        p22 - k2 * ph2 + q,
        k1,
        k2,
    )


def bound_trace(
    p11: Num, p12: Num, p22: Num, p0: float, trace_max: float
) -> tuple[Num, Num, Num, Num]:
    """Reset P to p0 I where trace(P) > trace_max; returns (p11, p12, p22, reset).

    ``reset`` is a bool (floats) or a bool array; the blend form serves both.
    """
    reset = (p11 + p22) > trace_max
    return (
        p11 + reset * (p0 - p11),
        p12 - reset * p12,
        p22 + reset * (p0 - p22),
        reset,
    )
