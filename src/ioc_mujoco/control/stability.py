"""Stability of the neural inverse optimal loop, per joint: a linear error model and its start.

Derivation (README "Stability diagnosis"). Per joint, with the plant's one-step input gain
b = T [D(q)^-1]_ii, the fixed input weight w'2, the law's gain gamma (1 for eq. 9, 1/2 for the
Hamiltonian's minimizer) and Pbar = K'PK, take the error state z = (e1, e2, d2, d1):

- e1 = q - q_ref, e2 = dq - dq_ref: the tracking errors;
- d1, d2: how far the identifier's uncontrolled predictions f1, f2 (eq. 35) lie from the
  plant's true next position q + T dq and next drift velocity.

The law (eq. 38) is u = -G [b12 (e1 + T e2 - d1) + b22 (e2 - d2)], G = gamma w'2 / (1 + J),
J = w'2^2 b22 / 2. An EKF step corrects a fraction lam = eta H'PH / (R + H'PH) of each neuron's
prediction error along its regressor H = [S, 1]. The prediction error of the velocity neuron is
d2 + (b - w'2) u; of a change of the plant's state, the sigmoid term w_j1 S(chi_j) already
predicts the share s = w_j1 S'(chi_j) (0 from zero weights, 1 once the slope is learned). So

    e1' = e1 + T e2,           e2' = (1 - b mu) e2 + b u   (mu: the joint's viscous damping),
    d2' = (1 - lam2) d2 + (lam2 w'2 + (1 - lam2 - s) b) u,
    d1' = (1 - lam1) d1 + (1 - s) T e2 + (T - w'1) b u.

The closed loop z' = (F + B c') z is predicted stable when its spectral radius is below 1;
that is the verdict of ``diagnose`` and ``ioc-mujoco check``. Two limits
check it against the earlier findings: for w'2 >> b and lam2 = 1 its bias mode is
gamma x / (1 + x/2) with x = w'2^2 b22, so eq. (9) needs x < 2 and the minimizer never
diverges this way; for w'2 = b the learned model is exact and both laws are stable at any x
(before the slope is learned, eq. 9 again needs x < 2). Besides the radius, the start
matters: the identifier starts from its initial weights, so f1 misses q by about q0 and the law
kicks hard. ``transient_peak`` runs the model
with slope 0 (nothing learned yet) and the torque limit from the scenario's start (time-varying
lam from the EKF's covariance recursion) and reports the largest speed. It is reported, not
part of the verdict: on the validation grid it flagged every slow-EKF run, none of which
diverged (README "Stability diagnosis").

b comes from the plant's mass matrix along the reference (``arm_model.input_gains``): a
testbed-side quantity the controller never sees. The condition is approximate (it neglects the
sigmoid terms' adaptation and the plant's nonlinearity); the README's confusion table counts
its misses and false alarms.
"""

from __future__ import annotations

import numpy as np

from ..paper.inverse_optimal import LAW_GAINS, pbar
from ..paper.rhonn import sigmoid
from ..scenario import Scenario

TRANSIENT_STEPS = 2000  # 2 s: the start's kick and ringing


def _ekf_gains(p0: float, q: float, r: float, eta: float, s: float, steps: int) -> list[float]:
    """lam_k = eta H'P_k H / (R + H'P_k H) along the EKF covariance recursion, H = [s, 1].

    Plain floats: a sweep diagnoses every run, and numpy's per-call cost would dominate.
    """
    p11, p12, p22 = p0, 0.0, p0
    out = []
    for _ in range(steps):
        ph1, ph2 = p11 * s + p12, p12 * s + p22
        hph = s * ph1 + ph2
        lam = eta * hph / (r + hph)
        if out and abs(lam - out[-1]) <= 1e-13 * lam:  # converged: the rest is the same
            return out + [lam] * (steps - len(out))
        out.append(lam)
        m = 1.0 / (r + hph)
        p11, p12, p22 = p11 - m * ph1 * ph1 + q, p12 - m * ph1 * ph2, p22 - m * ph2 * ph2 + q
    return out


def loop_model(
    T: float, b: float, mu: float, w1: float, w2: float, b12: float, b22: float, gain: float,
    lam1: float, lam2: float, slope: float = 1.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """(F, B, c): z' = F z + B u with u = c'z (before the torque limit), z = (e1, e2, d2, d1).

    mu is the joint's viscous damping: the speed error decays by b mu per step by itself.
    ``slope`` is w_j1 S'(chi_j), how much of a change of the state the sigmoid term already
    predicts: 0 at the start from zero weights, 1 once the EKF has learned the local slope.
    """
    F = np.array([
        [1.0, T, 0.0, 0.0],
        [0.0, 1.0 - b * mu, 0.0, 0.0],
        [0.0, 0.0, 1.0 - lam2, 0.0],
        [0.0, (1.0 - slope) * T, 0.0, 1.0 - lam1],
    ])  # fmt: skip
    B = np.array([0.0, b, lam2 * w2 + (1.0 - lam2 - slope) * b, (T - w1) * b])
    G = gain * w2 / (1.0 + 0.5 * w2 * w2 * b22)
    c = -G * np.array([b12, b12 * T + b22, -b22, -b12])
    return F, B, c


def spectral_radius(F: np.ndarray, B: np.ndarray, c: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(F + np.outer(B, c)))))


