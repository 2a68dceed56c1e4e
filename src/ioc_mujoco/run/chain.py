"""A real arm's signal chain, as the engine runs it around the controller (the Python
reference of ``kernel/engine.c``'s ``chain_sense`` and ``chain_actuate``, bit for bit).

    sense    (the true state, the scenario's noise added) -> backlash (the play a motor-side
             encoder reads through) -> encoder quantization -> velocity source ->
             measurement delay -> what the controller reads
    actuate  the controller's torque -> the drive's gain -> command delay -> torque rate
             limit -> first-order drive -> DC motor's torque-speed limits -> the torque that
             reaches the joint

Every stage works at the control rate, once per period, and is skipped where it is ideal, so
an ideal chain changes no number. The stages are the engine's own rather than MuJoCo's
actuator ``delay``, ``filterexact`` dynamics or ``dcmotor`` type, for three reasons measured
or stated in docs/guide/chain.md: MuJoCo's actuator delay is not an exact shift of the
command under RK4 (its midpoint stages read the next command), a torque-commanded drive is
not the ``dcmotor``'s voltage input, and the same stages then run on every plant, the Euler
model of eq. (36) included. The plant's torque limit stays MuJoCo's or the controller's
clip, as without a chain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import UserError

VELOCITY = {"true": 0, "difference": 1, "filtered": 2}  # kernel/engine.h's VEL_*


@dataclass(frozen=True)
class ChainParams:
    """One arm's chain in the numbers the engines use (a scenario's ``ChainSpec`` at its
    control period): None where a stage is ideal."""

    n: int
    period: float
    play: tuple | None  # backlash, rad: the gap's width
    quantum: tuple | None  # rad per encoder count, at the joint
    sensor_delay: int
    velocity: int  # VELOCITY
    velocity_alpha: float  # the filtered difference's gain per period
    gain: tuple | None  # torque per unit of command
    command_delay: int
    rate_step: tuple | None  # N m per period
    drive_beta: tuple | None  # the drive's gain per period
    motor: tuple | None  # (constant, resistance, voltage, current) per joint

    @property
    def ideal(self) -> bool:
        return (
            self.play is None
            and self.quantum is None
            and self.sensor_delay == 0
            and self.velocity == 0
            and self.gain is None
            and self.command_delay == 0
            and self.rate_step is None
            and self.drive_beta is None
            and self.motor is None
        )


def chain_params(spec, period: float, torque_limit=None) -> ChainParams:
    """The numbers of ``spec`` (``scenario.ChainSpec``) at ``period``; ``torque_limit`` (N m,
    per joint) is checked against the motor's stall torque (UserError where it cannot reach
    it)."""
    n = len(spec.encoder_counts)
    counts = [c * g for c, g in zip(spec.encoder_counts, spec.encoder_gear, strict=True)]
    quantum = None
    if any(math.isfinite(c) for c in counts):
        quantum = tuple(2.0 * math.pi / c if math.isfinite(c) else 0.0 for c in counts)
    gain = tuple(spec.torque_gain) if any(g != 1.0 for g in spec.torque_gain) else None
    rate = None
    if any(math.isfinite(r) for r in spec.torque_rate):
        rate = tuple(r * period for r in spec.torque_rate)
    beta = None
    if any(math.isfinite(f) for f in spec.drive_bandwidth):
        beta = tuple(-math.expm1(-2.0 * math.pi * f * period) for f in spec.drive_bandwidth)
    motor = None
    if any(k > 0 for k in spec.motor_constant):
        motor = tuple(
            zip(
                spec.motor_constant,
                spec.motor_resistance,
                spec.motor_voltage,
                spec.motor_current,
                strict=True,
            )
        )
        for j, (k, r, v, i) in enumerate(motor):
            if k > 0 and not (math.isfinite(v) or math.isfinite(i)):
                raise UserError(
                    f"chain.motor_voltage[{j}]: a motor model needs a supply voltage or a "
                    "current limit (both are inf)"
                )
            stall = k * min(v / r, i)
            if torque_limit is not None and k > 0 and stall < torque_limit[j]:
                raise UserError(
                    f"chain: joint {j}'s motor cannot reach its torque limit: its stall torque "
                    f"{stall:.4g} N m (motor_constant x min(motor_voltage / motor_resistance, "
                    f"motor_current)) is below plant.torque_limit {torque_limit[j]:.4g} N m"
                )
    play = tuple(spec.backlash) if any(b > 0 for b in spec.backlash) else None
    return ChainParams(
        n=n,
        period=period,
        play=play,
        quantum=quantum,
        sensor_delay=int(spec.sensor_delay),
        velocity=VELOCITY[spec.velocity],
        velocity_alpha=-math.expm1(-2.0 * math.pi * spec.velocity_cutoff * period),
        gain=gain,
        command_delay=int(spec.command_delay),
        rate_step=rate,
        drive_beta=beta,
        motor=motor,
    )


def motor_limits(k: float, r: float, v: float, i: float, speed: float) -> tuple[float, float]:
    """The DC motor's torque range at a joint speed (rad/s): τ = (k/R)(±V - k ω), eq. (2) of
    MuJoCo's dcmotor note, within ±k I."""
    hi = k / r * (v - k * speed)
    lo = k / r * (-v - k * speed)
    cap = k * i
    return (lo if lo > -cap else -cap), (hi if hi < cap else cap)


