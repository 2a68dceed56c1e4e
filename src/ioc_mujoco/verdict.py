"""The stability verdict of a scenario: stable, unstable or unknown, with its reason and, when
stable, the error it predicts per joint.

It judges the plant the scenario states (its perturbations, payload, Coulomb friction,
disturbance, events and signal chain), on the testbed's side: it reads the MJCF the run
compiles, which no controller is given. ``nominal_arm=True`` (``check --nominal``) judges the
ideal nominal arm instead: no perturbation, noise, disturbance, event or chain.

1. **The linear model** (``control.stability``): the arm linearized by MuJoCo along the
   reference on each plant the run goes through (before and after each event), the signal
   chain's linear stages as states of their own, the identifier's error dynamics with the gains
   its EKF will have along the reference (trace resets included), the law. Its worst spectral
   radius over the run.
2. **The start**: the identifier starts from its initial weights, far from the arm, and the
   first steps kick. The first second (at most) of the run itself is simulated, with
   everything the scenario states: a start that diverges there is unstable; one that is still
   far from settled runs on to 4 s, then to the run's end, and is unstable if it never
   settles; one whose commands still sit at the torque limits at 4 s is held there (unstable
   where the linear model grows, unknown where it does not).
3. **The predicted error**: the linear model driven by the reference (the arm's one-step
   defect along it, any step disturbance), over the evaluation window, plus the measurement
   errors (sensor noise, quantization, backlash) through the loop's stationary covariance.
4. **Coverage**: where the model's assumptions fail the verdict is unknown, with the reason
   (docs/guide/stability.md lists the zones, docs/results/stability.md how they were checked).

PD and PID get the linearized arm's closed loop under their law and the hold; other kinds get
no diagnosis (verdict unknown, saying so).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from . import scenario as scn
from .control import stability as lin

START_S = 1.0  # the start transient's run, at most this long
# A start that has not settled by START_S, or whose commands are at their limits at its end,
# runs again, up to this long: more of the run decides between a loop that diverges, one that
# settles late (or comes off its limits late) and one that does not.
START_LONG_S = 4.0
# Coverage (docs/results/stability.md, "Random grids": set on the tuning grids, seeds 1 and 2,
# and checked on seed 3)
START_SETTLED = 0.5  # rad: the start must have brought every joint's error below this by 1 s
# A start held at its torque limits spends more than this share of its last quarter's periods
# at a limit: the share that defines the grids' "limited" runs (studies/stability_grid.toml).
# On the tuning grid (seed 1) the starts of runs held at their limits spend 2 % or more there,
# those of runs that track none.
HELD_SHARE = 0.01
PREDICT_STEPS = 20_000  # the forced linear model runs at most this many steps (bounded cost)
LEAD_S = 2.0  # it starts this long before the evaluation window (its transient dies there)


@dataclasses.dataclass
class Verdict:
    verdict: str  # "stable" | "unstable" | "unknown"
    reason: str
    kind: str
    covered: bool = True  # False: no model of this controller kind (the verdict is unknown)
    radius: float | None = None  # the linear model's worst spectral radius
    joints: list = dataclasses.field(default_factory=list)  # per joint: x, b/w'2, ...
    start: dict = dataclasses.field(default_factory=dict)  # the start run's figures
    linear: dict = dataclasses.field(default_factory=dict)  # the linear model's figures
    predicted_rms: list | None = None  # rad per joint, over the evaluation window
    # [low, high] per joint where both slope ends are stable: the predictions of both ends
    predicted_range: list | None = None
    plant: str = "scenario"  # "scenario": the plant the run simulates; "nominal": the ideal arm

    @property
    def exit_code(self) -> int:
        """``ioc-mujoco check``'s exit code: 0 stable, 3 unstable, 4 unknown."""
        return {"stable": 0, "unstable": 3, "unknown": 4}[self.verdict]

    def record(self) -> dict:
        """What a run's summary.json (and its MCAP's summary metadata) keeps of the verdict."""
        return {
            "verdict": self.verdict,
            "reason": self.reason,
            "kind": self.kind,
            "plant": self.plant,
            "radius": self.radius,
            "predicted_rms_error_rad": self.predicted_rms,
            "predicted_rms_error_range_rad": self.predicted_range,
            "window_s": self.linear.get("window_s"),
            "start": self.start or None,
        }


