"""Search spaces of the fair tuning: what a trial may change, per controller kind.

Two families:
- the Pelican's (``pelican_space``): per joint and wide, for the two-link arm, as the project's
  first fair comparison had them (21 dimensions for the neural controller);
- any arm's (``arm_space``): parameters **shared across joints**, each joint scaled by what the
  identification experiment measured on the plant (b_i, the one-period gain from torque to
  speed, ``derive.identify``; m_i = T / b_i): the dimension does not grow with the joints, so
  CMA-ES stays effective on a seven-joint arm. The scaling is testbed-side, as in derive.py: a
  controller still reads nothing of the model. ``per_joint`` adds one factor per joint
  (``dimensions`` counts them).

Any arm, shared (``dimensions(kind, n)``; per joint adds the second figure):
- inverse_optimal, 11 (+2n): the law; w'2_i = b_i 10^s; x = w'2_i^2 P22_i (one x for every
  joint, the law's per-period correction); P12 / P22; K's position weight; the EKF's P(0), Q, R
  and eta (both neurons); beta. Per joint: 10^s_i on w'2_i and 10^k_i on K11.
- pd, 2 (+n): bandwidth w and damping ratio zeta: kp_i = m_i w^2, kd_i = 2 zeta m_i w.
- pid, 3 (+n): the same and ki_i = kappa m_i w^3.
- computed_torque, 1 (+n): the error dynamics' bandwidth.
- slotine_li: only on the two-link planar arm (its analytic regressor).
- a user's class: its own ``search_space`` over ``control.params``.
"""

from __future__ import annotations

import functools
import json
import math

from ..errors import UserError
from ..scenario.kinds import NAMES

KINDS = NAMES
SHARED_DIMENSIONS = {"inverse_optimal": 11, "pd": 2, "pid": 3, "computed_torque": 1}
PER_JOINT_DIMENSIONS = {"inverse_optimal": 2, "pd": 1, "pid": 1, "computed_torque": 1}

# The neural controller's shared box on any arm: (low, high, log)
NEURAL_BOX = {
    "law": (0.0, 1.0, False),  # < 0.5: eq. 9, else the Hamiltonian minimizer
    "s": (-2.0, 2.0, False),  # w'2_i = b_i 10^s
    "x": (1e-3, 1e3, True),  # w'2_i^2 P22_i
    "rho": (-0.95, 0.95, False),  # P12 / P22
    "k": (0.1, 1e4, True),  # K11 (K22 = 1): Pbar's b12 / b22 = k rho, a rate (1/s)
    "P0": (1e-2, 1e9, True),
    "Q": (1e-4, 1e5, True),
    "R": (1e-4, 1e6, True),
    "eta1": (0.05, 1.0, False),
    "eta2": (0.05, 1.0, False),
    "beta": (0.1, 10.0, True),
}
BANDWIDTH_BOX = (1.0, 450.0)  # rad/s, below the 500 rad/s Nyquist rate of a 1 ms period
ZETA_BOX = (0.1, 10.0)
KAPPA_BOX = (1e-5, 10.0)  # ki = kappa m w^3
FACTOR_BOX = (-1.0, 1.0)  # per-joint log10 factors


def dimensions(kind: str, n: int, per_joint: bool = False, pelican: bool = False) -> int | None:
    """The number of dimensions ``kind``'s space has on an arm of n joints (None: refused)."""
    if ":" in kind:
        return len(user_space(kind)[0])
    if pelican:
        return {"inverse_optimal": 21, "pd": 4, "pid": 6, "computed_torque": 2, "slotine_li": 11}[
            kind
        ]
    if kind not in SHARED_DIMENSIONS:
        return None
    return SHARED_DIMENSIONS[kind] + (PER_JOINT_DIMENSIONS[kind] * n if per_joint else 0)


def _log(trial, name: str, lo: float, hi: float) -> float:
    return trial.suggest_float(name, lo, hi, log=True)


def _list(values) -> str:
    return json.dumps([float(v) for v in values])


