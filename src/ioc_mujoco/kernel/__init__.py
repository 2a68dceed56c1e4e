"""The compiled fast path of the closed loop (``loop.c``), built on first use and cached.

``run`` is a drop-in for ``loop.run`` when the plant is the MuJoCo arm and the controller the
paper's: it gives bit-identical rows (tests/test_kernel.py), at the speed of MuJoCo itself.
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
import time
from pathlib import Path

import mujoco
import numpy as np

SOURCE = Path(__file__).with_name("loop.c")
CFLAGS = ["-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math", "-std=c99"]

_lib = None
_why_not: str | None = None

P_DOUBLE = ctypes.POINTER(ctypes.c_double)
P_INT64 = ctypes.POINTER(ctypes.c_int64)


class _Ctx(ctypes.Structure):
    _fields_ = [
        ("n", ctypes.c_int64), ("substeps", ctypes.c_int64), ("steps", ctypes.c_int64),
        ("max_speed", ctypes.c_double),
        ("alpha", ctypes.c_double), ("beta", ctypes.c_double), ("gamma", ctypes.c_double),
        ("p0", ctypes.c_double), ("q", ctypes.c_double), ("r", ctypes.c_double),
        ("trace_max", ctypes.c_double), ("gain", ctypes.c_double),
        ("w_fixed", P_DOUBLE), ("eta", P_DOUBLE), ("pbar", P_DOUBLE), ("limit", P_DOUBLE),
        ("q_ref", P_DOUBLE), ("dq_ref", P_DOUBLE),
        ("x", P_DOUBLE), ("w", P_DOUBLE), ("P", P_DOUBLE), ("h_prev", P_DOUBLE),
        ("has_prev", P_INT64), ("resets", P_INT64),
        ("model", ctypes.c_void_p), ("data", ctypes.c_void_p),
        ("qpos", P_DOUBLE), ("qvel", P_DOUBLE), ("ctrl", P_DOUBLE),
        ("mj_step", ctypes.c_void_p),
        ("rows", P_DOUBLE),
        ("noise_q", P_DOUBLE), ("noise_dq", P_DOUBLE), ("dist", P_DOUBLE),
        ("qfrc_applied", P_DOUBLE),
    ]  # fmt: skip


def cache_dir() -> Path:
    return Path(os.environ.get("IOC_MUJOCO_CACHE") or Path.home() / ".cache" / "ioc_mujoco")


def _compiler() -> str | None:
    cc = os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc"
    cc = cc.split()[0]
    return shutil.which(cc) or shutil.which("cc") or shutil.which("gcc")


def _build() -> Path:
    source = SOURCE.read_bytes()
    cc = _compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (set CC, or install gcc)")
    key = hashlib.sha256(source + " ".join(CFLAGS).encode() + sys.platform.encode()).hexdigest()
    target = cache_dir() / f"ioc_loop-{key[:16]}.so"
    if target.exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        out = Path(tmp) / target.name
        done = subprocess.run([cc, *CFLAGS, "-o", str(out), str(SOURCE), "-lm"],
                              capture_output=True, text=True)  # fmt: skip
        if done.returncode != 0:
            raise RuntimeError(f"{cc} failed: {done.stderr.strip()[:500]}")
        os.replace(out, target)  # atomic: concurrent builders never see half a file
    return target


def _mj_step_address() -> int:
    lib_dir = Path(mujoco.__file__).parent
    libs = sorted(lib_dir.glob("libmujoco.so*")) + sorted(lib_dir.glob("libmujoco*.dylib"))
    if not libs:
        raise RuntimeError(f"libmujoco not found in {lib_dir}")
    lib = ctypes.CDLL(str(libs[0]), mode=ctypes.RTLD_GLOBAL)
    return ctypes.cast(lib.mj_step, ctypes.c_void_p).value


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
        lib.ioc_run_block.argtypes = [ctypes.POINTER(_Ctx), ctypes.c_int64, ctypes.c_int64,
                                      P_INT64, P_INT64]  # fmt: skip
        lib.mj_step_address = _mj_step_address()
        _lib = lib
    except (OSError, RuntimeError) as exc:
        _why_not = str(exc)
    return _lib


def why_not() -> str | None:
    load()
    return _why_not


def applies(plant, controller) -> bool:
    """The kernel runs the MuJoCo plant with the paper's controller, up to 16 joints."""
    from ..neural_controller import InverseOptimalNeural
    from ..plants.mujoco_arm import MujocoArm

    return (type(plant) is MujocoArm and type(controller) is InverseOptimalNeural
            and controller.n <= 16 and load() is not None)  # fmt: skip


