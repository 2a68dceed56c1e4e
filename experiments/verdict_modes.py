"""Where the linear model of the verdict grows: the growing modes' frequencies against the
torque the run itself commands, for the runs of a stability grid that the limits hold.

    python experiments/stability_grid.py --arm lite6 --runs 100 --seed 3 --twins \\
        --dump --menagerie DIR        # first: the grid's runs and verdicts
    python experiments/verdict_modes.py --arm lite6 --runs 100 --twins --menagerie DIR --cases 6

For each run whose linear model has a growing mode (radius above 1) and whose command sits at a
torque limit over [5, 20] s ("limited"), it prints the growing modes of the model at its first
sample (both slope ends, in Hz: the angle of each eigenvalue per period), the strongest line of
the run's commanded torque above 10 Hz on the joint that spends most time at its limit, and
that share.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import stability_grid as grid  # noqa: E402


def growing_hz(M: np.ndarray, period: float) -> list[float]:
    """The frequencies (Hz) of the modes of M outside the unit circle, one per conjugate pair."""
    ev = np.linalg.eigvals(M)
    big = ev[(np.abs(ev) > 1.0) & (ev.imag >= 0.0)]
    return sorted(float(np.angle(e)) / (2 * np.pi * period) for e in big)


def torque_line(u: np.ndarray, period: float) -> float:
    """The frequency (Hz) of the strongest line above 10 Hz of one joint's torque."""
    x = u - u.mean()
    f = np.fft.rfftfreq(len(x), period)
    p = np.abs(np.fft.rfft(x))
    hi = f > 10.0
    return float(f[hi][np.argmax(p[hi])])


def main(argv: list[str] | None = None) -> int:
    from ioc_mujoco import api
    from ioc_mujoco import verdict as V

    p = grid.dump_parser(__doc__)
    p.add_argument("--cases", type=int, default=6)
    args = p.parse_args(argv)
    base, rows, judged = grid.read_dump(args)
    print(
        "| run | verdict | growing modes, s = 0 (Hz) | growing modes, s = 1 (Hz) "
        "| torque's line (Hz) | at its limit | worst RMS (mrad) |"
    )
    print("|---|---|---|---|---|---|---|")
    shown = 0
    for r, v in zip(rows, judged, strict=True):
        if r["outcome"] != "limited" or not v["radius"] or v["radius"] <= 1.0:
            continue
        if shown >= args.cases:
            break
        s = api.resolve(base, overrides=r["set"])
        _, _, linear, _ = V.linear_model(s)
        T = s.control.period
        modes = [growing_hz(linear["models"][end][0]["M"], T) for end in (0.0, 1.0)]
        res = api.simulate(s, keep="all")
        at = (res.t >= 5.0) & np.all(np.isfinite(res.u), axis=1)
        u = res.u[at]
        share = (np.abs(u) >= np.array(s.plant.torque_limit)).mean(axis=0)
        j = int(np.argmax(share))
        fmt = lambda hz: ", ".join(f"{x:.1f}" for x in hz) or "none"  # noqa: E731
        print(
            f"| {r['index']} | {v['verdict']} | {fmt(modes[0])} | {fmt(modes[1])} "
            f"| {torque_line(u[:, j], T):.1f} (joint {j + 1}) | {100 * share[j]:.0f} % "
            f"| {1e3 * max(r['rms_error_rad']):.3g} |"
        )
        shown += 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