# ----------------------------------------------------------------------------- any arm
def arm_space(kind: str, trial, b, period: float, per_joint: bool = False, w1=None) -> list[str]:
    """The overrides of one trial of ``kind`` on an arm whose experiment measured ``b``."""
    n = len(b)
    mass = [period / bi for bi in b]
    if kind == "inverse_optimal":
        p = {
            name: trial.suggest_float(name, lo, hi, log=log)
            for name, (lo, hi, log) in NEURAL_BOX.items()
        }
        ds = (
            [trial.suggest_float(f"s_{i + 1}", *FACTOR_BOX) for i in range(n)]
            if per_joint
            else [0.0] * n
        )
        dk = (
            [trial.suggest_float(f"k_{i + 1}", *FACTOR_BOX) for i in range(n)]
            if per_joint
            else [0.0] * n
        )
        law = "eq9" if p["law"] < 0.5 else "hamiltonian_min"
        w2 = [bi * 10 ** (p["s"] + d) for bi, d in zip(b, ds, strict=True)]
        p22 = [p["x"] / (w * w) for w in w2]
        P = [[[q, p["rho"] * q], [p["rho"] * q, q]] for q in p22]
        K = [[[p["k"] * 10**d, 0.0], [0.0, 1.0]] for d in dk]
        w1 = w1 if w1 is not None else [period] * n
        return [
            f"control.law={law}",
            f"identifier.w_fixed={json.dumps([[float(a), float(w)] for a, w in zip(w1, w2, strict=True)])}",  # noqa: E501
            f"control.P={json.dumps(P)}",
            f"control.K={json.dumps(K)}",
            f"identifier.eta={json.dumps([[p['eta1'], p['eta2']]] * n)}",
            *(f"identifier.{k}={_list([p[k]] * n)}" for k in ("P0", "Q", "R", "beta")),
        ]
    if kind in ("pd", "pid", "computed_torque"):
        w = _log(trial, "w", *BANDWIDTH_BOX)
        f = (
            [10 ** trial.suggest_float(f"f_{i + 1}", *FACTOR_BOX) for i in range(n)]
            if per_joint
            else [1.0] * n
        )
        wj = [min(w * fi, BANDWIDTH_BOX[1]) for fi in f]
        if kind == "computed_torque":
            return ["control.kind=computed_torque", f"control.ct_bandwidth={_list(wj)}"]
        zeta = _log(trial, "zeta", *ZETA_BOX)
        out = [
            f"control.kind={kind}",
            f"control.kp={_list(m * x * x for m, x in zip(mass, wj, strict=True))}",
            f"control.kd={_list(2 * zeta * m * x for m, x in zip(mass, wj, strict=True))}",
        ]
        if kind == "pid":
            kappa = _log(trial, "kappa", *KAPPA_BOX)
            out.append(
                f"control.ki={_list(kappa * m * x**3 for m, x in zip(mass, wj, strict=True))}"
            )  # noqa: E501
        return out
    if kind == "slotine_li":
        raise UserError(
            "tune: slotine_li has a regressor for the two-link planar arm only "
            "(docs/results/study_arms.md says why it is left out on other arms)"
        )
    if ":" in kind:
        return user_overrides(kind, trial)
    raise UserError(f"tune: no search space for controller kind {kind!r}")


def arm_start(kind: str, scenario, b, per_joint: bool = False) -> dict:
    """The kind's first trial on an arm: the scenario's (derived) design, read back into the
    space's coordinates from its first joint, clipped into the box."""
    if ":" in kind:
        return user_space(kind)[1]
    c, idf = scenario.control, scenario.identifier
    period = c.period
    m0 = period / b[0]
    if kind == "inverse_optimal":
        w2 = idf.w_fixed[0][1]
        P, K = c.P[0], c.K[0]
        start = {
            "law": 0.25 if c.law == "eq9" else 0.75,
            "s": math.log10(w2 / b[0]),
            "x": w2 * w2 * P[1][1],
            "rho": P[0][1] / P[1][1],
            "k": K[0][0],
            "P0": idf.P0[0],
            "Q": max(idf.Q[0], NEURAL_BOX["Q"][0]),
            "R": idf.R[0],
            "eta1": idf.eta[0][0],
            "eta2": idf.eta[0][1],
            "beta": idf.beta[0],
        }
        start = {k: _clip(v, *NEURAL_BOX[k][:2]) for k, v in start.items()}
        extra = ("s", "k")
    elif kind in ("pd", "pid"):
        w = math.sqrt(c.kp[0] / m0)
        start = {"w": _clip(w, *BANDWIDTH_BOX), "zeta": _clip(c.kd[0] / (2 * m0 * w), *ZETA_BOX)}
        if kind == "pid":
            start["kappa"] = _clip(c.ki[0] / (m0 * w**3), *KAPPA_BOX)
        extra = ("f",)
    elif kind == "computed_torque":
        start = {"w": _clip(c.ct_bandwidth[0], *BANDWIDTH_BOX)}
        extra = ("f",)
    else:
        raise UserError(f"tune: no search space for controller kind {kind!r} on this arm")
    if per_joint:
        for name in extra:
            start.update({f"{name}_{i + 1}": 0.0 for i in range(len(b))})
    return start


