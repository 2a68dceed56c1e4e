"""``ioc-mujoco study --model ARM --out DIR [--budget tiny|small|full] [--seed N] [--seeds K]``."""

from __future__ import annotations

import time
from pathlib import Path

from .. import tuning
from .protocol import run_study


def main_study(args) -> int:
    proto = tuning.protocol(args.scenario, args.model, args.set or (), bandwidth=args.bandwidth)
    out = (
        Path(args.out)
        if args.out
        else (Path("studies_out") / f"{proto.label}-{time.strftime('%Y%m%d-%H%M%S')}")
    )
    path = run_study(
        proto,
        out,
        args.budget,
        args.seed,
        args.kinds,
        args.executor,
        args.workers,
        True,
        args.resume,
        args.overwrite,
        (args.scenario, args.model),
        args.seeds,
    )
    print(f"wrote {path}, {out / 'results.csv'}, {out / 'test_set.png'}, {out / 'scenarios'}/")
    if (out / "convergence.png").exists():
        print(f"  and {out / 'convergence.png'}")
    return 0
