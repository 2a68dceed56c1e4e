"""The C engine (``engine.c``, ``controllers.c``): ``run.engine``'s period for B MuJoCo arms,
bit for bit, at the speed of MuJoCo itself.

``CEngine`` keeps what ``run.engine.Arms`` keeps and gives ``engine.c`` one ``ioc_arm`` per arm
(pointers into the plants' MjData, the arrays of ``Arms`` and each block's inputs and rows) and,
for a built-in law, one ``ioc_ctrl`` (the controller's parameters and state as arrays). ctypes
releases the GIL while C runs, so arms on several threads step in parallel; the arms driven by
the caller step on a pool of threads of C's own.
"""

from __future__ import annotations

import ctypes
import os

import numpy as np

from ...errors import UserError
from ...scenario.kinds import KINDS as BUILTIN
from ..arms import BLOCK, Arms
from . import load, why_not_built

_P, _I, _D = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double
# the kinds with a C transcription (kernel/controllers.c): class name -> engine.h's KIND_*
KINDS = {k.class_name: k.engine for k in BUILTIN}
MAX_JOINTS = 16  # a built-in law's scratch arrays (engine.h)
# A thread per this many caller-driven arms at most: a period of a few arms' physics (about
# 6 us an arm on the two-link arm with RK4) is no longer than a worker's wake-up.
MIN_ARMS_PER_THREAD = 8


class EngineUnavailable(UserError):
    """The C engine was asked for and cannot run these arms."""


def _struct(name: str, fields: str):
    """A ctypes structure from "name:type ..." (type: i int64, d double, p pointer)."""
    kinds = {"i": _I, "d": _D, "p": _P}
    items = [(f, kinds[t]) for f, t in (x.split(":") for x in fields.split())]
    return type(name, (ctypes.Structure,), {"_fields_": items})


# The fields of engine.h's structures, in order.
Ctrl = _struct(
    "Ctrl",
    """kind:i alpha:d gamma:d trace_max:d gain:d beta:p p0:p qn:p rn:p
    w_fixed:p eta:p pbar:p x:p w:p P:p h_prev:p has_prev:p resets:p kp:p kd:p ki:p lam:p
    period:d integ:p ct_model:p ct_data:p ct_qpos:p ct_qvel:p ct_qacc:p ct_qfrc_inverse:p
    ct_qadr:p ct_dadr:p theta:p adapt_gain:p fc_width:d""",
)
Arm = _struct(
    "Arm",
    """n:i substeps:i steps:i max_speed:d model:p data:p qpos:p qvel:p ctrl:p
    qfrc_applied:p qadr:p dadr:p act:p inv_gear:p limit:p lo:i hi:i rows:p cols:i col_u:i
    col_ctrl:i n_ctrl:i q_ref:p dq_ref:p ddq_ref:p noise_q:p noise_dq:p dist:p k:p status:p
    obs:p state:p u:p extra:p ctl:p chain:p col_applied:i col_meas:i""",
)
Chain = _struct(
    "Chain",
    """play:p quantum:p sensor_delay:i velocity:i velocity_alpha:d period:d gain:p command_delay:i
    rate_step:p drive_beta:p motor:p meas:p cmd:p q_prev:p v_filt:p u_prev:p y:p motor_q:p""",
)
CHAIN_STATE = ("meas", "cmd", "q_prev", "v_filt", "u_prev", "y", "motor_q")
Engine = _struct("Engine", "B:i arms:p mj_step:p mj_inverse:p")


def address(a: np.ndarray) -> int:
    """Where a's data starts (the C functions take addresses)."""
    return a.ctypes.data


def _f64(v) -> np.ndarray:
    return np.ascontiguousarray(v, dtype=np.float64)


def _i64(v) -> np.ndarray:
    return np.ascontiguousarray(v, dtype=np.int64)


def why_not(plants: list, controllers: list | None) -> str | None:
    """Why the C engine cannot run these arms, or None: it runs every MuJoCo arm, driven by the
    caller or by a built-in law of up to 16 joints."""
    from ...plants.mujoco_arm import MujocoArm

    if any(type(p) is not MujocoArm for p in plants):
        return "it runs the MuJoCo plant only"
    if controllers is not None:
        for c in controllers:
            builtin = type(c).__name__ in KINDS and type(c).__module__.startswith("ioc_mujoco.")
            if not builtin:
                return "it runs the built-in controllers (a Python controller runs in Python)"
            if c.n > MAX_JOINTS:
                return f"a built-in law runs up to {MAX_JOINTS} joints in C"
    return why_not_built()


