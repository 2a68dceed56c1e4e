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
# The model samples at most this many periods after the start (and each plant an event starts):
# the EKF's gains are walked up to the last sample, so this bounds the verdict's cost for any
# duration (200 s: a periodic reference repeats many times within it).
HORIZON = 200_000
START_S = 1.0  # the start transient's span: the linear model covers the run after it
PIECE = 20_000  # steps of the reference at a time, for the EKF's gains
# the slopes between the two ends that the verdict models where both ends grow: a grid of 0.1,
# the same slope on every joint
BETWEEN = tuple(k / 10 for k in range(1, 10))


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
    """The one-step map M of z = (e1, e2, d2, d1) (4n): z' = M z, for the arm's (A, B) (2n, 2n x n),
    without a chain and with the reference frozen (``neural_map``'s M).

    Every other argument holds one number per joint (module docstring).
    """
    return neural_map(A, B, T, w1, w2, b12, b22, gain, lam1, lam2, s1, s2)["M"]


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


def ekf_gains(s: Scenario, ks: np.ndarray, fast=None) -> tuple[np.ndarray, np.ndarray]:
    """The EKF's gains lam (2 neurons, n joints, len(ks)) at the steps ``ks`` and each neuron's
    trace resets over the run (2, n), the reference taken a piece at a time: memory stays
    constant whatever the duration. ``fast``: the compiled recursion (``ekf_gain_path``)."""
    idf, T, n, steps = s.identifier, s.control.period, s.n_joints, s.steps
    lam = np.empty((2, n, len(ks)))
    resets = np.zeros((2, n), dtype=int)
    states = [[None, None] for _ in range(n)]
    last = int(np.max(ks)) if len(ks) else 0  # the walk ends at the last sample
    for lo in range(0, last + 1, PIECE):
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
    return lam, resets


def linear_part(
    s: Scenario,
    ks: np.ndarray,
    maps: list,
    fast=None,
    sense=None,
    actuate=None,
    slopes: tuple[float, ...] = (0.0, 1.0),
    between: bool = False,
) -> dict:
    """The linear model's figures for the neural loop, the arm's (A, B) ``maps`` at the steps
    ``ks`` and the chain's blocks (``sense_blocks``, ``actuate_blocks``; None: ideal).

    The radius is the worst over the samples (each with the EKF gains of its step) for two
    slopes of the sigmoid terms: s = 0 (nothing learned) and s = 1 (the local slope learned).
    Where the sigmoid weights settle lies between; the loop is called stable when either end
    is: ``radius`` is the smaller of the two, ``slope`` its end, ``models`` each sample's
    ``neural_map`` at both ends. ``between``: where both ends grow, the slopes BETWEEN too,
    and ``slope`` the one with the smallest radius if that is below 1. Per joint: x, b/w'2, the
    EKF gains' range and resets. ``fast``: the compiled EKF recursion (``ekf_gain_path``).
    ``slopes``: the slopes modelled (both ends at least); ``radius_by_slope`` has the worst
    radius at each.
    """
    idf, ctl = s.identifier, s.control
    T, n, steps = ctl.period, s.n_joints, s.steps
    lam, resets = ekf_gains(s, ks, fast)
    w = np.array(idf.w_fixed)
    bars = [pbar(np.array(P), np.array(K)) for P, K in zip(ctl.P, ctl.K, strict=True)]
    b12 = np.array([b[0, 1] for b in bars])
    b22 = np.array([b[1, 1] for b in bars])
    gain = LAW_GAINS[ctl.law]
    models: dict = {}
    worst: dict = {}
    alternating = True

    def model_at(slope: float) -> None:
        nonlocal alternating
        sl = np.full(n, slope)
        got, radii = [], []
        for m, (A, B) in enumerate(maps):
            one = neural_map(
                A, B, T, w[:, 0], w[:, 1], b12, b22, gain, lam[0, :, m], lam[1, :, m], sl, sl,
                sense, actuate,
            )  # fmt: skip
            got.append(one)
            ev = np.linalg.eigvals(one["M"])
            radii.append(float(np.max(np.abs(ev))))
            if slope == 1.0:  # the learned slope, where the bias weight over-corrects
                alternating &= alternates(ev)
        models[slope], worst[slope] = got, max(radii)

    for slope in slopes:
        model_at(float(slope))
    slope = min((0.0, 1.0), key=worst.get)  # the verdict's model: the better end
    if between and worst[slope] >= 1.0:
        for inner in BETWEEN:
            if inner not in models:
                model_at(inner)
        inner = min(BETWEEN, key=worst.get)
        if worst[inner] < 1.0:
            slope = inner
    gains = np.array([np.diag(B[n:]) for _, B in maps])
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
    return {
        "span": max(steps - min(steps, int(round(START_S / T))), 1),
        "radius": worst[slope],
        "radius_unlearned": worst[0.0],
        "radius_learned": worst[1.0],
        "slope": slope,
        "radius_by_slope": worst,
        "joints": joints,
        "w2_below_b": any(d["ratio"][1] > 1.0 for d in joints),
        "alternating": alternating,
        "models": models,
        "maps": maps,
    }


