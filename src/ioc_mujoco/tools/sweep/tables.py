"""What ``ioc-mujoco table`` prints of a sweep's results.csv: Markdown tables, and a figure.

- ``robustness``: one row per case and controller, the RMS error of each joint (mrad; median
  over seeds, with the range where seeds differ), the largest |torque| (N m), and how many runs
  diverged;
- ``startup``: the settling time to 1 mrad and the peak torque of the cases whose name starts
  with "nominal";
- ``matrix``: cases x the controllers whose name contains a given part, joint 1 / joint 2;
- ``figure``: the errors of ``robustness`` per case, log scale.

results.csv does not record the evaluation window; the runs' scenarios say it ([5 s, 20 s]
unless a run is shorter or its scenario sets another).
"""

from __future__ import annotations

import csv
import statistics
from pathlib import Path

from ...errors import UserError

JOINT_COLUMN = "rms_error_rad_1"  # every sweep row has it: the columns these tables read


def read(path: Path) -> list[dict]:
    """A sweep's results.csv as rows of strings; one line naming the file if it is not one."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except FileNotFoundError:
        raise UserError(f"table: {path}: no such file") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise UserError(f"table: {path}: cannot read it ({exc})") from None
    if not rows or JOINT_COLUMN not in rows[0] or "case" not in rows[0]:
        raise UserError(
            f"table: {path}: not the results.csv of a sweep (no {JOINT_COLUMN} column; a "
            "study's tables are in its report.md)"
        )
    return rows


def _f(x: str) -> float:
    return float(x) if x not in ("", None) else float("nan")


def _cell(vals: list[float], scale: float = 1e3) -> str:
    vals = [v * scale for v in vals if v == v]
    if not vals:
        return "—"
    med = statistics.median(vals)
    lo, hi = f"{min(vals):.3g}", f"{max(vals):.3g}"
    return f"{med:.3g} ({lo}–{hi})" if lo != hi else f"{med:.3g}"


def joints(rows: list[dict]) -> list[int]:
    """The joints the rows have columns for, numbered from 1."""
    return sorted(
        {int(k.rsplit("_", 1)[1]) for r in rows for k in r if k.startswith("rms_error_rad_")}
    )


def robustness(rows: list[dict]) -> str:
    """One row per case and controller: errors, largest torques, divergences."""
    cases = list(dict.fromkeys(r["case"] for r in rows))
    ctls = list(dict.fromkeys(r["controller"] for r in rows))
    js = joints(rows)
    head = (
        ["case", "controller"]
        + [f"RMS error joint {j} (mrad)" for j in js]
        + ["max \\|u\\| (N m)", "diverged"]
    )
    lines = [
        "RMS errors over each run's evaluation window: median over seeds, (min–max) where the "
        "seeds differ.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for case in cases:
        for ctl in ctls:
            rs = [r for r in rows if r["case"] == case and r["controller"] == ctl]
            ok = [r for r in rs if r["status"] == "ok"]
            errs = [_cell([_f(r[f"rms_error_rad_{j}"]) for r in ok]) for j in js]
            u = " / ".join(_cell([_f(r[f"max_abs_torque_nm_{j}"]) for r in ok], 1.0) for j in js)
            bad = sum(r["status"] != "ok" for r in rs)
            div = "no" if not bad else f"**yes, {bad} of {len(rs)}**"
            lines.append(f"| {case} | {ctl} | " + " | ".join(errs) + f" | {u} | {div} |")
    return "\n".join(lines)


def startup(rows: list[dict]) -> str:
    """Per controller, the first seed's settling time and peak torque in the nominal cases."""
    js = joints(rows)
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
                for j in js
            )
            peak = " / ".join(f"{_f(r[f'max_abs_torque_nm_{j}']):.3g}" for j in js)
            cells.append(f"{settle} s; {peak} N m")
        lines.append(f"| {ctl} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def matrix(rows: list[dict], pick: str) -> str:
    """Cases x controllers whose name contains ``pick``: RMS in mrad, joint 1 / joint 2 / ..."""
    js = joints(rows)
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
            meds = [statistics.median(_f(r[f"rms_error_rad_{j}"]) * 1e3 for r in ok) for j in js]
            cells.append(" / ".join(f"{m:.2g}" for m in meds))
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figure(rows: list[dict], png: Path, title: str) -> Path:
    """RMS error per case (x) and controller (marker), one panel per joint, log scale."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(dict.fromkeys(r["case"] for r in rows))
    ctls = list(dict.fromkeys(r["controller"] for r in rows))
    js = joints(rows)
    fig, axes = plt.subplots(len(js), 1, figsize=(13, 4.25 * len(js)), sharex=True, squeeze=False)
    axes = axes[:, 0]
    markers = "os^vD<>phX*P"
    for ax, j in zip(axes, js, strict=True):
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
        f"{title}: RMS error over the evaluation window (median over seeds); x at the top: "
        "diverged",
        fontsize=10,
    )
    axes[-1].set_xticks(range(len(cases)))
    axes[-1].set_xticklabels(cases, rotation=30, ha="right", fontsize=8)
    axes[0].legend(fontsize=7, ncol=3, loc="upper left")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png
