"""The compiled kernel: the C engine (``engine.c``, ``controllers.c``; ``kernel.engine``), the
Gymnasium envs' side of a period (``env.c``) and the logs' poses (``kinematics.c``), built on
first use and cached.

The C sources ship with the package and are compiled with the system's C compiler into
``$IOC_MUJOCO_CACHE`` (default ``~/.cache/ioc_mujoco``); without a compiler, or with
``IOC_MUJOCO_KERNEL=python``, the Python engine (``run.engine.PyEngine``) runs instead, bit for
bit the same.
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

HERE = Path(__file__).parent
# The engine's period (engine.c), its built-in laws (controllers.c), the Gymnasium envs' side
# (env.c) and many poses per call for the logs (kinematics.c), in one library
SOURCES = tuple(
    HERE / f for f in ("engine.h", "engine.c", "controllers.c", "env.c", "kinematics.c")
)
CFLAGS = ["-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math", "-std=c99"]

_lib = None
_why_not: str | None = None


def cache_dir() -> Path:
    return Path(os.environ.get("IOC_MUJOCO_CACHE") or Path.home() / ".cache" / "ioc_mujoco")


def _compiler() -> str | None:
    cc = os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc"
    cc = cc.split()[0]
    return shutil.which(cc) or shutil.which("cc") or shutil.which("gcc")


def _build() -> Path:
    source = b"".join(s.read_bytes() for s in SOURCES)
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
            [
                cc,
                *CFLAGS,
                "-o",
                str(out),
                *(str(s) for s in SOURCES if s.suffix == ".c"),
                "-lm",
                "-lpthread",
            ],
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
        _declare(lib)
        lib.mj_step_address, lib.mj_inverse_address, lib.mj_kinematics_address = _mujoco_addresses()
        _lib = lib
    except (OSError, RuntimeError) as exc:
        _why_not = str(exc)
    return _lib


# Each C function's return and argument types: i int64, d double, p address ("" none)
_SIGNATURES = {
    "ioc_sense": ("i", "pii"),
    "ioc_run_block": ("i", "pi"),
    "ioc_period": ("i", "pp"),
    "ioc_pool_new": ("p", "i"),
    "ioc_pool_free": ("", "p"),
    "ioc_env_act": ("i", "pppi"),
    "ioc_env_outputs": ("i", "ppddpippppp"),
    "ioc_ekf_gain_path": ("i", "pidddddpp"),
    "ioc_poses": ("", "ppppipippipppp"),
}
_TYPES = {"i": ctypes.c_int64, "d": ctypes.c_double, "p": ctypes.c_void_p, "": None}


def _declare(lib: ctypes.CDLL) -> None:
    for name, (ret, args) in _SIGNATURES.items():
        fn = getattr(lib, name)
        fn.restype = _TYPES[ret]
        fn.argtypes = [_TYPES[a] for a in args]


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
    resets = lib.ioc_ekf_gain_path(
        h.ctypes.data, len(h), p0, q, r, eta, trace_max, lam.ctypes.data, p.ctypes.data
    )
    state[:] = p.tolist()
    return lam, int(resets)


def why_not() -> str | None:
    load()
    return _why_not


def why_not_built() -> str | None:
    """Why the compiled kernel is not there (no compiler, IOC_MUJOCO_KERNEL=python), or None."""
    return None if load() is not None else why_not()
