"""``ioc-mujoco sweep SPEC.toml --out DIR`` and ``ioc-mujoco table DIR/results.csv``."""

from __future__ import annotations

import time
from pathlib import Path

from . import tables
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


def main_table(args) -> int:
    """Print the table ``args`` ask for of a sweep's results.csv; draw the figure if asked."""
    results = Path(args.results)
    if args.figure:  # checked before the tables print: never over the results, nor unasked
        from ...logs.outdir import guard_file
        from ..plot import check_format

        guard_file(Path(args.figure), [results], args.overwrite)
        check_format(Path(args.figure))
    rows = tables.read(results)
    if args.startup:
        print(tables.startup(rows))
    elif args.matrix:
        print(tables.matrix(rows, args.matrix))
    else:
        print(tables.robustness(rows))
    if args.figure:
        print(f"wrote {tables.figure(rows, Path(args.figure), results.parent.name)}")
    return 0
