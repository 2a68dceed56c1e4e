"""The runs that the verdict's sign-alternation rule calls stable: what they do, and what the
linear model says of them between its two slope ends.

    python experiments/stability_grid.py --arm two_link --runs 300 --seed 3 --twins \\
        --dump                        # first: the grid's runs and verdicts
    python experiments/verdict_alternation.py --arm two_link --runs 300 --twins

For each run called stable by that rule (w'2 below b, every growing mode at the learned slope
real and negative), it prints the run's outcome, its worst-joint RMS error over [5, 20] s, the
largest share of those periods that a joint's command spends at its torque limit, and the
model's worst spectral radius at slopes from 0 (nothing learned) to 1 (the local slope
learned), the same slope on every joint. Then a line per grid: how many such runs, and how many
never reach a limit.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import stability_grid as grid  # noqa: E402

SLOPES = (0.0, 0.05, 0.1, 0.2, 0.5, 1.0)


def main(argv: list[str] | None = None) -> int:
    from ioc_mujoco import api
    from ioc_mujoco import verdict as V

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--arm", required=True)
    p.add_argument("--runs", type=int, required=True)
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--twins", action="store_true")
    p.add_argument("--chain")
    p.add_argument("--menagerie")
    p.add_argument("--out", default=str(grid.ROOT / "runs" / "stability_grid"))
    args = p.parse_args(argv)
    grid.MENAGERIE = Path(args.menagerie) if args.menagerie else None
    study = grid.load_study()
    study["arms"][args.arm]["runs"] = args.runs
    base, _ = grid.grid(study, args.arm, args.seed, args.twins, args.chain)
    tag = f"{args.arm}-seed{args.seed}-{args.runs}" + ("-twins" if args.twins else "")
    tag += f"-{args.chain}" if args.chain else ""
    lines = lambda name: (Path(args.out) / name).read_text().splitlines()  # noqa: E731
    rows = [json.loads(x) for x in lines(f"{tag}.jsonl")]
    judged = [json.loads(x) for x in lines(f"{tag}-verdicts.jsonl")]
    heads = " | ".join(f"s = {sl:g}" for sl in SLOPES)
    print(f"| run | outcome | worst RMS (mrad) | at a limit | {heads} |")
    print("|---|---|---|---|" + "---|" * len(SLOPES))
    ruled = free = 0
    for r, v in zip(rows, judged, strict=True):
        if v["verdict"] != "stable" or grid.reason_key(v["reason"]) != "sign alternation":
            continue
        s = api.resolve(base, overrides=r["set"])
        linear = V.linear_model(s, SLOPES)[2]
        at = max(r["torque_at_limit_share"])
        ruled += 1
        free += at == 0.0
        radii = " | ".join(f"{linear['radius_by_slope'][sl]:.4g}" for sl in SLOPES)
        worst = 1e3 * max(r["rms_error_rad"])
        print(f"| {r['index']} | {r['outcome']} | {worst:.3g} | {100 * at:.3g} % | {radii} |")
    print(f"\n{ruled} runs called stable by the sign-alternation rule; {free} never at a limit")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
