"""The compiled fast path of the closed loop (``loop.c``), built on first use and cached.

``run`` is a drop-in for ``loop.run`` when the plant is the MuJoCo arm and the controller the
paper's or a built-in baseline: it gives bit-identical rows (tests/test_kernel.py), at the speed
of MuJoCo itself.
The C source ships with the package and is compiled with the system's C compiler into
``$IOC_MUJOCO_CACHE`` (default ``~/.cache/ioc_mujoco``); without a compiler, or with
``IOC_MUJOCO_KERNEL=python``, the Python loop runs instead. ctypes releases the GIL while a block
runs, so several runs proceed in parallel on threads (``simulate_batch``).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

import mujoco
import numpy as np

SOURCE = Path(__file__).with_name("loop.c")
# B arms in lockstep around one Python controller (run/lockstep.py), in the same library
LOCKSTEP_SOURCE = Path(__file__).with_name("lockstep.c")
# many poses per call for the logs' kinematics (logs/kinematics.py)
KINEMATICS_SOURCE = Path(__file__).with_name("kinematics.c")
CFLAGS = ["-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math", "-std=c99"]

_lib = None
_why_not: str | None = None

P_DOUBLE = ctypes.POINTER(ctypes.c_double)
P_INT64 = ctypes.POINTER(ctypes.c_int64)


class _Ctx(ctypes.Structure):
    _fields_ = [
        ("n", ctypes.c_int64),
        ("substeps", ctypes.c_int64),
        ("steps", ctypes.c_int64),
        ("max_speed", ctypes.c_double),
        ("kind", ctypes.c_int64),
        ("alpha", ctypes.c_double),
        ("gamma", ctypes.c_double),
        ("trace_max", ctypes.c_double),
        ("gain", ctypes.c_double),
        ("beta", P_DOUBLE),
        ("p0", P_DOUBLE),
        ("qn", P_DOUBLE),
        ("rn", P_DOUBLE),
        ("w_fixed", P_DOUBLE),
        ("eta", P_DOUBLE),
        ("pbar", P_DOUBLE),
        ("limit", P_DOUBLE),
        ("q_ref", P_DOUBLE),
        ("dq_ref", P_DOUBLE),
        ("x", P_DOUBLE),
        ("w", P_DOUBLE),
        ("P", P_DOUBLE),
        ("h_prev", P_DOUBLE),
        ("has_prev", P_INT64),
        ("resets", P_INT64),
        ("model", ctypes.c_void_p),
        ("data", ctypes.c_void_p),
        ("qpos", P_DOUBLE),
        ("qvel", P_DOUBLE),
        ("ctrl", P_DOUBLE),
        ("mj_step", ctypes.c_void_p),
        ("rows", P_DOUBLE),
        ("noise_q", P_DOUBLE),
        ("noise_dq", P_DOUBLE),
        ("dist", P_DOUBLE),
        ("qfrc_applied", P_DOUBLE),
        ("kp", P_DOUBLE),
        ("kd", P_DOUBLE),
        ("ki", P_DOUBLE),
        ("lam", P_DOUBLE),
        ("ddq_ref", P_DOUBLE),
        ("period", ctypes.c_double),
        ("integ", P_DOUBLE),
        ("ct_model", ctypes.c_void_p),
        ("ct_data", ctypes.c_void_p),
        ("ct_qpos", P_DOUBLE),
        ("ct_qvel", P_DOUBLE),
        ("ct_qacc", P_DOUBLE),
        ("ct_qfrc_inverse", P_DOUBLE),
        ("mj_inverse", ctypes.c_void_p),
        ("theta", P_DOUBLE),
        ("adapt_gain", P_DOUBLE),
        ("fc_width", ctypes.c_double),
        ("k_base", ctypes.c_int64),
    ]


KINDS = {"InverseOptimalNeural": 0, "PD": 1, "PID": 2, "ComputedTorque": 3, "SlotineLi": 4}


def cache_dir() -> Path:
    return Path(os.environ.get("IOC_MUJOCO_CACHE") or Path.home() / ".cache" / "ioc_mujoco")


def _compiler() -> str | None:
    cc = os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc"
    cc = cc.split()[0]
    return shutil.which(cc) or shutil.which("cc") or shutil.which("gcc")


def _build() -> Path:
    sources = (SOURCE, LOCKSTEP_SOURCE, KINEMATICS_SOURCE)
    source = b"".join(s.read_bytes() for s in sources)
    cc = _compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (set CC, or install gcc)")
    key = hashlib.sha256(source + " ".join(CFLAGS).encode() + sys.platform.encode()).hexdigest()
    target = cache_dir() / f"ioc_loop-{key[:16]}.so"
    check = checksum_path(target)
    if target.exists():  # one without a checksum beside it is rebuilt too
        recorded = check.read_text().strip() if check.exists() else None
        if recorded == _sha256(target):
            return target
        if recorded is not None:  # truncated or altered: loading it could end in SIGBUS
            print(
                f"ioc-mujoco: note: the cached kernel {target} does not match its "
                "checksum; rebuilding it",
                file=sys.stderr,
            )
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        out = Path(tmp) / target.name
        done = subprocess.run(
            [cc, *CFLAGS, "-o", str(out), *map(str, sources), "-lm", "-lpthread"],
            capture_output=True,
            text=True,
        )
        if done.returncode != 0:
            raise RuntimeError(f"{cc} failed: {done.stderr.strip()[:500]}")
        staged = checksum_path(out)
        staged.write_text(_sha256(out) + "\n")
        # atomic: concurrent builders never see half a file; the checksum first, so that a
        # kill between the two leaves a mismatch (rebuilt), never an unchecked library
        os.replace(staged, check)
        os.replace(out, target)
    return target


def checksum_path(library: Path) -> Path:
    """Where the SHA-256 of a cached kernel is kept: beside it."""
    return library.with_name(library.name + ".sha256")


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _mujoco_addresses() -> tuple[int, int, int]:
    """Addresses of mj_step, mj_inverse and mj_kinematics in the mujoco wheel's libmujoco."""
    lib_dir = Path(mujoco.__file__).parent
    libs = sorted(lib_dir.glob("libmujoco.so*")) + sorted(lib_dir.glob("libmujoco*.dylib"))
    if not libs:
        raise RuntimeError(f"libmujoco not found in {lib_dir}")
    lib = ctypes.CDLL(str(libs[0]), mode=ctypes.RTLD_GLOBAL)
    address = lambda fn: ctypes.cast(fn, ctypes.c_void_p).value  # noqa: E731
    return address(lib.mj_step), address(lib.mj_inverse), address(lib.mj_kinematics)


