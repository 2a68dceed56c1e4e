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
    if max(vals) - min(vals) > 1e-3 * max(abs(med), 1e-12):
        return f"{med:.3g} ({min(vals):.3g}–{max(vals):.3g})"
    return f"{med:.3g}"


def robustness(rows: list[dict]) -> str:
    cases = list(dict.fromkeys(r["case"] for r in rows))
    ctls = list(dict.fromkeys(r["controller"] for r in rows))
    head = "| case | " + " | ".join(ctls) + " |"
    lines = [
        "RMS error joint 1 / joint 2 over [5 s, 20 s] in mrad; max \\|u\\| in N m; diverged runs.",
        "",
        head,
        "|" + "---|" * (len(ctls) + 1),
    ]
    for case in cases:
        cells = []
        for ctl in ctls:
            rs = [r for r in rows if r["case"] == case and r["controller"] == ctl]
            ok = [r for r in rs if r["status"] == "ok"]
            div = sum(r["status"] != "ok" for r in rs)
            e1 = _cell([_f(r["rms_error_rad_1"]) for r in ok])
            e2 = _cell([_f(r["rms_error_rad_2"]) for r in ok])
            u = "/".join(_cell([_f(r[f"max_abs_torque_nm_{j}"]) for r in ok], 1.0)
                         for j in (1, 2))  # fmt: skip
            tail = f"; **{div}/{len(rs)} diverged**" if div else ""
            cells.append(f"{e1} / {e2}; u {u}{tail}" if ok else f"**{div}/{len(rs)} diverged**")
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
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
