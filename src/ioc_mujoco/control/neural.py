"""The paper's controller: decentralized RHONN identifier + EKF + inverse optimal law, per joint.

Order within one control period k, joint i (plant state chi_k = [q_k, dq_k] measured):
1. identification error e_k = chi_k - x_k, x_k being the prediction made at k-1 (eq. 32);
2. EKF update of each neuron's weights with H_{k-1} = [S(chi_{j,k-1}), 1] (eq. 32-33);
3. control model f, g at chi_k with the new weights (eq. 35), law u_k (eq. 38), clipped to the
   actuator limits;
4. prediction x_{k+1} = f + g u_k with the torque actually applied (eq. 37);
5. Theorem 1's terms V, dV, y'u, l on the model (see ``inverse_optimal.cost_terms``).

State is kept in Python floats: at two neurons of two weights per joint, per-call overhead, not
arithmetic, is the cost, and floats beat small numpy arrays by an order of magnitude (measured).
"""

from __future__ import annotations

import math

import numpy as np

from ..columns import Columns
from ..paper.ekf import bound_trace, ekf_update
from ..paper.inverse_optimal import LAW_GAINS, control, cost_terms, pbar
from ..paper.rhonn import sigmoid
from ..scenario import Scenario
from .protocol import DIAGNOSTICS, Builtin

# Diagnostic columns this controller appends to each step's row, per joint (protocol.DIAGNOSTICS).
COLUMNS = DIAGNOSTICS