def alternates(ev: np.ndarray) -> bool:
    """Whether every growing mode among the eigenvalues ``ev`` is real and negative: a
    sequence whose sign alternates from one period to the next (period 2)."""
    big = ev[np.abs(ev) > 1.0]
    return bool(np.all((big.real < 0.0) & (np.abs(big.imag) <= 1e-9 * np.abs(big))))


def sample_steps(s: Scenario) -> np.ndarray:
    """SAMPLES steps from the start's end to the run's end (at most HORIZON periods on), where
    the arm is linearized."""
    T, steps = s.control.period, s.steps
    first = min(steps, int(round(START_S / T)))
    return np.unique(np.linspace(first, min(steps, first + HORIZON), SAMPLES).astype(int))


def linear_call(lin: dict) -> tuple[bool | None, str]:
    """The linear model's own call, without the start: True stable (radius below 1), False
    unstable (above 1), None where w'2 lies below b on a joint and the radius is above 1 (the
    bias weight over-correcting, which the torque limit, outside the model, may hold)."""
    r = lin["radius"]
    if r < 1.0:
        return True, f"linear model: spectral radius {r:.6f} < 1"
    if lin["w2_below_b"]:
        return None, (
            f"linear model: spectral radius {r:.6f} > 1, with w'2 below b on a joint, "
            "where the torque limit may hold the growing mode"
        )
    return False, f"linear model: spectral radius {r:.6f} > 1"


# ------------------------------------------------------------- the plant that runs, and its chain
#
# The signal chain (run/chain.py) works once per control period, and each of its linear stages is
# an exact discrete system: a velocity from the backward difference of the positions, its
# first-order filter, a delay of d periods (d registers), the drive's gain and its first-order
# lag. Each side is written as y = C s + D x, s' = A s + B x. Its nonlinear stages stay out of the
# matrices: backlash and the encoder's quantization are bounded measurement errors (the play
# operator's output lies within half the gap of its input, a count within one quantum), which
# enter the predicted error; the torque rate limit and the DC motor's torque-speed limits are
# saturations, like the torque limit, which only the start run exercises.


def sense_blocks(n: int, T: float, velocity: int, alpha: float, delay: int):
    """(A, B, C, D) of the sense side, from the true (q, dq) (2n) to what the controller reads
    (2n). ``velocity``: 0 true, 1 backward difference, 2 filtered difference (gain ``alpha`` per
    period); ``delay``: the measurement's age in periods (``run/chain.ChainState.sense``)."""
    eye, zero = np.eye(n), np.zeros((n, n))
    # the undelayed reading r = Cr s0 + Dr x, and the states s0 before the delay line
    if velocity == 0:
        A0, B0 = np.zeros((0, 0)), np.zeros((0, 2 * n))
        Cr, Dr = np.zeros((2 * n, 0)), np.eye(2 * n)
    elif velocity == 1:  # s0 = the last position read
        A0, B0 = zero.copy(), np.hstack([eye, zero])
        Cr = np.vstack([zero, -eye / T])
        Dr = np.block([[eye, zero], [eye / T, zero]])
    else:  # s0 = (the last position read, the filter's output)
        A0 = np.block([[zero, zero], [-alpha * eye / T, (1 - alpha) * eye]])
        B0 = np.block([[eye, zero], [alpha * eye / T, zero]])
        Cr = np.block([[zero, zero], [-alpha * eye / T, (1 - alpha) * eye]])
        Dr = np.block([[eye, zero], [alpha * eye / T, zero]])
    if delay == 0:
        return A0, B0, Cr, Dr
    m0, k = A0.shape[0], 2 * n
    size = m0 + k * delay
    A, B = np.zeros((size, size)), np.zeros((size, 2 * n))
    A[:m0, :m0], B[:m0] = A0, B0
    A[m0 : m0 + k, :m0], B[m0 : m0 + k] = Cr, Dr  # the newest register takes this reading
    for j in range(1, delay):  # and each older one the register before it
        A[m0 + j * k : m0 + (j + 1) * k, m0 + (j - 1) * k : m0 + j * k] = np.eye(k)
    C = np.zeros((k, size))
    C[:, m0 + (delay - 1) * k :] = np.eye(k)  # what is read: the reading ``delay`` periods old
    return A, B, C, np.zeros((k, 2 * n))