def default_threads(arms: int) -> int:
    return max(1, min(os.cpu_count() or 1, arms // MIN_ARMS_PER_THREAD))


def _controller_arrays(c) -> tuple[dict, dict]:
    """A built-in controller's parameters and state as arrays for its ``Ctrl``, and its
    scalars."""
    n = c.n
    kind = KINDS[type(c).__name__]
    if kind == 0:
        arrays = {
            "w_fixed": _f64(c.w_fixed),
            "eta": _f64(c.eta),
            "pbar": _f64(c.pbar),
            "beta": _f64(c.beta),
            "p0": _f64(c.p0),
            "qn": _f64(c.q),
            "rn": _f64(c.r),
            "x": _f64(c.x),
            "w": _f64(c.w),
            "P": _f64(c.P),
            "h_prev": np.zeros(2 * n),
            "has_prev": np.zeros(1, np.int64),
            "resets": np.zeros(2 * n, np.int64),
        }
        scalars = {"alpha": c.alpha, "gamma": c.gamma, "trace_max": c.trace_max, "gain": c.gain}
        return arrays, {"kind": kind, **scalars}
    arrays = {
        "kp": _f64(c.kp),
        "kd": _f64(c.kd),
        "ki": _f64(getattr(c, "ki", np.full(n, np.nan))),
        "integ": np.zeros(n),
    }
    scalars = {"kind": kind, "period": c.period}
    if kind == 3:
        d, lay = c.data, c.layout
        arrays.update(
            ct_qpos=d.qpos,
            ct_qvel=d.qvel,
            ct_qacc=d.qacc,
            ct_qfrc_inverse=d.qfrc_inverse,
            ct_qadr=_i64(lay.qpos_adr),
            ct_dadr=_i64(lay.dof_adr),
        )
        scalars.update(ct_model=c.model._address, ct_data=d._address)
    if kind == 4:
        arrays.update(lam=_f64(c.lam), theta=_f64(c.theta), adapt_gain=_f64(c.gain))
        scalars["fc_width"] = c.fc_width
    return arrays, scalars


class CEngine(Arms):
    """``run.engine``'s period in C, for MuJoCo arms (``why_not`` None)."""

    def __init__(self, plants, scenarios, controllers, layout, block=BLOCK, threads=None):
        self._pool = None  # close() may run on an engine whose arms were refused
        super().__init__(plants, scenarios, controllers, layout, block)
        lib = load()
        self.lib, B, n = lib, self.B, self.n
        self._arms = (Arm * B)()
        self._ctls = (Ctrl * B)()
        self._keep: list[dict] = [{} for _ in range(B)]  # what each arm's pointers point into
        self._ctl_keep: list[dict] = [{} for _ in range(B)]
        self._chains = (Chain * B)()
        self._chain_keep: list[dict] = [{} for _ in range(B)]
        group = layout.controller
        col_u = layout.start("u")
        col_ctrl = layout.start(group.name) if group is not None else layout.width
        for b, (p, s) in enumerate(zip(plants, scenarios, strict=True)):
            lay, d = p.layout, p.data
            keep = {
                "qadr": _i64(lay.qpos_adr),
                "dadr": _i64(lay.dof_adr),
                "act": _i64(lay.actuators),
                "inv_gear": _f64([1.0 / g for g in lay.gear]),
                "limit": _f64(p.torque_limit),
            }
            self._keep[b] = keep
            a = self._arms[b]
            a.n, a.substeps, a.steps, a.max_speed = n, p.n_substeps, s.steps, s.plant.max_speed
            a.model, a.data = p.model._address, d._address
            a.qpos, a.qvel, a.ctrl = address(d.qpos), address(d.qvel), address(d.ctrl)
            a.qfrc_applied = address(d.qfrc_applied)
            for name, v in keep.items():
                setattr(a, name, address(v))
            a.cols, a.col_u, a.col_ctrl, a.n_ctrl = layout.width, col_u, col_ctrl, self.n_ctrl
            a.k, a.status = address(self.k) + 8 * b, address(self.status) + 8 * b
            a.obs, a.state = address(self.obs[b]), address(self.state[b])
            a.u, a.extra = address(self.u[b]), address(self.extra[b])
            a.ctl = ctypes.addressof(self._ctls[b]) if controllers is not None else None
            if self.chains[b] is not None:
                a.chain = ctypes.addressof(self._chains[b])
                a.col_applied, a.col_meas = layout.start("u_applied"), layout.start("measured")
                self._chain_arrays(b)
        self._engine = Engine(
            B=B,
            arms=ctypes.addressof(self._arms),
            mj_step=lib.mj_step_address,
            mj_inverse=lib.mj_inverse_address,
        )
        self._ref = ctypes.addressof(self._engine)
        t = default_threads(B) if threads is None else max(1, int(threads))
        self.threads = t
        self._pool = lib.ioc_pool_new(t) if t > 1 and controllers is None else None

    def _bind_controller(self, b):
        arrays, scalars = _controller_arrays(self.controllers[b])
        self._ctl_keep[b] = arrays
        c = self._ctls[b]
        ctypes.memset(ctypes.addressof(c), 0, ctypes.sizeof(Ctrl))
        for name, v in arrays.items():
            setattr(c, name, address(v))
        for name, v in scalars.items():
            setattr(c, name, v)

    def _chain_arrays(self, b):
        """Arm b's chain parameters and state as arrays for its ``Chain``."""
        p, n = self.chains[b].p, self.n
        keep = {
            "meas": np.zeros((p.sensor_delay + 1) * 2 * n),
            "cmd": np.zeros((p.command_delay + 1) * n),
            **{name: np.zeros(n) for name in ("q_prev", "v_filt", "u_prev", "y", "motor_q")},
        }
        if p.play is not None:
            keep["play"] = _f64(p.play)
        if p.quantum is not None:
            keep["quantum"] = _f64(p.quantum)
        if p.gain is not None:
            keep["gain"] = _f64(p.gain)
        if p.rate_step is not None:
            keep["rate_step"] = _f64(p.rate_step)
        if p.drive_beta is not None:
            keep["drive_beta"] = _f64(p.drive_beta)
        if p.motor is not None:
            keep["motor"] = _f64(p.motor).ravel()
        c = self._chains[b]
        for name, v in keep.items():
            setattr(c, name, address(v))
        c.sensor_delay, c.velocity, c.velocity_alpha = p.sensor_delay, p.velocity, p.velocity_alpha
        c.period, c.command_delay = p.period, p.command_delay
        self._chain_keep[b] = keep

    def _bind_chain(self, b):
        for name in CHAIN_STATE:
            self._chain_keep[b][name][:] = 0.0

    def _bind_block(self, b, feed):
        keep = {
            "q_ref": _f64(feed.q_ref),
            "dq_ref": _f64(feed.dq_ref),
            "ddq_ref": _f64(feed.ddq_ref),
        }
        if feed.noise is not None:
            keep.update(noise_q=_f64(feed.noise[0]), noise_dq=_f64(feed.noise[1]))
        if feed.disturbance is not None:
            keep["dist"] = _f64(feed.disturbance)
        a = self._arms[b]
        for name in ("q_ref", "dq_ref", "ddq_ref", "noise_q", "noise_dq", "dist"):
            setattr(a, name, address(keep[name]) if name in keep else None)
        a.lo, a.hi, a.rows = feed.lo, feed.hi, address(self.buf[b])
        self._keep[b]["block"] = keep

    def finish(self, b):
        """The controller's final state, as the Python engine leaves it."""
        if self.controllers is None:
            return
        c, keep = self.controllers[b], self._ctl_keep[b]
        for name in ("resets", "x", "w", "P", "integ", "theta"):
            if name in keep and hasattr(c, name):
                setattr(c, name, keep[name].tolist())

    def sense(self, b0=0, b1=None):
        return self.lib.ioc_sense(self._ref, b0, self.B if b1 is None else b1)

    def run_block(self, b, stop=None):
        return self.lib.ioc_run_block(self._ref, b)

    def period(self):
        return self.lib.ioc_period(self._ref, self._pool)

    def act(self, actions: np.ndarray, normalized: bool) -> int:
        """``u`` from a vector env's actions (B, n), as ``env.torques`` gives them, then
        ``period()``; returns what ``period()`` returns."""
        return self.lib.ioc_env_act(self._ref, self._pool, address(actions), int(normalized))

    def outputs(
        self,
        high: int,
        velocity_weight: float,
        failed: float,
        resetting: int,
        rewards: np.ndarray | None = None,
    ) -> tuple:
        """A vector env's outputs of a period (``env.c``), in new arrays: every arm's reward
        (B) as ``env.reward`` gives it (or ``rewards``), 0 for the arms in ``resetting`` and
        ``failed`` for torques that are not finite; its bounded observation (B, 4n) as
        ``env.clip_observation`` gives it; the terminated, truncated and done flags of the
        arms not resetting, and the number done. ``high`` (4n) and ``resetting`` (B bools)
        are addresses: the caller keeps those arrays."""
        B, m = self.B, 4 * self.n
        buf, flags = np.empty(B * (m + 1)), np.empty(3 * B, bool)  # one allocation each
        fa, ba = address(buf), address(flags)
        reward = buf[B * m :]
        if rewards is not None:
            reward[:] = rewards
        n_done = self.lib.ioc_env_outputs(
            self._ref,
            high,
            velocity_weight,
            failed,
            resetting,
            rewards is None,
            fa + 8 * B * m,
            fa,
            ba,
            ba + B,
            ba + 2 * B,
        )
        obs, (terminated, truncated, done) = buf[: B * m].reshape(B, m), flags.reshape(3, B)
        return reward, obs, terminated, truncated, done, n_done

    def close(self):
        if self._pool:
            self.lib.ioc_pool_free(self._pool)
            self._pool = None

    def __del__(self):
        self.close()