def load() -> ctypes.CDLL | None:
    """The compiled kernel, or None (and ``why_not()`` says why)."""
    global _lib, _why_not
    if _lib is not None or _why_not is not None:
        return _lib
    if os.environ.get("IOC_MUJOCO_KERNEL", "c") == "python":
        _why_not = "IOC_MUJOCO_KERNEL=python"
        return None
    try:
        lib = ctypes.CDLL(str(_build()))
        lib.ioc_run_block.restype = ctypes.c_int64
        lib.ioc_run_block.argtypes = [
            ctypes.POINTER(_Ctx),
            ctypes.c_int64,
            ctypes.c_int64,
            P_INT64,
            P_INT64,
        ]
        lib.ioc_ekf_gain_path.restype = ctypes.c_int64
        lib.ioc_ekf_gain_path.argtypes = [
            P_DOUBLE,
            ctypes.c_int64,
            *[ctypes.c_double] * 5,
            P_DOUBLE,
            P_DOUBLE,
        ]
        lib.mj_step_address, lib.mj_inverse_address, lib.mj_kinematics_address = _mujoco_addresses()
        # lockstep.c: the context (kernel.arms.Lock) and the pool are passed by address
        for name in ("ioc_lock_observe", "ioc_lock_step"):
            getattr(lib, name).restype = ctypes.c_int64
            getattr(lib, name).argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64]
        lib.ioc_lock_outputs.restype = ctypes.c_int64
        lib.ioc_lock_outputs.argtypes = (
            [ctypes.c_void_p] * 2
            + [ctypes.c_double] * 2
            + [ctypes.c_void_p, ctypes.c_int64]
            + [ctypes.c_void_p] * 5
        )
        lib.ioc_lock_act.restype = ctypes.c_int64
        lib.ioc_lock_act.argtypes = [ctypes.c_void_p] * 3 + [ctypes.c_int64]
        lib.ioc_lock_step_all.restype = ctypes.c_int64
        lib.ioc_lock_step_all.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        lib.ioc_pool_new.restype = ctypes.c_void_p
        lib.ioc_pool_new.argtypes = [ctypes.c_int64]
        lib.ioc_pool_free.restype = None
        lib.ioc_pool_free.argtypes = [ctypes.c_void_p]
        lib.ioc_poses.restype = None
        lib.ioc_poses.argtypes = (
            [ctypes.c_void_p] * 4
            + [
                ctypes.c_int64,
                ctypes.c_void_p,
                ctypes.c_int64,
                ctypes.c_void_p,
                ctypes.c_void_p,
                ctypes.c_int64,
            ]
            + [ctypes.c_void_p] * 4
        )
        _lib = lib
    except (OSError, RuntimeError) as exc:
        _why_not = str(exc)
    return _lib


