"""Decentralized series-parallel RHONN identifier of the paper, eq. (25), (28), (37).

Pure arithmetic on numbers: every function works elementwise on Python floats (the 1 kHz loop)
and on numpy arrays of any shape (the batched loop, tests). Joint i has two neurons:

    x1_{i,k+1} = w1_{i1,k} S(chi1_{i,k}) + w1_{i2,k} + w'1_i chi2_{i,k}     (37)
    x2_{i,k+1} = w2_{i1,k} S(chi2_{i,k}) + w2_{i2,k} + w'2_i u_{i,k}

so for each neuron j the regressor is H_j = [S(chi_j), 1] (eq. 33) and the fixed term is w'_j psi_j.
"""

from __future__ import annotations

import numpy as np

# Every function below is elementwise arithmetic: Python floats in the 1 kHz loop, numpy arrays
# of any shape in tests and batches.
Num = float | np.ndarray


def sigmoid(x: Num, alpha: float, beta: float, gamma: float, tanh=np.tanh) -> Num:
    """S(x) = alpha / (1 + exp(-beta x)) - gamma (section IV-B).

    Written with tanh, which equals the logistic form exactly in real arithmetic and never
    overflows, whatever x a diverging plant produces. Pass ``math.tanh`` for Python floats.
    """
    return alpha * 0.5 * (1.0 + tanh(0.5 * beta * x)) - gamma


def sigmoid_slope(x: Num, alpha: float, beta: float, gamma: float, tanh=np.tanh) -> Num:
    """dS/dx, for linearizations and tests."""
    t = tanh(0.5 * beta * x)
    return alpha * beta * 0.25 * (1.0 - t * t)


def predict(w1: Num, w2: Num, s: Num, w_fixed: Num, psi: Num) -> Num:
    """One neuron's one-step prediction, eq. (37): w1 S(chi_j) + w2 + w' psi."""
    return w1 * s + w2 + w_fixed * psi
