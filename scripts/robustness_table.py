"""Markdown tables of a sweep's results.csv: the robustness table and a confusion table.

    python scripts/robustness_table.py runs/robustness/results.csv
    python scripts/robustness_table.py --confusion runs/stability/results.csv

Robustness: one row per case, per controller the RMS error of each joint over [5 s, 20 s] in
mrad (median over seeds, with the range where seeds differ), the largest |torque| in N m, and
how many runs diverged. Confusion: the stability condition (``ioc-mujoco check``) against what
the runs did, over every inverse optimal run of the sweep.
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
    joints = sorted({int(k.rsplit("_", 1)[1]) for r in rows for k in r
                     if k.startswith("rms_error_rad_")})  # fmt: skip
    head = (["case", "controller"] + [f"RMS error joint {j} (mrad)" for j in joints]
            + ["max \\|u\\| (N m)", "diverged"])  # fmt: skip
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
            u = " / ".join(_cell([_f(r[f"max_abs_torque_nm_{j}"]) for r in ok], 1.0)
                           for j in joints)  # fmt: skip
            bad = sum(r["status"] != "ok" for r in rs)
            div = "no" if not bad else f"**yes, {bad} of {len(rs)}**"
            lines.append(f"| {case} | {ctl} | " + " | ".join(errs) + f" | {u} | {div} |")
    return "\n".join(lines)


def confusion(rows: list[dict]) -> str:
    rs = [r for r in rows if r.get("predicted_stable") in ("true", "false")]
    counts = {(p, d): 0 for p in ("true", "false") for d in (True, False)}
    for r in rs:
        counts[(r["predicted_stable"], r["status"] != "ok")] += 1
    return "\n".join([
        f"Condition w'2^2 Pbar22 < 2 on every joint, against the outcome ({len(rs)} runs):",
        "",
        "| predicted | diverged | did not diverge |",
        "|---|---|---|",
        f"| stable | {counts[('true', True)]} | {counts[('true', False)]} |",
        f"| unstable | {counts[('false', True)]} | {counts[('false', False)]} |",
    ])  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", type=Path)
    ap.add_argument("--confusion", action="store_true")
    args = ap.parse_args()
    with open(args.results, newline="") as f:
        rows = list(csv.DictReader(f))
    print(confusion(rows) if args.confusion else robustness(rows))


if __name__ == "__main__":
    main()
