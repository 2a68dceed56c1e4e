"""Linear models of the closed loops, for the stability verdict (``verdict``, ``ioc-mujoco check``).

The neural loop (docs/stability.md derives it). Joint i's error state is (e1, e2, d2, d1):
e1 = q - q_ref and e2 = dq - dq_ref are the tracking errors; d1 = q + T dq - f1 and d2 = dq - f2
are how far the identifier's uncontrolled predictions f1, f2 (eq. 35) lie from the plant's
next position and its persistent speed. The law (eq. 38) is

    u = -G [Pbar12 (e1 + T e2 - d1) + Pbar22 (e2 - d2)],  G = gamma w'2 / (1 + J),

gamma = 1 for eq. (9) and 1/2 for the Hamiltonian's minimizer. The arm over one control period
is its discrete linearization [e1, e2]' = A [e1, e2] + B u (``arms.linearize``: mass matrix,
gravity, Coriolis, damping and the coupling of every joint). With Dq, Dv the increments of
position and speed over the period and eps = Dq - T dq, one EKF step (eq. 32) removes the
fraction lam = eta H'PH / (R + H'PH) of each neuron's prediction error along H = [S, 1], and the
sigmoid term w_j1 S(chi_j) follows a change of chi_j with its slope s = w_j1 S'(chi_j), so

    d2' = (1 - lam2) d2 + (1 - s2 - lam2) Dv + lam2 w'2 u,
    d1' = (1 - lam1) d1 + (1 - s1) T e2 + (1 - s1 - lam1) eps + (T - w'1) Dv.

The prediction error of the speed neuron is d2 + Dv - w'2 u: where w'2 is not the plant's input
gain b, the bias weight absorbs (b - w'2) u every step, which is the loop that diverges literal
Table II. lam comes from the EKF's own covariance recursion driven along the reference, trace
resets included (``ekf_gain_path``): the gains the filter will have, not a constant.

Two closed forms check it (tests/test_stability.py): for w'2 >> b and lam = 1 the bias mode is
gamma x / (1 + x/2) with x = w'2^2 Pbar22 (DOMAIN finding 1: eq. 9 needs x < 2); for w'2 = b and
a learned slope (s = 1) the model is exact and the loop is stable at any x.

The baselines' loops (``pd_loop``): PD and PID with the same hold, on the same A and B.
"""

from __future__ import annotations

import numpy as np

from ..arms.linearize import maps_along
from ..paper.inverse_optimal import LAW_GAINS, pbar
from ..paper.rhonn import sigmoid
from ..scenario import Scenario

SAMPLES = 24  # poses along the reference where the arm is linearized
START_S = 1.0  # the start transient's span: the linear model covers the run after it
PIECE = 20_000  # steps of the reference at a time, for the EKF's gains
# A mode that grows or decays by less than e^CLOSE over the run after the start is too close
# to 1 to call: whether it diverges depends on its amplitude, which the model does not know.
CLOSE = 3.0
FLIP_ANGLE = 2.0 * np.pi / 3.0  # a mode turning by more than this per step flips its sign


def ekf_gain_path(
    chi: np.ndarray,
    p0: float,
    q: float,
    r: float,
    eta: float,
    alpha: float,
    beta: float,
    gamma: float,
    trace_max: float,
    fast=None,
    state: list[float] | None = None,
) -> tuple[np.ndarray, int]:
    """lam_k = eta H_k'P_k H_k / (R + H_k'P_k H_k) along the EKF recursion (eq. 32-33) driven by
    the neuron's input chi_k (H_k = [S(chi_k), 1]), and the number of trace resets.

    P's recursion does not depend on the weights, only on the inputs it sees: driven by the
    reference, it is the gain the filter will have while the arm tracks. ``state``: P's upper
    triangle [p11, p12, p22], carried from one piece of the inputs to the next (updated in
    place; None: P(0) = p0 I). ``fast``: the same recursion compiled
    (``run.kernel.ekf_gain_path``), used where it is given and built.
    """
    hs = sigmoid(np.asarray(chi, dtype=float), alpha, beta, gamma)
    state = [p0, 0.0, p0] if state is None else state
    done = fast(hs, p0, q, r, eta, trace_max, state) if fast is not None else None
    if done is not None:
        return done
    p11, p12, p22 = state
    out, resets = [], 0
    # ekf_update and bound_trace, inlined (P's part only): through their calls a run's
    # 20,000 steps per neuron cost three times as much
    for h in hs.tolist():
        ph1, ph2 = p11 * h + p12, p12 * h + p22
        m = 1.0 / (r + h * ph1 + ph2)
        out.append(eta * (h * ph1 + ph2) * m)  # H'K = H'PH / (R + H'PH)
        p11, p12, p22 = p11 - m * ph1 * ph1 + q, p12 - m * ph1 * ph2, p22 - m * ph2 * ph2 + q
        if p11 + p22 > trace_max:
            p11, p12, p22 = p0, 0.0, p0
            resets += 1
    state[:] = [p11, p12, p22]
    return np.array(out), resets


