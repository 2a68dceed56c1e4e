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

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import stability_grid as grid  # noqa: E402

SLOPES = (0.0, 0.05, 0.1, 0.2, 0.5, 1.0)


def main(argv: list[str] | None = None) -> int:
    from ioc_mujoco import api
    from ioc_mujoco import verdict as V

    p = grid.dump_parser(__doc__)
    args = p.parse_args(argv)
    base, rows, judged = grid.read_dump(args)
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