def actuate_blocks(gain: np.ndarray, delay: int, beta: np.ndarray | None):
    """(A, B, C, D) of the actuation side, from the command (n) to the torque at the joints (n):
    the drive's gain, ``delay`` periods, the first-order drive (gain ``beta`` per period; None:
    none) (``run/chain.ChainState.actuate``)."""
    n = len(gain)
    G = np.diag(gain)
    A, B = np.zeros((n * delay, n * delay)), np.zeros((n * delay, n))
    if delay:
        B[:n] = G
        for j in range(1, delay):
            A[j * n : (j + 1) * n, (j - 1) * n : j * n] = np.eye(n)
        C, D = np.zeros((n, n * delay)), np.zeros((n, n))
        C[:, (delay - 1) * n :] = np.eye(n)
    else:
        C, D = np.zeros((n, 0)), G
    if beta is None:
        return A, B, C, D
    # the drive y' = y + beta (x - y) applies y': one more state, a feedthrough of beta
    b = np.diag(beta)
    m = A.shape[0]
    A2 = np.zeros((m + n, m + n))
    A2[:m, :m] = A
    A2[m:, :m], A2[m:, m:] = b @ C, np.eye(n) - b
    B2 = np.vstack([B, b @ D])
    C2 = np.hstack([b @ C, np.eye(n) - b])
    return A2, B2, C2, b @ D