def _ptr(a: np.ndarray, kind=P_DOUBLE):
    return a.ctypes.data_as(kind)


def run(
    plant, controller, q_ref, dq_ref, steps, max_speed, observers=(), block=1000, stop=None,
    noise=None, disturbance=None,
):  # fmt: skip
    """``loop.run`` on the compiled kernel; same arguments, same Record."""
    from ..loop import Record, StopFlag, columns, hand_over

    lib = load()
    n = controller.n
    cols = columns(n)
    rows = np.full((steps + 1, len(cols)), np.nan)
    plant.reset()
    controller.reset()
    f64 = lambda v: np.ascontiguousarray(v, dtype=np.float64)  # noqa: E731
    keep = {  # arrays the context points into: they must outlive the run
        "w_fixed": f64(controller.w_fixed), "eta": f64(controller.eta),
        "pbar": f64(controller.pbar), "limit": f64(controller.limit),
        "q_ref": f64(q_ref), "dq_ref": f64(dq_ref),
        "x": f64(controller.x), "w": f64(controller.w),
        "P": f64(controller.P), "h_prev": np.zeros(2 * n),
        "has_prev": np.zeros(1, np.int64), "resets": np.zeros(2 * n, np.int64),
    }  # fmt: skip
    optional = {
        "noise_q": None if noise is None else f64(noise[0]),
        "noise_dq": None if noise is None else f64(noise[1]),
        "dist": None if disturbance is None else f64(disturbance),
    }
    keep.update({k: v for k, v in optional.items() if v is not None})
    d = plant.data
    a, b, g = controller.sig
    ctx = _Ctx(
        n=n, substeps=plant.n_substeps, steps=steps, max_speed=max_speed,
        alpha=a, beta=b, gamma=g, p0=controller.p0, q=controller.q, r=controller.r,
        trace_max=controller.trace_max, gain=controller.gain,
        **{k: _ptr(v, P_INT64 if v.dtype == np.int64 else P_DOUBLE) for k, v in keep.items()},
        **{k: None for k, v in optional.items() if v is None},
        model=plant.model._address, data=d._address,
        qpos=_ptr(d.qpos), qvel=_ptr(d.qvel), ctrl=_ptr(d.ctrl),
        mj_step=lib.mj_step_address, rows=_ptr(rows), qfrc_applied=_ptr(d.qfrc_applied),
    )  # fmt: skip
    last, diverged = ctypes.c_int64(0), ctypes.c_int64(0)
    flag = stop if stop is not None else StopFlag()
    done, handed, ended, interrupted = 0, 0, False, False
    start = time.perf_counter()
    try:
        while not ended:
            if flag.set:
                interrupted = True
                break
            hi = min(done + block, steps + 1)
            ended = bool(lib.ioc_run_block(ctypes.byref(ctx), done, hi,
                                           ctypes.byref(last), ctypes.byref(diverged)))  # fmt: skip
            done = last.value + 1
            if not ended:
                handed = hand_over(observers, rows, handed, done)
    except KeyboardInterrupt:
        interrupted = True
    wall = time.perf_counter() - start
    hand_over(observers, rows, handed, done)
    # Hand the controller's final state back, as the Python loop leaves it.
    controller.resets = keep["resets"].tolist()
    controller.x = keep["x"].tolist()
    controller.w = keep["w"].tolist()
    controller.P = keep["P"].tolist()
    diverged_at = last.value if ended and diverged.value else None
    return Record(rows[:done], cols, diverged_at, interrupted, wall)