def law_gains(w2: np.ndarray, b12: np.ndarray, b22: np.ndarray, gain: float, T: float):
    """C: u = C z for z = (e1, e2, d2, d1) stacked by block (eq. 38, linear in the errors)."""
    G = gain * w2 / (1.0 + 0.5 * w2 * w2 * b22)
    return np.hstack(
        [np.diag(-G * b12), np.diag(-G * (b12 * T + b22)), np.diag(G * b22), np.diag(G * b12)]
    )


def neural_loop(
    A: np.ndarray,
    B: np.ndarray,
    T: float,
    w1: np.ndarray,
    w2: np.ndarray,
    b12: np.ndarray,
    b22: np.ndarray,
    gain: float,
    lam1: np.ndarray,
    lam2: np.ndarray,
    s1: np.ndarray,
    s2: np.ndarray,
) -> np.ndarray:
    """The one-step map M of z = (e1, e2, d2, d1) (4n): z' = M z, for the arm's (A, B) (2n, 2n x n).

    Every other argument holds one number per joint (module docstring).
    """
    n = len(w2)
    eye, zero = np.eye(n), np.zeros((n, n))
    C = law_gains(w2, b12, b22, gain, T)
    # the arm's state (e1, e2) as a map of z, and its next value
    X = np.hstack([np.eye(2 * n), np.zeros((2 * n, 2 * n))])
    Xn = A @ X + B @ C
    dq_ = Xn[:n] - X[:n]  # Dq over the period, as a map of z
    dv = Xn[n:] - X[n:]
    e2 = X[n:]
    eps = dq_ - T * e2
    d2 = np.hstack([zero, zero, eye, zero])
    d1 = np.hstack([zero, zero, zero, eye])
    col = lambda v: v[:, None]  # noqa: E731 - per-joint numbers scale rows
    d2n = col(1 - lam2) * d2 + col(1 - s2 - lam2) * dv + col(lam2 * w2) * C
    d1n = col(1 - lam1) * d1 + col((1 - s1) * T) * e2 + col(1 - s1 - lam1) * eps + col(T - w1) * dv
    return np.vstack([Xn, d2n, d1n])


def euler_joint(T: float, b: float, mu: float) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of one joint as the paper's Euler model sees it (eq. 36): inertia T/b, damping mu."""
    return np.array([[1.0, T], [0.0, 1.0 - b * mu]]), np.array([[0.0], [b]])