def _clip(v: float, lo: float, hi: float) -> float:
    return float(min(max(v, lo), hi))


# ----------------------------------------------------------------------------- the Pelican
def _pair(f) -> str:
    return json.dumps([f(0), f(1)])


def pelican_space(kind: str, trial) -> list[str]:
    """The overrides of one trial of ``kind`` on the two-link arm; per joint, wide ranges,
    nothing from the plant."""
    if kind == "inverse_optimal":
        # the law as a number (< 0.5: eq. 9), so that a continuous sampler can search it too
        law = "eq9" if trial.suggest_float("law", 0.0, 1.0) < 0.5 else "hamiltonian_min"
        p = {}
        for i in (0, 1):
            j = i + 1
            p[i] = {
                "w2": _log(trial, f"w2_{j}", 1e-4, 1e2),
                "x": _log(trial, f"x_{j}", 1e-2, 1e3),  # P22 = x / w'2^2 (K22 = 1)
                "rho": trial.suggest_float(f"rho_{j}", -0.95, 0.95),  # P12 / P22
                "k": _log(trial, f"k_{j}", 1.0, 1e4),  # K11
                "P0": _log(trial, f"P0_{j}", 1e-2, 1e6),
                "Q": _log(trial, f"Q_{j}", 1e-3, 1e5),
                "R": _log(trial, f"R_{j}", 1e-2, 1e6),
                "eta1": trial.suggest_float(f"eta1_{j}", 0.05, 1.0),
                "eta2": trial.suggest_float(f"eta2_{j}", 0.05, 1.0),
                "beta": _log(trial, f"beta_{j}", 0.1, 10.0),
            }
        P = []
        for i in (0, 1):
            p22 = p[i]["x"] / p[i]["w2"] ** 2
            P.append([[p22, p[i]["rho"] * p22], [p[i]["rho"] * p22, p22]])
        K = [[[p[i]["k"], 0.0], [0.0, 1.0]] for i in (0, 1)]
        return [
            f"control.law={law}",
            f"identifier.w_fixed={json.dumps([[0.001, p[i]['w2']] for i in (0, 1)])}",
            f"control.P={json.dumps(P)}",
            f"control.K={json.dumps(K)}",
            f"identifier.eta={json.dumps([[p[i]['eta1'], p[i]['eta2']] for i in (0, 1)])}",
            *(f"identifier.{k}={_pair(lambda i, k=k: p[i][k])}" for k in ("P0", "Q", "R")),
            f"identifier.beta={_pair(lambda i: p[i]['beta'])}",
        ]
    if kind in ("pd", "pid"):
        out = [
            f"control.kind={kind}",
            f"control.kp={_pair(lambda i: _log(trial, f'kp_{i + 1}', 1.0, 1e5))}",
            f"control.kd={_pair(lambda i: _log(trial, f'kd_{i + 1}', 1e-2, 1e3))}",
        ]
        if kind == "pid":
            out.append(f"control.ki={_pair(lambda i: _log(trial, f'ki_{i + 1}', 1e-1, 1e6))}")
        return out
    if kind == "computed_torque":
        bw = _pair(lambda i: _log(trial, f"bw_{i + 1}", 1.0, 300.0))
        return ["control.kind=computed_torque", f"control.ct_bandwidth={bw}"]
    if kind == "slotine_li":
        gains = [_log(trial, f"g_{j + 1}", 1e-4, 1e5) for j in range(7)]
        return [
            "control.kind=slotine_li",
            f"control.sl_lambda={_pair(lambda i: _log(trial, f'lam_{i + 1}', 0.5, 200.0))}",
            f"control.sl_kd={_pair(lambda i: _log(trial, f'kds_{i + 1}', 1e-1, 1e4))}",
            f"control.sl_gain={json.dumps(gains)}",
        ]
    if ":" in kind:
        return user_overrides(kind, trial)
    raise UserError(f"tune: no search space for controller kind {kind!r}")


