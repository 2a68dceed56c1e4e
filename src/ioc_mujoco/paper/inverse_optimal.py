"""Discrete-time inverse optimal tracking law of the paper, eq. (6)-(19) and (35)/(38).

The control model of joint i is the identifier written in the plant state chi = [chi1, chi2],
eq. (35):

    f = [w1_1 S(chi1) + w1_2 + w'1 chi2 ;  w2_1 S(chi2) + w2_2],   g = [0 ; w'2]

and Pbar = K' P K (eq. 6). Functions take Pbar's upper triangle (b11, b12, b22) and work on floats
and elementwise on numpy arrays.

A finding, checked in tests/test_inverse_optimal.py: with V of eq. (6) and L = l(x) + u'u of
eq. (18), the Hamiltonian (4) is H(u) = l/2 + (1 + J) u^2 + h u, whose minimizer is
u* = -(1/2) (1 + J)^-1 h, half of the printed eq. (9). The printed law u = -(1 + J)^-1 h is the
passivity feedback u = -y of Theorem 1, and it minimizes (4) for the state-dependent control weight
R(x) = (1 - J)/2, which is positive, and so meaningful, only where J < 1. ``gain`` selects between
them: 1.0 is eq. (9) as printed, 0.5 the minimizer with R = I.
"""

from __future__ import annotations

import numpy as np

LAW_GAINS = {"eq9": 1.0, "hamiltonian_min": 0.5}

# Every function below is elementwise arithmetic: Python floats in the 1 kHz loop, numpy arrays
# of any shape in tests and batches.
Num = float | np.ndarray


def pbar(P: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pbar = K' P K (Theorem 1)."""
    return K.T @ P @ K


def quad(e1: Num, e2: Num, b11: Num, b12: Num, b22: Num) -> Num:
    """e' Pbar e for a 2-vector e."""
    return b11 * e1 * e1 + 2.0 * b12 * e1 * e2 + b22 * e2 * e2


def storage(e1: Num, e2: Num, b11: Num, b12: Num, b22: Num) -> Num:
    """Storage function (6): V = 1/2 e' Pbar e with e = chi - chi_ref."""
    return 0.5 * quad(e1, e2, b11, b12, b22)


def h_and_j(
    f1: Num, f2: Num, r1: Num, r2: Num, g2: Num, b11: Num, b12: Num, b22: Num
) -> tuple[Num, Num]:
    """h = g' Pbar (f - chi_ref_{k+1}) (16) and J = 1/2 g' Pbar g (17) for g = [0, g2]."""
    h = g2 * (b12 * (f1 - r1) + b22 * (f2 - r2))
    j = 0.5 * g2 * g2 * b22
    return h, j


def control(
    f1: Num, f2: Num, r1: Num, r2: Num, g2: Num, b11: Num, b12: Num, b22: Num, gain: float = 1.0
) -> Num:
    """u = -gain (1 + J)^-1 h, eq. (9)/(38) for gain = 1."""
    h, j = h_and_j(f1, f2, r1, r2, g2, b11, b12, b22)
    return -gain * h / (1.0 + j)


def cost_terms(
    chi1: Num,
    chi2: Num,
    rk1: Num,
    rk2: Num,
    f1: Num,
    f2: Num,
    rn1: Num,
    rn2: Num,
    g2: Num,
    b11: Num,
    b12: Num,
    b22: Num,
    u: Num,
) -> tuple[Num, Num, Num, Num]:
    """Theorem 1's terms on the identifier model for the torque u actually applied.

    (rk1, rk2) is the reference at step k and (rn1, rn2) at step k+1. Returns (V, dV, yu, l):
    - V  = V(chi_k, ref_k), eq. (6);
    - dV = V(f + g u, ref_{k+1}) - V, the left side of (8) on the model;
    - yu = y'u with y = h + J u, eq. (7), the right side of (8);
    - l  = -[(f - ref_{k+1})' Pbar (f - ref_{k+1}) - (chi_k - ref_k)' Pbar (chi_k - ref_k)],
      eq. (19) with the sign typo of (10) corrected; (10) holds where l >= 0.
    Algebraically dV = yu - l/2, so (10) implies (8).
    """
    v = storage(chi1 - rk1, chi2 - rk2, b11, b12, b22)
    h, j = h_and_j(f1, f2, rn1, rn2, g2, b11, b12, b22)
    e1 = f1 - rn1
    e2 = f2 + g2 * u - rn2
    dv = storage(e1, e2, b11, b12, b22) - v
    yu = (h + j * u) * u
    ell = 2.0 * v - quad(e1, f2 - rn2, b11, b12, b22)
    return v, dv, yu, ell


def hamiltonian(
    u: Num,
    chi1: Num,
    chi2: Num,
    rk1: Num,
    rk2: Num,
    f1: Num,
    f2: Num,
    rn1: Num,
    rn2: Num,
    g2: Num,
    b11: Num,
    b12: Num,
    b22: Num,
    r_weight: float = 1.0,
) -> Num:
    """Discrete Hamiltonian (4) on the model: L + V(x_{k+1}) - V(x_k), L = l + R u^2 (18)."""
    _, dv, _, ell = cost_terms(chi1, chi2, rk1, rk2, f1, f2, rn1, rn2, g2, b11, b12, b22, u)
    return ell + r_weight * u * u + dv