def ekf_gain_path(
    h: np.ndarray, p0: float, q: float, r: float, eta: float, trace_max: float, state: list
) -> tuple[np.ndarray, int] | None:
    """``control.stability.ekf_gain_path`` from the regressors h = S(chi) in C (a run's steps
    in well under a millisecond), P's upper triangle ``state`` carried in place; None without
    the compiled kernel."""
    lib = load()
    if lib is None:
        return None
    h = np.ascontiguousarray(h, dtype=np.float64)
    lam = np.empty(len(h))
    p = np.array(state, dtype=np.float64)
    resets = lib.ioc_ekf_gain_path(_ptr(h), len(h), p0, q, r, eta, trace_max, _ptr(lam), _ptr(p))
    state[:] = p.tolist()
    return lam, int(resets)


def why_not() -> str | None:
    load()
    return _why_not


def applies(plant, controller) -> bool:
    """The kernel runs the MuJoCo plant with the built-in controllers, up to 16 joints."""
    from ...plants.mujoco_arm import MujocoArm

    return (
        type(plant) is MujocoArm
        and plant.layout.simple
        and type(controller).__name__ in KINDS
        and type(controller).__module__.startswith("ioc_mujoco.")
        and controller.n <= 16
        and load() is not None
    )


def _ptr(a: np.ndarray, kind=P_DOUBLE):
    return a.ctypes.data_as(kind)


def _controller_arrays(controller, f64) -> tuple[dict, dict]:
    """The controller's parameters and state as arrays for the context, and its scalars."""
    n = controller.n
    kind = KINDS[type(controller).__name__]
    nan = np.full(n, np.nan)
    if kind == 0:
        arrays = {
            "w_fixed": f64(controller.w_fixed),
            "eta": f64(controller.eta),
            "pbar": f64(controller.pbar),
            "beta": f64(controller.beta),
            "p0": f64(controller.p0),
            "qn": f64(controller.q),
            "rn": f64(controller.r),
            "x": f64(controller.x),
            "w": f64(controller.w),
            "P": f64(controller.P),
            "h_prev": np.zeros(2 * n),
            "has_prev": np.zeros(1, np.int64),
            "resets": np.zeros(2 * n, np.int64),
        }
        scalars = dict(
            alpha=controller.alpha,
            gamma=controller.gamma,
            trace_max=controller.trace_max,
            gain=controller.gain,
        )
        return arrays, {"kind": kind, **scalars}
    arrays = {
        "kp": f64(controller.kp),
        "kd": f64(controller.kd),
        "ki": f64(getattr(controller, "ki", nan)),
        "integ": np.zeros(n),
    }
    scalars = {"kind": kind, "period": controller.period}
    if kind == 3:
        d = controller.data
        arrays.update(
            ct_qpos=d.qpos, ct_qvel=d.qvel, ct_qacc=d.qacc, ct_qfrc_inverse=d.qfrc_inverse
        )
        scalars.update(ct_model=controller.model._address, ct_data=d._address)
    if kind == 4:
        arrays.update(
            lam=f64(controller.lam), theta=f64(controller.theta), adapt_gain=f64(controller.gain)
        )
        scalars["fc_width"] = controller.fc_width
    return arrays, scalars