# Each kind's first trial on the Pelican: its shipped configuration (the neural one is `default`).
PELICAN_START = {
    "inverse_optimal": {
        "law": 0.25,
        "w2_1": 8.0,
        "w2_2": 9.0,
        "x_1": 1.0,
        "x_2": 1.62,
        "rho_1": 0.5,
        "rho_2": 0.5,
        "k_1": 2500.0,
        "k_2": 95.0,
        "P0_1": 1e4,
        "P0_2": 1e4,
        "Q_1": 5e3,
        "Q_2": 5e3,
        "R_1": 1e4,
        "R_2": 1e4,
        "eta1_1": 0.8,
        "eta1_2": 0.8,
        "eta2_1": 0.85,
        "eta2_2": 0.85,
        "beta_1": 1.0,
        "beta_2": 1.0,
    },
    "pd": {"kp_1": 2000.0, "kp_2": 200.0, "kd_1": 100.0, "kd_2": 10.0},
    "pid": {"kp_1": 2000.0, "kp_2": 200.0, "kd_1": 100.0, "kd_2": 10.0, "ki_1": 1.0, "ki_2": 1.0},
    "computed_torque": {"bw_1": 30.0, "bw_2": 30.0},
    "slotine_li": {
        "lam_1": 20.0,
        "lam_2": 20.0,
        "kds_1": 50.0,
        "kds_2": 50.0,
        **{f"g_{j + 1}": 1e-4 for j in range(7)},
    },
}


# ----------------------------------------------------------------------------- a user's class
def user_overrides(kind: str, trial) -> list[str]:
    """A user's class: its own ``search_space`` over ``control.params``."""
    space_of, _ = user_space(kind)
    params = {}
    for name, (lo, hi, scale) in space_of.items():
        params[name] = (
            _log(trial, name, lo, hi) if scale == "log" else trial.suggest_float(name, lo, hi)
        )
    table = ", ".join(f"{k} = {v!r}" for k, v in params.items())
    return [f'control.kind="{kind}"', f"control.params={{{table}}}"]


@functools.lru_cache(maxsize=16)  # asked once per trial: import and check the class once
def user_space(kind: str) -> tuple[dict, dict]:
    """A user's controller class's ``search_space`` ({param: (low, high, "log" | "linear")})
    and its first trial: the constructor's defaults, clipped into the space."""
    import inspect

    from ..scenario_files import load_class

    cls = load_class(kind)
    found = getattr(cls, "search_space", None)
    if not isinstance(found, dict) or not found:
        raise UserError(
            f"tune: {kind} has no search_space = {{param: (low, high, 'log' | "
            "'linear')}} class attribute"
        )
    defaults = {
        k: p.default
        for k, p in inspect.signature(cls).parameters.items()
        if p.default is not inspect.Parameter.empty
    }
    start = {}
    for name, bounds in found.items():
        ok = (
            isinstance(bounds, tuple | list)
            and len(bounds) == 3
            and bounds[2] in ("log", "linear")
            and bounds[0] < bounds[1]
            and (bounds[2] == "linear" or bounds[0] > 0)
        )
        if not ok:
            raise UserError(
                f"tune: {kind}.search_space[{name!r}] must be (low, high, 'log' or 'linear')"
            )
        lo, hi = float(bounds[0]), float(bounds[1])
        start[name] = min(max(float(defaults.get(name, (lo + hi) / 2)), lo), hi)
    return dict(found), start