class ChainState:
    """One arm's chain state: delay lines, the last measured position, the filter, the rate
    limiter's and the drive's last torques. Lists of floats, as the Python engine's rows."""

    def __init__(self, p: ChainParams):
        self.p = p
        self.reset()

    def reset(self) -> None:
        p, n = self.p, self.p.n
        self.meas = [[0.0] * (2 * n) for _ in range(p.sensor_delay + 1)]
        self.cmd = [[0.0] * n for _ in range(p.command_delay + 1)]
        self.q_prev = [0.0] * n
        self.motor_q = [0.0] * n
        self.v_filt = [0.0] * n
        self.u_prev = [0.0] * n
        self.y = [0.0] * n

    def sense(self, k: int, q: list, dq: list) -> tuple[list, list]:
        """What the controller reads at step k, from the measured (noisy) q and dq."""
        p, n = self.p, self.p.n
        if p.play is not None:  # the motor's angle: it follows once the joint crosses the gap
            if k == 0:
                self.motor_q = list(q)
            out = []
            for v, m, b in zip(q, self.motor_q, p.play, strict=True):
                half = 0.5 * b
                out.append(v - half if v - half > m else (v + half if v + half < m else m))
            q = self.motor_q = out
        if p.quantum is not None:  # an incremental count: the last line passed
            q = [c * math.floor(v / c) if c > 0.0 else v for v, c in zip(q, p.quantum, strict=True)]
        if p.velocity:
            T = p.period
            d = [0.0] * n if k == 0 else [(a - b) / T for a, b in zip(q, self.q_prev, strict=True)]
            if p.velocity == 2:
                a = p.velocity_alpha
                d = self.v_filt = [f + a * (x - f) for f, x in zip(self.v_filt, d, strict=True)]
            dq = d
        self.q_prev = q
        if p.sensor_delay:
            ring = p.sensor_delay + 1
            self.meas[k % ring] = q + dq
            out = self.meas[(k - p.sensor_delay) % ring if k >= p.sensor_delay else 0]
            return out[:n], out[n:]
        return q, dq

    def actuate(self, k: int, u: list, speed: list) -> list:
        """The torque that reaches each joint in period k, from the controller's command and
        the joints' true speeds."""
        p = self.p
        x = u
        if p.gain is not None:
            x = u = [g * v for g, v in zip(p.gain, u, strict=True)]
        if p.command_delay:
            ring = p.command_delay + 1
            self.cmd[k % ring] = u
            x = self.cmd[(k - p.command_delay) % ring] if k >= p.command_delay else [0.0] * p.n
        if p.rate_step is not None:
            out = []
            for v, prev, r in zip(x, self.u_prev, p.rate_step, strict=True):
                d = v - prev
                out.append(prev + (-r if d < -r else (r if d > r else d)))
            x = self.u_prev = out
        if p.drive_beta is not None:
            x = self.y = [y + b * (v - y) for y, b, v in zip(self.y, p.drive_beta, x, strict=True)]
        if p.motor is not None:
            out = []
            for v, (km, r, volts, amps), w in zip(x, p.motor, speed, strict=True):
                if km > 0.0:
                    lo, hi = motor_limits(km, r, volts, amps, w)
                    v = lo if v < lo else (hi if v > hi else v)
                out.append(v)
            x = out
        return list(x)


def has_chain(scenarios) -> bool:
    """Whether any of these scenarios states a chain that is not ideal (then the rows carry the
    chain's columns: ``RowLayout.of(..., chain=True)``)."""
    return any(s.chain is not None and not s.chain.is_ideal() for s in scenarios)


def chain_states(plants, scenarios, layout) -> list:
    """Each arm's chain state where the rows carry the chain's columns, else None each."""
    if not layout.has("measured"):
        return [None] * len(scenarios)
    return [
        ChainState(chain_params(s.chain, s.control.period, p.torque_limit))
        for p, s in zip(plants, scenarios, strict=True)
    ]


def linear_blocks(s, torque_limit) -> tuple:
    """The linear stages of the scenario ``s``'s chain, for the verdict's model
    (``control.stability.sense_blocks``, ``actuate_blocks``; None: ideal),
    the measurement errors' variances per joint on the position, and the saturating stages'
    names (what the linear model leaves to the start run)."""
    import numpy as np

    from ..control.stability import actuate_blocks, sense_blocks

    n = s.n_joints
    var_q = np.zeros(n)
    if s.chain is None or s.chain.is_ideal():
        return None, None, var_q, []
    p = chain_params(s.chain, s.control.period, torque_limit)
    sense = None
    if p.velocity or p.sensor_delay:
        sense = sense_blocks(n, p.period, p.velocity, p.velocity_alpha, p.sensor_delay)
    act = None
    if p.gain is not None or p.command_delay or p.drive_beta is not None:
        gain = np.array(p.gain if p.gain is not None else (1.0,) * n)
        beta = None if p.drive_beta is None else np.array(p.drive_beta)
        act = actuate_blocks(gain, p.command_delay, beta)
    # a count is within one quantum of the position, the play within half its gap: uniform
    # errors of those widths
    if p.quantum is not None:
        var_q += np.array(p.quantum) ** 2 / 12.0
    if p.play is not None:
        var_q += np.array(p.play) ** 2 / 12.0
    saturating = [name for name, on in (("torque rate", p.rate_step), ("motor", p.motor)) if on]
    return sense, act, var_q, saturating
