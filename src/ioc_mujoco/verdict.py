"""The stability verdict of a scenario: stable, unstable or unknown, with its reason.

It is computed from the scenario alone, on the testbed's side (it reads the nominal MJCF, which
no controller is given), and it never runs the configuration it judges beyond its first second:

1. **The linear model** (``control.stability``): the arm linearized by MuJoCo along the
   reference, the identifier's error dynamics with the gains its EKF will have along the
   reference (trace resets included), the law. Its worst spectral radius over the run.
2. **The start**: the identifier starts from its initial weights, far from the arm, and the
   first steps kick. The first second (at most) of the loop runs on the nominal model (no
   perturbation, no noise): a start that diverges there is unstable, one that is still far
   from settled is unknown.
3. **Coverage**: where the model's assumptions fail the verdict is unknown, never a false
   alarm (docs/guide/stability.md lists the zones, docs/results/stability.md how they were set).

PD and PID get the linearized arm's closed loop under their law and the hold; other kinds get
no diagnosis (verdict unknown, saying so).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from . import scenario as scn
from .control import stability as lin

START_S = 1.0  # the start transient's run on the nominal model, at most this long
# Coverage zones (docs/results/stability.md, "Random grids": tuned on grid seed 1)
START_SETTLED = 1.0  # rad: the start must have brought every joint's error below this by 1 s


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

    @property
    def exit_code(self) -> int:
        """``ioc-mujoco check``'s exit code: 0 stable, 3 unstable, 4 unknown."""
        return {"stable": 0, "unstable": 3, "unknown": 4}[self.verdict]


def nominal(s: scn.Scenario, duration: float | None = None) -> scn.Scenario:
    """The scenario on its nominal arm: no perturbation, sensor noise, disturbance or event."""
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
        duration=s.duration if duration is None else duration,
    )


def start_run(s: scn.Scenario, stop=None) -> dict:
    """The first second (at most) of the loop on the nominal arm: divergence, peak speed and
    each joint's largest error over its last quarter. A stop (``stop``, a ``StopFlag`` set by
    a signal, or Ctrl-C) raises KeyboardInterrupt: no verdict comes from a start cut short."""
    from .api import simulate

    short = nominal(s, min(START_S, s.duration))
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
        err = np.abs(res.q[tail] - res.q_ref[tail]).max(axis=0)
        out["end_error"] = [float(e) for e in err]
    return out


def verdict(s: scn.Scenario, stop=None) -> Verdict:
    """The verdict for any scenario (module docstring); ``stop`` as ``start_run``'s."""
    kind = s.control.kind
    if kind == "inverse_optimal":
        return _neural(s, stop)
    if kind in ("pd", "pid"):
        return _pd(s)
    return Verdict("unknown", f"no diagnosis for controller kind {kind}", kind, covered=False)


def _neural(s: scn.Scenario, stop=None) -> Verdict:
    from .plants import make_plant

    plant = make_plant(nominal(s))
    from .run.kernel import ekf_gain_path

    linear = lin.linear_part(s, plant.model, plant.layout, ekf_gain_path)
    start = start_run(s, stop)
    v = Verdict(
        "unknown",
        "",
        s.control.kind,
        radius=linear["radius"],
        joints=linear["joints"],
        start=start,
        linear=linear,
    )
    v.verdict, v.reason = decide(linear, start)
    return v


def decide(linear: dict, start: dict) -> tuple[str, str]:
    """The verdict and its reason from the linear model's figures and the start's."""
    if start["diverged_at_step"] is not None:
        return "unstable", (
            f"start transient: the loop diverges on the nominal arm at step "
            f"{start['diverged_at_step']} (peak speed {start['peak_speed']:.3g} rad/s)"
        )
    call, why = lin.linear_call(linear)
    r = linear["radius"]
    unsettled = max(start["end_error"]) > START_SETTLED
    settle = (
        f"an error of {max(start['end_error']):.3g} rad remains after {start['duration_s']:g} s"
    )
    if call is False:
        return "unstable", why
    if unsettled and call is None and r > 1.0 + linear["margin"]:
        return "unstable", (
            f"start transient: {settle}, and the linear model (radius {r:.6f}) "
            "has no stable mode to bring it back"
        )
    if unsettled:
        return "unknown", f"start transient: {settle}, outside the linear model's reach"
    if call:
        return "stable", f"{why}, and the start settles"
    return "unknown", why


def _pd(s: scn.Scenario) -> Verdict:
    from .plants import make_plant

    plant = make_plant(nominal(s))
    ctl = s.control
    ks = np.linspace(0.0, s.duration, lin.SAMPLES)
    ki = np.array(ctl.ki) if ctl.kind == "pid" else np.zeros(s.n_joints)
    radii = [
        lin.spectral_radius(lin.pd_loop(A, B, np.array(ctl.kp), np.array(ctl.kd), ki, ctl.period))
        for A, B in lin.linearizations(s, plant.model, plant.layout, ks)
    ]
    lo, hi = float(min(radii)), float(max(radii))
    head = f"linearized arm under {ctl.kind.upper()} and the hold: spectral radius"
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


def format_verdict(s: scn.Scenario, v: Verdict, joint_names: tuple[str, ...]) -> str:
    """``ioc-mujoco check``'s report: the verdict and its reason first, then the figures."""
    lines = [f"scenario {s.name} ({v.kind}): {v.verdict.upper()}: {v.reason}"]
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
            f"  start ({st['duration_s']:g} s on the nominal arm): peak speed "
            f"{st['peak_speed']:.3g} rad/s"
            + (
                f", largest error at its end {max(st['end_error']):.3g} rad"
                if "end_error" in st
                else ""
            )
        )
    return "\n".join(lines)
