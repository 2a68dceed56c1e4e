"""``ioc-mujoco sweep SPEC.toml --out DIR``."""

from __future__ import annotations

import time

from .protocol import sweep


def main_sweep(args) -> int:
    """Run the sweep ``args`` ask for; prints where its results.csv went."""
    start = time.perf_counter()
    results = sweep(
        args.spec,
        args.out,
        executor=args.executor,
        workers=args.workers,
        logs=args.logs,
        progress=True,
        overwrite=args.overwrite,
        resume=args.resume,
    )
    print(f"wrote {results} in {time.perf_counter() - start:.1f} s")
    return 0