def spectral_radius(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def pd_loop(
    A: np.ndarray, B: np.ndarray, kp: np.ndarray, kd: np.ndarray, ki: np.ndarray, T: float
) -> np.ndarray:
    """The one-step map of (e1, e2[, integral of e1]) under u = -kp e1 - kd e2 [- ki I] held over
    the period (the baselines' PD and PID, about the reference, gravity left to the integral)."""
    n = len(kp)
    with_i = bool(np.any(ki > 0))
    K = np.hstack([np.diag(-kp), np.diag(-kd)])
    if not with_i:
        return A + B @ K
    M = np.zeros((3 * n, 3 * n))
    M[: 2 * n, : 2 * n] = A + B @ K
    M[: 2 * n, 2 * n :] = B @ np.diag(-ki)
    M[2 * n :, :n] = T * np.eye(n)
    M[2 * n :, 2 * n :] = np.eye(n)
    return M


def linearizations(s: Scenario, model, lay, times: np.ndarray) -> list:
    """(A, B) of the arm over one control period at the reference's poses at ``times``."""

    q, dq, _ = s.reference_at(times)
    return maps_along(model, lay, q, dq, int(round(s.control.period / s.plant.timestep)))


def linear_part(s: Scenario, model, lay, fast=None) -> dict:
    """The linear model's figures for the neural loop on the arm ``model`` (its ``lay``out).

    The radius is the worst over the run (the arm linearized at SAMPLES poses of the
    reference after the start, each with the EKF gains of that step) for two slopes of the
    sigmoid terms: s = 0 (nothing learned) and s = 1 (the local slope learned). Where the
    sigmoid weights settle lies between; the loop is called stable when either end is.
    ``radius`` is the smaller of the two. Per joint: x, b/w'2, the EKF gains' range and resets.
    ``fast``: the compiled EKF recursion (``ekf_gain_path``).
    """
    idf, ctl = s.identifier, s.control
    T, n, steps = ctl.period, s.n_joints, s.steps
    ks = np.unique(np.linspace(min(steps, int(round(START_S / T))), steps, SAMPLES).astype(int))
    # the gains at the samples, the reference taken a piece at a time: memory stays constant
    # whatever the duration
    lam = np.empty((2, n, len(ks)))
    resets = np.zeros((2, n), dtype=int)
    states = [[None, None] for _ in range(n)]
    for lo in range(0, steps + 1, PIECE):
        hi = min(lo + PIECE, steps + 1)
        q_ref, dq_ref, _ = s.reference_at(np.arange(lo, hi) * T)
        here = (ks >= lo) & (ks < hi)
        for i in range(n):
            for j, chi in enumerate((q_ref[:, i], dq_ref[:, i])):
                if states[i][j] is None:
                    states[i][j] = [idf.P0[i], 0.0, idf.P0[i]]
                got, count = ekf_gain_path(
                    chi,
                    idf.P0[i],
                    idf.Q[i],
                    idf.R[i],
                    idf.eta[i][j],
                    idf.alpha,
                    idf.beta[i],
                    idf.gamma,
                    idf.trace_max,
                    fast,
                    states[i][j],
                )
                lam[j, i, here] = got[ks[here] - lo]
                resets[j, i] += count
    w = np.array(idf.w_fixed)
    bars = [pbar(np.array(P), np.array(K)) for P, K in zip(ctl.P, ctl.K, strict=True)]
    b12 = np.array([b[0, 1] for b in bars])
    b22 = np.array([b[1, 1] for b in bars])
    gain = LAW_GAINS[ctl.law]
    radii = {0.0: [], 1.0: []}
    gains, flip = [], True
    for m, (A, B) in enumerate(linearizations(s, model, lay, ks * T)):
        for slope, out in radii.items():
            sl = np.full(n, slope)
            M = neural_loop(
                A, B, T, w[:, 0], w[:, 1], b12, b22, gain, lam[0, :, m], lam[1, :, m], sl, sl
            )
            ev = np.linalg.eigvals(M)
            out.append(float(np.max(np.abs(ev))))
            if slope == 1.0:  # is every growing mode a step-to-step sign flip?
                flip &= bool(np.all(np.abs(np.angle(ev[np.abs(ev) > 1.0])) > FLIP_ANGLE))
        gains.append(np.diag(B[n:]))
    gains = np.array(gains)
    joints = [
        {
            "joint": i,
            "x": float(w[i, 1] ** 2 * b22[i]),
            "ratio": [float(gains[:, i].min() / w[i, 1]), float(gains[:, i].max() / w[i, 1])],
            "lam": [float(lam[:, i].min()), float(lam[:, i].max())],
            "resets": int(resets[:, i].sum()),
        }
        for i in range(n)
    ]
    worst = {slope: float(max(r)) for slope, r in radii.items()}
    span = max(steps - min(steps, int(round(START_S / T))), 1)
    return {
        "margin": float(np.expm1(CLOSE / span)),
        "radius": min(worst.values()),
        "radius_unlearned": worst[0.0],
        "radius_learned": worst[1.0],
        "joints": joints,
        "w2_below_b": any(d["ratio"][1] > 1.0 for d in joints),
        "flip_only": flip,
    }


def linear_call(lin: dict) -> tuple[bool | None, str]:
    """The linear model's own call: True stable, False unstable, None (and why) not covered.

    Where some joint has w'2 below b, the bias loop's model is not reliable above 1: it
    calls loops that track unstable (docs/stability.md). There, when every growing mode at the
    learned slope is a step-to-step sign flip (the bias weight over-correcting (b - w'2) u),
    the grids show no divergence: the flip either does not arise or the torque limit holds it
    to a chatter of +-limit, which moves the joint by about b limit T per step. That is called
    stable; any other growing mode there is no call.
    """
    r, margin = lin["radius"], lin["margin"]
    if r < 1.0 - margin:
        return True, f"linear model: spectral radius {r:.6f} < 1"
    if r <= 1.0 + margin:
        return None, (
            f"linear model: spectral radius {r:.6f}, too close to 1 to call (its mode "
            f"changes by less than e^{CLOSE:g} over the run)"
        )
    if lin["w2_below_b"] and lin["flip_only"]:
        return True, (
            f"linear model: w'2 below b, spectral radius {r:.6f} > 1 from step-to-step "
            "sign flips only, which the torque limits bound"
        )
    if lin["w2_below_b"]:
        return None, (
            f"linear model: spectral radius {r:.6f} > 1, but w'2 lies below b on a "
            "joint, where the model is not reliable"
        )
    return False, f"linear model: spectral radius {r:.6f} > 1"
