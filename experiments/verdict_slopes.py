"""Where the linear model of the verdict misses: the runs of a stability grid that track but are
not called stable, with the sigmoid slopes their identifier learned and the model's radius at
those slopes.

    python experiments/stability_grid.py --arm lite6 --runs 100 --seed 3 --twins \\
        --dump --menagerie DIR        # first: the grid's runs and verdicts
    python experiments/verdict_slopes.py --arm lite6 --runs 100 --twins --menagerie DIR --cases 4

The model is evaluated at the two ends of the slope s = w_j1 S'(chi_j), 0 and 1. Each case here
is run again (20 s, every row kept) and its slopes taken as the median over the last quarter;
the radius is then the model's worst over the samples at those slopes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import stability_grid as grid  # noqa: E402


def learned_slopes(res, idf, neuron: int, chi: np.ndarray, k: int) -> np.ndarray:
    """Each joint's median of w_j1 S'(chi_j) over the rows from k on."""
    from ioc_mujoco.paper.rhonn import sigmoid_slope

    out = []
    for i in range(chi.shape[1]):
        d = sigmoid_slope(chi[k:, i], idf.alpha, idf.beta[i], idf.gamma)
        out.append(np.median(res.weights[k:, i, neuron, 0] * d))
    return np.array(out)


def main(argv: list[str] | None = None) -> int:
    from ioc_mujoco import api
    from ioc_mujoco import verdict as V
    from ioc_mujoco.control import stability as lin
    from ioc_mujoco.paper.inverse_optimal import LAW_GAINS, pbar
    from ioc_mujoco.run.kernel import ekf_gain_path

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--arm", required=True)
    p.add_argument("--runs", type=int, required=True)
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--twins", action="store_true")
    p.add_argument("--menagerie")
    p.add_argument("--out", default=str(grid.ROOT / "runs" / "stability_grid"))
    p.add_argument("--cases", type=int, default=5)
    args = p.parse_args(argv)
    grid.MENAGERIE = Path(args.menagerie) if args.menagerie else None
    study = grid.load_study()
    base = grid.base_scenario(study, args.arm)
    tag = f"{args.arm}-seed{args.seed}-{args.runs}" + ("-twins" if args.twins else "")
    lines = lambda name: (Path(args.out) / name).read_text().splitlines()  # noqa: E731
    rows = [json.loads(x) for x in lines(f"{tag}.jsonl")]
    judged = [json.loads(x) for x in lines(f"{tag}-verdicts.jsonl")]
    print("| verdict | learned s1 per joint | learned s2 per joint | radius there | RMS (mrad) |")
    print("|---|---|---|---|---|")
    shown = 0
    for r, v in zip(rows, judged, strict=True):
        if r["outcome"] != "tracked" or v["verdict"] == "stable" or shown >= args.cases:
            continue
        s = api.resolve(base, overrides=r["set"])
        ps = V.pieces(s)
        ks = V.samples(s, ps)
        maps = V.linearize(s, ps, ks)
        lam, _ = lin.ekf_gains(s, ks, ekf_gain_path)
        res = api.simulate(s, keep="all")
        idf, ctl, k = s.identifier, s.control, len(res.t) * 3 // 4

        s1 = learned_slopes(res, idf, 0, res.q, k)
        s2 = learned_slopes(res, idf, 1, res.dq, k)
        w = np.array(idf.w_fixed)
        bars = [pbar(np.array(P), np.array(K)) for P, K in zip(ctl.P, ctl.K, strict=True)]
        b12, b22 = np.array([b[0, 1] for b in bars]), np.array([b[1, 1] for b in bars])
        radius = max(
            lin.spectral_radius(
                lin.neural_map(
                    A,
                    B,
                    ctl.period,
                    w[:, 0],
                    w[:, 1],
                    b12,
                    b22,
                    LAW_GAINS[ctl.law],
                    lam[0, :, m],
                    lam[1, :, m],
                    s1,
                    s2,
                )["M"]
            )
            for m, (A, B) in enumerate(maps)
        )
        fmt = lambda a: ", ".join(f"{x:.2f}" for x in a)  # noqa: E731
        rms = 1e3 * max(r["rms_error_rad"])
        print(f"| {v['verdict']} | {fmt(s1)} | {fmt(s2)} | {radius:.4f} | {rms:.3g} |")
        shown += 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
