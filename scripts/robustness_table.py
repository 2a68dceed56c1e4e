"""Markdown tables and a figure of a sweep's results.csv.

    python scripts/robustness_table.py runs/test_set/results.csv --figure docs/results/test_set.png
    python scripts/robustness_table.py --startup runs/test_set/results.csv
    python scripts/robustness_table.py --matrix robust runs/test_set/results.csv

Default: one row per case and controller, the RMS error of each joint over [5 s, 20 s] in mrad
(median over seeds, with the range where seeds differ), the largest |torque| in N m, and how
many runs diverged; ``--figure`` draws the same errors per case, log scale. ``--startup``: the
settling time to 1 mrad and the peak torque of the cases whose name starts with "nominal".
"""

from __future__ import annotations

import argparse
import csv
import statistics
from pathlib import Path


def _f(x: str) -> float:
    return float(x) if x not in ("", None) else float("nan")


def _cell(vals: list[float], scale: float = 1e3) -> str:
    vals = [v * scale for v in vals if v == v]
    if not vals:
        return "—"
    med = statistics.median(vals)
    lo, hi = f"{min(vals):.3g}", f"{max(vals):.3g}"
    return f"{med:.3g} ({lo}–{hi})" if lo != hi else f"{med:.3g}"


def robustness(rows: list[dict]) -> str:
    cases = list(dict.fromkeys(r["case"] for r in rows))
    ctls = list(dict.fromkeys(r["controller"] for r in rows))
    joints = sorted(
        {int(k.rsplit("_", 1)[1]) for r in rows for k in r if k.startswith("rms_error_rad_")}
    )
    head = (
        ["case", "controller"]
        + [f"RMS error joint {j} (mrad)" for j in joints]
        + ["max \\|u\\| (N m)", "diverged"]
    )
    lines = [
        "RMS errors over [5 s, 20 s]: median over seeds, (min–max) where the seeds differ.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for case in cases:
        for ctl in ctls:
            rs = [r for r in rows if r["case"] == case and r["controller"] == ctl]
            ok = [r for r in rs if r["status"] == "ok"]
            errs = [_cell([_f(r[f"rms_error_rad_{j}"]) for r in ok]) for j in joints]
            u = " / ".join(
                _cell([_f(r[f"max_abs_torque_nm_{j}"]) for r in ok], 1.0) for j in joints
            )
            bad = sum(r["status"] != "ok" for r in rs)
            div = "no" if not bad else f"**yes, {bad} of {len(rs)}**"
            lines.append(f"| {case} | {ctl} | " + " | ".join(errs) + f" | {u} | {div} |")
    return "\n".join(lines)


def startup(rows: list[dict]) -> str:
    cases = [c for c in dict.fromkeys(r["case"] for r in rows) if c.startswith("nominal")]
    ctls = list(dict.fromkeys(r["controller"] for r in rows))
    head = ["controller"] + [f"{c}: settling to 1 mrad (s) / peak torque (N m)" for c in cases]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for ctl in ctls:
        cells = []
        for case in cases:
            rs = [
                r
                for r in rows
                if r["case"] == case and r["controller"] == ctl and r["status"] == "ok"
            ]
            if not rs:
                cells.append("diverged")
                continue
            r = rs[0]
            settle = " / ".join(
                "never"
                if r[f"settling_time_s_{j}"] in ("", None)
                else f"{_f(r[f'settling_time_s_{j}']):.2f}"
                for j in (1, 2)
            )
            peak = " / ".join(f"{_f(r[f'max_abs_torque_nm_{j}']):.3g}" for j in (1, 2))
            cells.append(f"{settle} s; {peak} N m")
        lines.append(f"| {ctl} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def matrix(rows: list[dict], pick: str) -> str:
    """Cases x controllers whose name contains ``pick``: 'joint 1 / joint 2' RMS in mrad."""
    cases = list(dict.fromkeys(r["case"] for r in rows))
    ctls = [c for c in dict.fromkeys(r["controller"] for r in rows) if pick in c]
    lines = ["| case | " + " | ".join(ctls) + " |", "|" + "---|" * (len(ctls) + 1)]
    for case in cases:
        cells = []
        for ctl in ctls:
            rs = [r for r in rows if r["case"] == case and r["controller"] == ctl]
            ok = [r for r in rs if r["status"] == "ok"]
            if len(ok) < len(rs):
                cells.append("**D**" if not ok else f"**D {len(rs) - len(ok)}/{len(rs)}**")
                continue
            meds = [
                statistics.median(_f(r[f"rms_error_rad_{j}"]) * 1e3 for r in ok) for j in (1, 2)
            ]
            cells.append(" / ".join(f"{m:.2g}" for m in meds))
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figure(rows: list[dict], png: Path) -> Path:
    """RMS error per case (x) and controller (marker), one panel per joint, log scale."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(dict.fromkeys(r["case"] for r in rows))
    ctls = list(dict.fromkeys(r["controller"] for r in rows))
    fig, axes = plt.subplots(2, 1, figsize=(13, 8.5), sharex=True)
    markers = "os^vD<>phX*P"
    for ax, j in zip(axes, (1, 2), strict=True):
        for k, ctl in enumerate(ctls):
            xs, ys, xf = [], [], []
            for i, case in enumerate(cases):
                rs = [r for r in rows if r["case"] == case and r["controller"] == ctl]
                ok = [_f(r[f"rms_error_rad_{j}"]) * 1e3 for r in rs if r["status"] == "ok"]
                x = i + (k - (len(ctls) - 1) / 2) * 0.06
                if ok:
                    xs.append(x)
                    ys.append(statistics.median(ok))
                else:
                    xf.append(x)
            style = "-" if "robust" in ctl else ":"
            line = ax.plot(
                xs, ys, marker=markers[k % len(markers)], linestyle=style, lw=0.8, ms=5, label=ctl
            )[0]
            if xf:
                ax.plot(xf, [3e3] * len(xf), "x", color=line.get_color(), ms=8)
        ax.set_yscale("log")
        ax.set_ylabel(f"RMS error joint {j} (mrad)")
        ax.grid(alpha=0.3, which="both", axis="y")
    axes[0].set_title(
        "Test set: RMS error over [5, 20] s (median over seeds); x at the top: diverged",
        fontsize=10,
    )
    axes[1].set_xticks(range(len(cases)))
    axes[1].set_xticklabels(cases, rotation=30, ha="right", fontsize=8)
    axes[0].legend(fontsize=7, ncol=3, loc="upper left")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png


def main() -> None:
    from ioc_mujoco.logs.mcap_sink import versions

    print("versions: " + ", ".join(f"{k} {v}" for k, v in versions().items()))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", type=Path)
    ap.add_argument("--startup", action="store_true")
    ap.add_argument(
        "--matrix",
        metavar="NAME_PART",
        help="cases x the controllers whose name contains NAME_PART",
    )
    ap.add_argument("--figure", type=Path, help="also draw the errors to this PNG")
    args = ap.parse_args()
    with open(args.results, newline="") as f:
        rows = list(csv.DictReader(f))
    if args.startup:
        print(startup(rows))
    elif args.matrix:
        print(matrix(rows, args.matrix))
    else:
        print(robustness(rows))
    if args.figure:
        print(f"wrote {figure(rows, args.figure)}")


if __name__ == "__main__":
    main()