def run(
    plant,
    controller,
    inputs,
    steps,
    max_speed,
    observers=(),
    block=1000,
    stop=None,
    events=(),
):
    """``loop.run`` on the compiled kernel; same arguments, same Record, the same rows."""
    from ..loop import Record, columns, drive

    lib = load()
    n = controller.n
    cols = columns(n)
    buf = np.full((block, len(cols)), np.nan)
    plant.reset()
    controller.reset()
    inputs.restart()
    f64 = lambda v: np.ascontiguousarray(v, dtype=np.float64)  # noqa: E731
    keep, scalars = _controller_arrays(controller, f64)  # the context points into these
    keep["limit"] = f64(controller.limit)
    d = plant.data
    ctx = _Ctx(
        n=n,
        substeps=plant.n_substeps,
        steps=steps,
        max_speed=max_speed,
        **scalars,
        **{k: _ptr(v, P_INT64 if v.dtype == np.int64 else P_DOUBLE) for k, v in keep.items()},
        model=plant.model._address,
        data=d._address,
        qpos=_ptr(d.qpos),
        qvel=_ptr(d.qvel),
        ctrl=_ptr(d.ctrl),
        mj_step=lib.mj_step_address,
        mj_inverse=lib.mj_inverse_address,
        rows=_ptr(buf),
        qfrc_applied=_ptr(d.qfrc_applied),
    )
    pending = dict(events)
    last, diverged = ctypes.c_int64(0), ctypes.c_int64(0)  # diverged: set only as a run ends

    def run_block(feed, progress) -> bool:
        lo, hi = feed.lo, feed.hi
        if lo in pending:  # events apply before their step runs
            plant.apply_event(pending.pop(lo))
        # this block's inputs, indexed from its first step (ctx.k_base)
        arrays = {
            "q_ref": f64(feed.q_ref),
            "dq_ref": f64(feed.dq_ref),
            "ddq_ref": f64(feed.ddq_ref),
        }
        if feed.noise is not None:
            arrays.update(noise_q=f64(feed.noise[0]), noise_dq=f64(feed.noise[1]))
        if feed.disturbance is not None:
            arrays["dist"] = f64(feed.disturbance)
        for name in ("q_ref", "dq_ref", "ddq_ref", "noise_q", "noise_dq", "dist"):
            setattr(ctx, name, _ptr(arrays[name]) if name in arrays else None)
        ctx.k_base = lo
        ended = bool(
            lib.ioc_run_block(ctypes.byref(ctx), lo, hi, ctypes.byref(last), ctypes.byref(diverged))
        )
        progress.done = last.value + 1
        return ended

    done, interrupted, wall = drive(inputs, steps, block, events, stop, observers, buf, run_block)
    # Hand the controller's final state back, as the Python loop leaves it.
    for name in ("resets", "x", "w", "P", "integ", "theta"):
        if name in keep and hasattr(controller, name):
            setattr(controller, name, keep[name].tolist())
    diverged_at = last.value if diverged.value else None
    return Record(done, cols, diverged_at, interrupted, wall)