class InverseOptimalNeural(Builtin):
    """RHONN + EKF identifier feeding the inverse optimal tracking law, one subsystem per joint."""

    def __init__(self, scenario: Scenario, torque_limit: tuple[float, ...]):
        idf, ctl = scenario.identifier, scenario.control
        self.n = scenario.n_joints
        self.period = ctl.period
        self.alpha, self.gamma = idf.alpha, idf.gamma
        self.beta = list(idf.beta)
        self.w_fixed = [tuple(w) for w in idf.w_fixed]
        self.eta = [tuple(e) for e in idf.eta]
        self.p0, self.q, self.r = list(idf.P0), list(idf.Q), list(idf.R)
        self.trace_max = idf.trace_max
        self.gain = LAW_GAINS[ctl.law]
        bars = [pbar(np.array(P), np.array(K)) for P, K in zip(ctl.P, ctl.K, strict=True)]
        self.pbar = [(float(b[0, 0]), float(b[0, 1]), float(b[1, 1])) for b in bars]
        self.limit = [float(x) for x in torque_limit]
        self._x0 = [tuple(x) for x in idf.initial_state]
        self._w0 = [tuple(w) for neuron in idf.initial_weights for w in neuron]
        self.reset()

    def _restart(self) -> None:
        n = self.n
        self.x = [list(x) for x in self._x0]  # predictions x_k per joint [x1, x2]
        self.w = [list(w) for w in self._w0]  # per joint and neuron: [w_j1, w_j2], index 2i+j
        self.P = [[self.p0[i], 0.0, self.p0[i]] for i in range(n) for _ in (0, 1)]
        self.h_prev: list[float] | None = None  # S(chi_{j,k-1}) per neuron; None before step 0
        self.resets = [0] * (2 * n)

    def _identify(self, q: list[float], dq: list[float], row: list[float]) -> list[float]:
        """Steps 1-2 for all joints; appends x, e, w, trace(P); returns S(chi) per neuron."""
        a, g = self.alpha, self.gamma
        s_now = []
        for i in range(self.n):
            chi = (q[i], dq[i])
            x = self.x[i]
            e = (chi[0] - x[0], chi[1] - x[1])
            for j in (0, 1):
                nj = 2 * i + j
                if self.h_prev is not None:
                    w, P = self.w[nj], self.P[nj]
                    w0, w1, p11, p12, p22, _, _ = ekf_update(
                        w[0],
                        w[1],
                        P[0],
                        P[1],
                        P[2],
                        self.h_prev[nj],
                        1.0,
                        e[j],
                        self.eta[i][j],
                        self.q[i],
                        self.r[i],
                    )
                    p11, p12, p22, reset = bound_trace(p11, p12, p22, self.p0[i], self.trace_max)
                    self.resets[nj] += reset
                    self.w[nj] = [w0, w1]
                    self.P[nj] = [p11, p12, p22]
                s_now.append(sigmoid(chi[j], a, self.beta[i], g, math.tanh))
            w1, w2 = self.w[2 * i], self.w[2 * i + 1]
            row += (
                x[0],
                x[1],
                e[0],
                e[1],
                w1[0],
                w1[1],
                w2[0],
                w2[1],
                self.P[2 * i][0] + self.P[2 * i][2],
                self.P[2 * i + 1][0] + self.P[2 * i + 1][2],
            )
        self.h_prev = s_now
        return s_now

    def step(
        self,
        q: list[float],
        dq: list[float],
        ref_now: tuple[list[float], list[float]],
        ref_next: tuple[list[float], list[float]],
        row: list[float],
    ) -> list[float]:
        """One control period: returns the applied torques and appends the diagnostics to row.

        The cost terms (V, dV, yu, l per joint) follow the identifier columns of all joints.
        """
        s = self._identify(q, dq, row)
        u_all = []
        for i in range(self.n):
            wf1, wf2 = self.w_fixed[i]
            b11, b12, b22 = self.pbar[i]
            w1, w2 = self.w[2 * i], self.w[2 * i + 1]
            f1 = w1[0] * s[2 * i] + w1[1] + wf1 * dq[i]
            f2 = w2[0] * s[2 * i + 1] + w2[1]
            rn1, rn2 = ref_next[0][i], ref_next[1][i]
            u = control(f1, f2, rn1, rn2, wf2, b11, b12, b22, self.gain)
            lim = self.limit[i]
            u = -lim if u < -lim else (lim if u > lim else u)  # a NaN stays NaN
            self.x[i] = [f1, f2 + wf2 * u]
            row += cost_terms(
                q[i],
                dq[i],
                ref_now[0][i],
                ref_now[1][i],
                f1,
                f2,
                rn1,
                rn2,
                wf2,
                b11,
                b12,
                b22,
                u,
            )
            u_all.append(u)
        return u_all

    def observe(self, q: list[float], dq: list[float], row: list[float]) -> None:
        """The last state of a run: identify only, no control; cost columns are NaN."""
        self._identify(q, dq, row)
        row += [math.nan] * (4 * self.n)

    def columns(self) -> Columns:
        """Its diagnostics in each row: ``column_names``, read back by ``split_columns``."""
        return neural_columns(self.n)


def column_names(n: int) -> list[str]:
    """Names of the controller's row columns, in the order ``step`` appends them."""
    ident = [f"{c}[{i}]" for i in range(n) for c in COLUMNS[:10]]
    cost = [f"{c}[{i}]" for i in range(n) for c in COLUMNS[10:]]
    return ident + cost


def split_columns(part: np.ndarray) -> dict[str, np.ndarray]:
    """The controller's columns of S rows (S, 14 n) as a Result's arrays: per joint the
    identifier's x̂, error and trace P per neuron (S, n, 2), its weights (S, n, 2, 2) and
    Theorem 1's terms V, dV, y'u, l (S, n)."""
    s, n = len(part), part.shape[1] // len(COLUMNS)
    ident = part[:, : 10 * n].reshape(s, n, 10)
    cost = part[:, 10 * n :].reshape(s, n, 4)
    return {
        "xhat": ident[:, :, 0:2],
        "ident_error": ident[:, :, 2:4],
        "weights": ident[:, :, 4:8].reshape(s, n, 2, 2),
        "ptrace": ident[:, :, 8:10],
        "V": cost[:, :, 0],
        "dV": cost[:, :, 1],
        "yu": cost[:, :, 2],
        "l": cost[:, :, 3],
    }


def neural_columns(n: int) -> Columns:
    return Columns("neural", tuple(column_names(n)), split_columns)