def transient_peak(
    T: float, b: float, mu: float, w1: float, w2: float, b12: float, b22: float, gain: float,
    lam1: list[float], lam2: list[float], z0: np.ndarray, dq_ref: np.ndarray, limit: float,
) -> float:  # fmt: skip
    """The largest |dq| of the error model (``loop_model``) from z0 under the torque limit."""
    e1, e2, d2, d1 = (float(v) for v in z0)
    G = gain * w2 / (1.0 + 0.5 * w2 * w2 * b22)
    ref = dq_ref.tolist()
    peak = abs(ref[0] + e2)
    for k in range(len(lam1)):
        l1, l2 = lam1[k], lam2[k]
        u = -G * (b12 * (e1 + T * e2 - d1) + b22 * (e2 - d2))
        u = -limit if u < -limit else (limit if u > limit else u)
        e1, e2, d2, d1 = (
            e1 + T * e2,
            (1.0 - b * mu) * e2 + b * u,
            (1.0 - l2) * d2 + (l2 * w2 + (1.0 - l2) * b) * u,
            (1.0 - l1) * d1 + T * e2 + (T - w1) * b * u,
        )
        peak = max(peak, abs(ref[min(k + 1, len(ref) - 1)] + e2))
        if not peak < 1e6:
            return float("inf")
        if k >= 200 and max(abs(e1), abs(e2), abs(d1), abs(d2)) < 1e-9:  # settled
            return float(max(peak, max(abs(v) for v in ref[k + 1 :]) if k + 1 < len(ref) else 0.0))
    return float(peak)


def diagnose(
    s: Scenario, gains: np.ndarray, gain_start: np.ndarray, damping: np.ndarray
) -> list[dict]:
    """Per joint: x = w'2^2 Pbar22, b / w'2 over the reference, the spectral radius (worst b),
    the start's peak speed, and whether the radius is below 1 (None: not the neural controller).

    ``gains``: b at samples along the reference, (m, n); ``gain_start``: b at the initial state;
    ``damping``: the joints' viscous damping (N m s/rad), (n,).
    """
    idf, ctl = s.identifier, s.control
    T = ctl.period
    gamma = LAW_GAINS[ctl.law]
    steps = min(TRANSIENT_STEPS, s.steps)
    t = np.arange(steps + 1) * T
    q_ref, dq_ref, _ = s.reference_at(t)
    out = []
    for i in range(s.n_joints):
        bar = pbar(np.array(ctl.P[i]), np.array(ctl.K[i]))
        b12, b22 = float(bar[0, 1]), float(bar[1, 1])
        w1, w2 = idf.w_fixed[i]
        x = w2 * w2 * b22
        entry = {"joint": i, "x": x, "ratio": [float(gains[:, i].min() / w2),
                                               float(gains[:, i].max() / w2)]}  # fmt: skip
        if ctl.kind != "inverse_optimal":
            out.append({**entry, "radius": None, "peak_speed": None, "holds": None})
            continue
        beta, mu = idf.beta[i], float(damping[i])
        q0, dq0 = s.plant.initial_q[i], s.plant.initial_dq[i]
        s1 = float(sigmoid(q0, idf.alpha, beta, idf.gamma))
        s2 = float(sigmoid(dq0, idf.alpha, beta, idf.gamma))
        lam1 = _ekf_gains(idf.P0[i], idf.Q[i], idf.R[i], idf.eta[i][0], s1, steps)
        lam2 = _ekf_gains(idf.P0[i], idf.Q[i], idf.R[i], idf.eta[i][1], s2, steps)
        # the worst b along the reference: its extremes and quantiles between them
        samples = np.quantile(gains[:, i], np.linspace(0.0, 1.0, 9))
        radius = max(
            spectral_radius(*loop_model(T, b, mu, w1, w2, b12, b22, gamma, lam1[-1], lam2[-1]))
            for b in samples
        )
        (w11, w12), (w21, w22) = idf.initial_weights[i]
        f1 = w11 * s1 + w12 + w1 * dq0
        f2 = w21 * s2 + w22
        z0 = np.array([q0 - q_ref[0, i], dq0 - dq_ref[0, i], dq0 - f2, q0 + T * dq0 - f1])
        limit = s.plant.torque_limit[i]
        peak = transient_peak(T, float(gain_start[i]), mu, w1, w2, b12, b22, gamma, lam1, lam2,
                              z0, dq_ref[:, i], limit)  # fmt: skip
        holds = bool(radius < 1.0)
        out.append({**entry, "radius": radius, "peak_speed": peak, "holds": holds})
    return out


def predicted_stable(diagnosis: list[dict]) -> bool | None:
    verdicts = [d["holds"] for d in diagnosis]
    return None if any(v is None for v in verdicts) else all(verdicts)


def format_diagnosis(s: Scenario, diagnosis: list[dict], joint_names: tuple[str, ...]) -> str:
    lines = [
        f"scenario {s.name}: linear error model of the neural loop per joint "
        f"(law {s.control.law}; predicted stable where its spectral radius is < 1)"
    ]
    for d, name in zip(diagnosis, joint_names, strict=True):
        lo, hi = d["ratio"]
        head = f"  {name}: x = w'2^2 Pbar22 = {d['x']:.4g}, b/w'2 = {lo:.3g}..{hi:.3g}"
        if d["holds"] is None:
            lines.append(head)
            continue
        verdict = "holds" if d["holds"] else "VIOLATED: expect divergence"
        lines.append(f"{head}, radius {d['radius']:.6f}, start peak {d['peak_speed']:.3g} "
                     f"rad/s  {verdict}")  # fmt: skip
    if s.control.kind != "inverse_optimal":
        lines.append(f"  (controller {s.control.kind}: the condition is about the neural law)")
    return "\n".join(lines)