def neural_map(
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
    sense=None,
    actuate=None,
) -> dict:
    """The neural loop's step around the reference, chain included:
    z' = M z + F w + N nu + N1 nu', u = U (z, w, nu).

    z = (e, s, t, d2, d1): the arm's true error e = (q - q_ref, dq - dq_ref) (2n), the sense
    side's states s and the actuation side's t (``sense_blocks``, ``actuate_blocks``; None:
    ideal), d2, d1 as in ``neural_loop``. w = (r, x_ref, x_ref') (6n) is what drives it: r the
    arm's one-step defect on the reference (where the arm, untorqued, goes from x_ref_k, minus
    x_ref_{k+1}, plus B times any external torque), x_ref and x_ref' the reference's states at k
    and k+1. nu, nu' (2n each): a measurement error on the true state as the sense side takes it
    in, at k and k+1. The identifier and the law see only what the sense side reads, and the arm
    only the torque the actuation side gives. Without a chain, at w = 0 and nu = 0, M is
    ``neural_loop``'s. Returns M, F, N, N1, U and the state's ``sizes`` (e, s, t, d2, d1).
    """
    n = len(w2)
    sense = sense or (np.zeros((0, 0)), np.zeros((0, 2 * n)), np.zeros((2 * n, 0)), np.eye(2 * n))
    actuate = actuate or (np.zeros((0, 0)), np.zeros((0, n)), np.zeros((n, 0)), np.eye(n))
    As, Bs, Cs, Ds = sense
    Aa, Ba, Ca, Da = actuate
    ns, na = As.shape[0], Aa.shape[0]
    # e, s, t, d2, d1 | r, x_ref, x_ref' | nu, nu'
    sizes = [2 * n, ns, na, n, n, 2 * n, 2 * n, 2 * n, 2 * n, 2 * n]
    cuts = np.cumsum([0, *sizes])
    eye = np.eye(int(cuts[-1]))
    E, S, Tt, D2, D1, R, XR, XR1, NU, NU1 = (
        eye[a:b] for a, b in zip(cuts[:-1], cuts[1:], strict=True)
    )
    col = lambda v: v[:, None]  # noqa: E731 - per-joint numbers scale rows
    x = XR + E  # the true state
    y = Cs @ S + Ds @ (x + NU)  # what the controller reads
    qm, vm = y[:n], y[n:]
    G = gain * w2 / (1.0 + 0.5 * w2 * w2 * b22)
    # eq. (38): u = -G [Pbar12 (f1 - q_ref') + Pbar22 (f2 - dq_ref')], f1 = q + T dq - d1,
    # f2 = dq - d2, all of what is read
    u = -col(G * b12) * (qm + T * vm - D1 - XR1[:n]) - col(G * b22) * (vm - D2 - XR1[n:])
    torque = Ca @ Tt + Da @ u
    e_next = A @ E + B @ torque + R
    s_next = As @ S + Bs @ (x + NU)
    t_next = Aa @ Tt + Ba @ u
    y_next = Cs @ s_next + Ds @ (XR1 + e_next + NU1)
    dq_, dv = y_next[:n] - qm, y_next[n:] - vm
    eps = dq_ - T * vm
    d2n = col(1 - lam2) * D2 + col(1 - s2 - lam2) * dv + col(lam2 * w2) * u
    d1n = col(1 - lam1) * D1 + col((1 - s1) * T) * vm + col(1 - s1 - lam1) * eps + col(T - w1) * dv
    full = np.vstack([e_next, s_next, t_next, d2n, d1n])
    dz, dw = int(cuts[5]), int(cuts[8])
    return {
        "M": full[:, :dz],
        "F": full[:, dz:dw],
        "N": full[:, dw : dw + 2 * n],
        "N1": full[:, dw + 2 * n :],
        "U": u[:, :dw],
        "U_nu": u[:, dw : dw + 2 * n],
        "sizes": sizes[:5],
    }


def bounded_part(M: np.ndarray) -> np.ndarray:
    """M with its modes outside the unit circle removed (their eigenvalues set to 0): the map
    of the part of the state that the growing modes leave, for a loop whose growing modes
    something outside the model bounds."""
    ev, vec = np.linalg.eig(M)
    if np.all(np.abs(ev) <= 1.0):
        return M
    kept = np.where(np.abs(ev) > 1.0, 0.0, ev)
    return (vec @ np.diag(kept) @ np.linalg.inv(vec)).real


def forced_response(
    maps: list, pieces: np.ndarray, w: np.ndarray, z0: np.ndarray | None = None, tick=None
) -> np.ndarray:
    """z_k along z_{k+1} = M_j z_k + F_j w_k over the steps of ``w`` (steps x 6n), M_j, F_j =
    ``maps[j]`` for the steps where ``pieces`` (one index per step) is j, from z0 (None: 0).
    ``tick``: called every 1000 steps (a stop check)."""
    dz = maps[0][0].shape[0]
    fw = np.empty((len(w), dz))
    for j in np.unique(pieces):  # the forcing of every step at once, a piece at a time
        at = pieces == j
        fw[at] = w[at] @ maps[j][1].T
    z = np.zeros(dz) if z0 is None else np.array(z0, dtype=float)
    out = np.empty((len(w), dz))
    Ms = [M for M, _ in maps]
    for k, j in enumerate(pieces.tolist()):
        if tick is not None and k % 1000 == 0:
            tick()
        out[k] = z
        z = Ms[j] @ z + fw[k]
    return out


def stationary_covariance(
    M: np.ndarray, N: np.ndarray, cov: np.ndarray, iters: int = 60
) -> np.ndarray:
    """The stationary covariance of z' = M z + N v, v white with covariance ``cov``: the sum
    of M^k N cov N' M'^k, by doubling (M's spectral radius below 1)."""
    S = N @ cov @ N.T
    P = M.copy()
    for _ in range(iters):
        S_next = S + P @ S @ P.T
        P = P @ P
        if np.allclose(S_next, S, rtol=1e-12, atol=0.0):
            return S_next
        S = S_next
    return S