def nominal(s: scn.Scenario, duration: float | None = None) -> scn.Scenario:
    """The scenario on its ideal nominal arm: no perturbation, sensor noise, disturbance, event
    or signal chain."""
    n = s.n_joints
    plant = dataclasses.replace(
        s.plant,
        payload_mass=0.0,
        mass_scale=(1.0,) * n,
        inertia_scale=(1.0,) * n,
        damping_scale=(1.0,) * n,
        coulomb_friction=(0.0,) * n,
    )
    return dataclasses.replace(
        s,
        plant=plant,
        sensor=scn.SensorSpec(),
        disturbance=scn.DisturbanceSpec(),
        event=(),
        chain=None,
        duration=s.duration if duration is None else duration,
    )


def start_run(s: scn.Scenario, stop=None, span: float = START_S) -> dict:
    """The first ``span`` seconds (at most) of the run itself: divergence, peak speed and each
    joint's largest position and speed errors over its last quarter. A stop (``stop``, a
    ``StopFlag`` set by a signal, or Ctrl-C) raises KeyboardInterrupt: no verdict comes from a
    start cut short."""
    from .api import simulate

    short = dataclasses.replace(s, duration=min(span, s.duration))
    res = simulate(short, mcap=False, rrd=False, keep="all", stop=stop)
    if res.interrupted:
        raise KeyboardInterrupt("the verdict's start run was interrupted")
    out = {
        "duration_s": short.duration,
        "diverged_at_step": res.diverged_at,
        "peak_speed": float(np.nanmax(np.abs(res.dq))) if res.dq.size else math.nan,
    }
    if res.diverged_at is None:
        tail = slice(max(len(res.t) * 3 // 4, 0), None)
        out["end_error"] = [float(e) for e in np.abs(res.q[tail] - res.q_ref[tail]).max(axis=0)]
        out["end_speed_error"] = [
            float(e) for e in np.abs(res.dq[tail] - res.dq_ref[tail]).max(axis=0)
        ]
        # the share of its last quarter's periods whose command sits at the torque limit (NaN,
        # before the first command, is never at it)
        limit = np.array(s.plant.torque_limit, dtype=float)
        out["end_at_limit"] = [float(x) for x in (np.abs(res.u[tail]) >= limit).mean(axis=0)]
    return out


def verdict(s: scn.Scenario, stop=None, nominal_arm: bool = False) -> Verdict:
    """The verdict for any scenario (module docstring); ``stop`` as ``start_run``'s."""
    judged = nominal(s) if nominal_arm else s
    kind = s.control.kind
    if kind == "inverse_optimal":
        v = _neural(judged, stop)
    elif kind in ("pd", "pid"):
        v = _pd(judged)
    else:
        v = Verdict("unknown", f"no diagnosis for controller kind {kind}", kind, covered=False)
    v.plant = "nominal" if nominal_arm else "scenario"
    return v


# ---------------------------------------------------------------------------- the plants


@dataclasses.dataclass
class Piece:
    """One plant of the run: from t0 to t1 (s), its payload; ``smooth`` compiled without
    Coulomb friction (for A, B: the friction's derivative is nil while a joint slides),
    ``full`` as the run compiles it (for the defect)."""

    t0: float
    t1: float
    smooth: object
    full: object


def pieces(s: scn.Scenario) -> list[Piece]:
    """The plants the run goes through: its own, then one after each event."""
    from .plants import make_plant

    events = sorted(s.event, key=lambda e: e.t)
    masses = [s.plant.payload_mass] + [e.mass for e in events]
    bounds = [0.0] + [e.t for e in events] + [s.duration]
    out = []
    for m, t0, t1 in zip(masses, bounds[:-1], bounds[1:], strict=True):
        if t1 <= t0:
            continue
        plant = dataclasses.replace(s.plant, payload_mass=m)
        full = dataclasses.replace(s, plant=plant, event=())
        frictionless = dataclasses.replace(plant, coulomb_friction=(0.0,) * s.n_joints)
        full_plant = make_plant(full)
        # without friction the two are the same plant: compiled once
        smooth = (
            full_plant
            if plant == frictionless
            else make_plant(dataclasses.replace(full, plant=frictionless))
        )
        out.append(Piece(t0, t1, smooth, full_plant))
    return out


def _piece_of(ps: list[Piece], t: float) -> int:
    for j, p in enumerate(ps):
        if t < p.t1:
            return j
    return len(ps) - 1


def samples(s: scn.Scenario, ps: list[Piece]) -> np.ndarray:
    """The steps where the arm is linearized: lin.SAMPLES after the start (at most
    lin.HORIZON periods on), and at least two on each plant (within lin.HORIZON of its
    start)."""
    T, steps = s.control.period, s.steps
    first = min(steps, int(round(START_S / T)))
    ks = list(lin.sample_steps(s))
    for p in ps:
        lo, hi = max(first, int(math.ceil(p.t0 / T))), min(steps, int(p.t1 / T))
        hi = min(hi, lo + lin.HORIZON)
        if hi > lo:
            ks += [lo, (lo + hi) // 2]
    return np.unique(np.array(ks, dtype=int))


def linearize(s: scn.Scenario, ps: list[Piece], ks: np.ndarray) -> list:
    """(A, B) at each sample step, each on the plant of its time."""
    from .arms.linearize import maps_along

    T = s.control.period
    sub = int(round(T / s.plant.timestep))
    q, dq, _ = s.reference_at(ks * T)
    which = np.array([_piece_of(ps, k * T) for k in ks])
    maps: list = [None] * len(ks)
    for j, p in enumerate(ps):
        idx = np.flatnonzero(which == j)
        if idx.size:
            got = maps_along(p.smooth.model, p.smooth.layout, q[idx], dq[idx], sub)
            for i, m in zip(idx, got, strict=True):
                maps[i] = m
    return maps


# ---------------------------------------------------------------------------- the neural loop


def linear_model(
    s: scn.Scenario, slopes: tuple[float, ...] = (0.0, 1.0)
) -> tuple[list[Piece], np.ndarray, dict, np.ndarray]:
    """The neural loop's linear model on the scenario's plants, its chain included: the plants
    (``pieces``), the sampled steps, ``control.stability.linear_part``'s figures (with the
    chain's saturations the model leaves to the start run) and the measurement errors'
    variances (``run.chain.linear_blocks``); ``slopes`` as ``linear_part``'s."""
    from .run.chain import linear_blocks
    from .run.kernel import ekf_gain_path

    ps = pieces(s)
    ks = samples(s, ps)
    maps = linearize(s, ps, ks)
    sense, act, var_q, saturating = linear_blocks(s, ps[0].full.torque_limit)
    linear = lin.linear_part(s, ks, maps, ekf_gain_path, sense, act, slopes, between=True)
    linear["saturating"] = saturating
    return ps, ks, linear, var_q


def _neural(s: scn.Scenario, stop=None) -> Verdict:
    ps, ks, linear, var_q = linear_model(s)
    _stopped(stop)
    start = start_run(s, stop)
    if (_unsettled(start) or _at_limit(start)) and s.duration > START_S:
        start = start_run(s, stop, START_LONG_S)
    if _unsettled(start) and s.duration > START_LONG_S:
        # Still far from the reference, where the linear model cannot say where it goes: the
        # rest of the run can (a loop that settles late, one that diverges late, and one that
        # never settles, whose joints often whirl). It costs one more run, for such starts only.
        start = start_run(s, stop, s.duration)
    v = Verdict(
        "unknown",
        "",
        s.control.kind,
        radius=linear["radius"],
        joints=linear["joints"],
        start=start,
        linear=linear,
    )
    v.verdict, v.reason = decide(linear, start, s)
    force = forcing(s, ps, ks, linear) if v.verdict == "stable" else None
    if force is not None:
        v.predicted_rms = predicted_error(s, linear, var_q, force, stop)
        linear["window_s"] = force["window_s"]
        if max(linear["radius_unlearned"], linear["radius_learned"]) < 1:
            other = 1.0 - linear["slope"]  # both ends stable: the weights settle between them
            got = predicted_error(s, linear, var_q, force, stop, slope=other)
            v.predicted_range = [
                [min(a, b), max(a, b)] for a, b in zip(v.predicted_rms, got, strict=True)
            ]
    return v


def _unsettled(start: dict) -> bool:
    return start["diverged_at_step"] is None and max(start["end_error"]) > START_SETTLED


def _at_limit(start: dict) -> bool:
    """Whether the start's last quarter spends more than HELD_SHARE of its periods with a
    command at its torque limit: a loop that the limits hold, outside the linear model (its
    tracking error has left the region where the model holds)."""
    if start["diverged_at_step"] is not None:
        return False
    return max(start.get("end_at_limit") or [0.0]) > HELD_SHARE


def _stopped(stop) -> None:
    """Between the verdict's parts: a stop set by a signal ends it (no verdict from a part)."""
    if stop is not None and stop.set:
        raise KeyboardInterrupt("the verdict was interrupted")


def decide(linear: dict, start: dict, s: scn.Scenario) -> tuple[str, str]:
    """The verdict and its reason from the linear model's figures and the start's.

    A radius above 1 is unstable only where its growth over the run after the start can take
    the start's end error to the divergence bound (``plant.max_speed``): a mode that grows by
    rho^N cannot take an error of size a to max_speed when a rho^N < max_speed. That is the
    only tie rule; it needs no threshold of its own.
    """
    where = "" if not s.event else f" (on {len(s.event) + 1} plants: before and after each event)"
    if start["diverged_at_step"] is not None:
        return "unstable", (
            f"start transient: the loop diverges at step {start['diverged_at_step']} "
            f"(peak speed {start['peak_speed']:.3g} rad/s)"
        )
    r = linear["radius"]
    settle = (
        f"an error of {max(start['end_error']):.3g} rad remains after {start['duration_s']:g} s"
    )
    if _unsettled(start):
        if r > 1.0 and not linear["w2_below_b"]:
            return "unstable", (
                f"start transient: {settle}, and the linear model (radius {r:.6f}) "
                "has no stable mode to bring it back"
            )
        if start["duration_s"] >= s.duration:
            return "unstable", (
                f"start transient: the whole run simulated ({start['duration_s']:g} s) ends "
                f"with an error of {max(start['end_error']):.3g} rad: the loop never brings "
                f"the arm within {START_SETTLED:g} rad of the reference"
            )
        return "unknown", f"start transient: {settle}, outside the linear model's reach"
    if _at_limit(start):
        held = (
            f"the commands sit at the torque limits in {100 * max(start['end_at_limit']):.3g} % "
            f"of the periods of the start's last quarter ({start['duration_s']:g} s run)"
        )
        if r > 1.0:
            return "unstable", (
                f"linear model: spectral radius {r:.6f} > 1{where}, and {held}: the growing mode "
                "has reached them, which hold it in a chatter at the limits, not at the reference"
            )
        return "unknown", (
            f"linear model: spectral radius {r:.6f} < 1{where}, but {held}: the loop is held "
            "outside the linear model's reach"
        )
    if r < 1.0:
        at = ""
        if linear["slope"] not in (0.0, 1.0):
            at = (
                f" at the slope s = {linear['slope']:g} (both ends grow: "
                f"{linear['radius_unlearned']:.6f} at s = 0, {linear['radius_learned']:.6f} at "
                "s = 1)"
            )
        return "stable", (
            f"linear model: spectral radius {r:.6f} < 1{at}{where}, and the start settles"
        )
    growth = linear["span"] * math.log(r)
    a0 = max(max(start["end_speed_error"]), 1e-300)
    reach = math.log(s.plant.max_speed / a0)
    if growth < reach:
        return "stable", (
            f"linear model: spectral radius {r:.6f}{where}, a growth of e^{growth:.3g} over the "
            f"run, too slow to take the start's speed error {a0:.3g} rad/s to "
            f"{s.plant.max_speed:g} rad/s before the run ends"
        )
    limited = all(math.isfinite(v) for v in s.plant.torque_limit)
    if linear["w2_below_b"] and linear["alternating"] and limited:
        return "stable", (
            f"linear model: spectral radius {r:.6f}{where}, from modes that alternate in sign "
            "every period only (w'2 below b: the bias weight over-correcting), and the start "
            "settles: an empirical rule, not a bound (on the validation grids no run it calls "
            "stable diverges, and most never reach a torque limit)"
        )
    if linear["w2_below_b"]:
        return "unknown", (
            f"linear model: spectral radius {r:.6f} > 1{where}, with w'2 below b on a joint: "
            "the growing mode is the bias weight over-correcting, and not a sign alternation "
            "(the empirical rule's zone)"
        )
    return "unstable", f"linear model: spectral radius {r:.6f} > 1{where}"


def forcing(s: scn.Scenario, ps: list[Piece], ks: np.ndarray, linear: dict) -> dict | None:
    """What drives the forced linear model over at most PREDICT_STEPS steps from LEAD_S before
    the evaluation window: ``w`` (r, x_ref, x_ref') per step, ``piece``: each step's sample,
    ``skip``: the steps before the window, ``window_s``. None where the window is too short.
    r is the arm's one-step defect on the reference (each plant's MuJoCo step, friction
    included) plus B times the step disturbance's torque."""
    from .arms.linearize import free_next
    from .run.metrics import evaluation_window

    n, T = s.n_joints, s.control.period
    w0, w1, _ = evaluation_window(s)
    k_first = int(round(min(START_S, s.duration) / T))
    k0 = max(k_first, int(round((w0 - LEAD_S) / T)))
    k1 = min(s.steps, int(round(w1 / T)), k0 + PREDICT_STEPS)
    kw = max(int(round(w0 / T)), k0)
    if k1 <= kw + 1:
        return None
    steps = np.arange(k0, k1 + 1)
    q, dq, _ = s.reference_at(steps * T)
    x = np.hstack([q, dq])
    sub = int(round(T / s.plant.timestep))
    t = steps[:-1] * T
    # each step's plant, as _piece_of: the first whose interval ends after it
    which = np.minimum(np.searchsorted([p.t1 for p in ps], t, side="right"), len(ps) - 1)
    nxt = np.empty((len(steps) - 1, 2 * n))
    for j, p in enumerate(ps):
        idx = np.flatnonzero(which == j)
        if idx.size:
            nxt[idx] = free_next(p.full.model, p.full.layout, q[idx], dq[idx], sub)
    r = nxt - x[1:]
    piece = np.searchsorted(ks, steps[:-1], side="right") - 1
    piece = np.clip(piece, 0, len(ks) - 1)
    d = s.disturbance
    if d.kind == "step":
        on = (t >= d.t0) & (t < d.t0 + d.duration)
        tau = np.broadcast_to(np.array(d.torque, dtype=float), (n,))
        for j in np.unique(piece[on]):
            B = linear["maps"][j][1]
            r[on & (piece == j)] += B @ tau
    return {
        "w": np.hstack([r, x[:-1], x[1:]]),
        "piece": piece,
        "skip": kw - k0,
        "window_s": [kw * T, k1 * T],
    }


def predicted_error(
    s: scn.Scenario, linear: dict, var_q, force: dict, stop=None, slope: float | None = None
) -> list[float]:
    """The RMS error per joint (rad) the linear model predicts over the evaluation window:
    the model at the slope end with the smaller radius (or ``slope``), its growing modes left
    out where a rule of ``decide`` bounds them, driven by ``force`` (``forcing``), plus the
    measurement errors' stationary share."""
    n = s.n_joints
    slope = linear["slope"] if slope is None else slope
    models = linear["models"][slope]
    if linear["radius"] >= 1.0:  # stable by a rule that bounds the growing modes: drop them
        models = [{**m, "M": lin.bounded_part(m["M"])} for m in models]
    maps = [(m["M"], m["F"]) for m in models]
    _stopped(stop)
    e1 = lin.forced_response(maps, force["piece"], force["w"], tick=lambda: _stopped(stop))[:, :n]
    mean_sq = (e1[force["skip"] :] ** 2).mean(axis=0)
    noise = _noise_share(s, models, var_q)
    return [float(v) for v in np.sqrt(mean_sq + noise)]


def _noise_share(s: scn.Scenario, models: list, var_q: np.ndarray) -> np.ndarray:
    """The position error's stationary variance per joint from white measurement errors (the
    sensor noise, and quantization and backlash as uniform errors), averaged over the samples."""
    n = s.n_joints
    sq, sv = s.sensor.noise_std
    cov = np.diag(np.concatenate([sq * sq + var_q, np.full(n, sv * sv)]))
    if not cov.any():
        return np.zeros(n)
    out = np.zeros(n)
    for m in models:
        M, N, N1 = m["M"], m["N"], m["N1"]
        dz = M.shape[0]
        # (z, nu)' = [[M, N], [0, 0]] (z, nu) + [[N1], [I]] nu'
        Mz = np.zeros((dz + 2 * n, dz + 2 * n))
        Mz[:dz, :dz], Mz[:dz, dz:] = M, N
        Nz = np.vstack([N1, np.eye(2 * n)])
        P = lin.stationary_covariance(Mz, Nz, cov)
        out += np.diag(P)[:n]
    return out / len(models)


# ---------------------------------------------------------------------------- PD and PID


def _pd(s: scn.Scenario) -> Verdict:
    ps = pieces(s)
    ks = samples(s, ps)
    ctl = s.control
    ki = np.array(ctl.ki) if ctl.kind == "pid" else np.zeros(s.n_joints)
    radii = [
        lin.spectral_radius(lin.pd_loop(A, B, np.array(ctl.kp), np.array(ctl.kd), ki, ctl.period))
        for A, B in linearize(s, ps, ks)
    ]
    lo, hi = float(min(radii)), float(max(radii))
    head = f"linearized arm under {ctl.kind.upper()} and the hold: spectral radius"
    if s.chain is not None and not s.chain.is_ideal():
        return Verdict(
            "unknown",
            f"{head} {hi:.6f} on the ideal chain; the signal chain is modelled for the "
            "neural loop only",
            ctl.kind,
            radius=hi,
        )
    if hi < 1.0:
        return Verdict("stable", f"{head} {hi:.8f} < 1 along the reference", ctl.kind, radius=hi)
    if lo > 1.0:
        return Verdict(
            "unstable", f"{head} {lo:.8f} > 1 along the whole reference", ctl.kind, radius=hi
        )
    return Verdict(
        "unknown",
        f"{head} {lo:.6f}..{hi:.6f} along the reference: above 1 at some "
        "poses only, which a time-varying loop may ride through",
        ctl.kind,
        radius=hi,
    )


def format_verdict(
    s: scn.Scenario, v: Verdict, joint_names: tuple[str, ...], measured: list | None = None
) -> str:
    """``ioc-mujoco check``'s report: the verdict and its reason first, then the figures;
    ``measured``: a log's RMS errors (rad per joint), beside the predicted ones."""
    on = "the nominal arm" if v.plant == "nominal" else "the scenario's plant"
    lines = [f"scenario {s.name} ({v.kind}, on {on}): {v.verdict.upper()}: {v.reason}"]
    for d in v.joints:
        lo, hi = d["ratio"]
        lines.append(
            f"  {joint_names[d['joint']]}: x = w'2^2 Pbar22 = {d['x']:.4g}, "
            f"b/w'2 = {lo:.3g}..{hi:.3g}, EKF gain {d['lam'][0]:.3g}..{d['lam'][1]:.3g}"
            f", {d['resets']} trace resets"
        )
    if v.start:
        st = v.start
        lines.append(
            f"  start (its first {st['duration_s']:g} s): peak speed {st['peak_speed']:.3g} rad/s"
            + (
                f", largest error at its end {max(st['end_error']):.3g} rad"
                if "end_error" in st
                else ""
            )
        )
    if v.linear.get("saturating"):
        lines.append(
            "  left to the start run (saturations the linear model does not hold): "
            + ", ".join(v.linear["saturating"])
        )
    if v.predicted_rms is not None:
        w0, w1 = v.linear["window_s"]
        lines.append(f"  predicted RMS error over [{w0:g}, {w1:g}] s:")
        for i, p in enumerate(v.predicted_rms):
            got = "" if measured is None else f", measured {1e3 * measured[i]:.4g} mrad"
            if v.predicted_range is not None:
                lo, hi = v.predicted_range[i]
                got = f" (both slope ends: {1e3 * lo:.4g} to {1e3 * hi:.4g})" + got
            ratio = "" if measured is None or p <= 0 else f" (x{measured[i] / p:.2f})"
            lines.append(f"    {joint_names[i]}: {1e3 * p:.4g} mrad{got}{ratio}")
    elif measured is not None:
        lines.append(
            "  measured RMS error: "
            + ", ".join(
                f"{j} {1e3 * m:.4g} mrad" for j, m in zip(joint_names, measured, strict=True)
            )
            + " (no prediction: the verdict is not stable)"
        )
    return "\n".join(lines)
