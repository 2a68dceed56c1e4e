"""What a sweep writes: results.csv in spec order, timings.csv, and the figure results.png."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ...logs import outdir

META = ["index", "run_id", "controller", "case", "seed", "overrides", "status", "error"]
TIMING = ["wall_time_s", "real_time_factor"]


def _columns(rows: list[dict]) -> list[str]:
    cols = list(META)
    for row in rows:
        for k in row:
            if k not in cols and k not in TIMING:
                cols.append(k)
    return cols


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    return v


def write_results(results: Path, timings: Path, ordered: list[dict]) -> None:
    """results.csv and timings.csv of the rows in spec order, each written whole under a
    temporary name, then renamed."""
    cols = _columns(ordered)
    with open(outdir.partial(results), "w", newline="") as f:  # renamed once whole
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for row in ordered:
            w.writerow({k: _cell(row.get(k)) for k in cols})
    with open(outdir.partial(timings), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["run_id", *TIMING])
        for row in ordered:
            w.writerow([row["run_id"], *(row.get(k, "") for k in TIMING)])
    outdir.commit(timings)
    outdir.commit(results)


def plot_results(results: Path, png: Path) -> Path:
    """RMS error per joint for each case and controller (log scale); diverged runs marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(results, newline="") as f:
        rows = list(csv.DictReader(f))
    joints = sorted({k for r in rows for k in r if k.startswith("rms_error_rad_")})
    cases = list(dict.fromkeys(r["case"] for r in rows))
    ctls = list(dict.fromkeys(r["controller"] for r in rows))
    size = (max(8, 0.55 * len(cases) * len(ctls)), 3.2 * len(joints))
    fig, axes = plt.subplots(len(joints), 1, figsize=size, squeeze=False)
    width = 0.8 / max(len(ctls), 1)
    for ax, col in zip(axes[:, 0], joints, strict=True):
        for j, ctl in enumerate(ctls):
            ys, xs, bad = [], [], []
            for i, case in enumerate(cases):
                vals = [
                    float(r[col])
                    for r in rows
                    if r["case"] == case
                    and r["controller"] == ctl
                    and r["status"] == "ok"
                    and r[col] not in ("", None)
                ]
                failed = any(
                    r["status"] != "ok"
                    for r in rows
                    if r["case"] == case and r["controller"] == ctl
                )
                xs.append(i + (j - (len(ctls) - 1) / 2) * width)
                ys.append(np.median(vals) if vals else np.nan)
                bad.append(failed)
            ax.bar(xs, ys, width=width, label=ctl)
            for x, failed in zip(xs, bad, strict=True):
                if failed:
                    ax.text(
                        x,
                        ax.get_ylim()[0] if ax.get_yscale() == "log" else 0,
                        "x",
                        ha="center",
                        va="bottom",
                        color="red",
                    )
        ax.set_yscale("log")
        ax.set_ylabel(f"RMS error joint {col.rsplit('_', 1)[1]} (rad)")
        ax.set_xticks(range(len(cases)))
        ax.set_xticklabels(cases, rotation=20, ha="right", fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    axes[0, 0].legend(fontsize=8)
    axes[0, 0].set_title(f"{results.parent.name}: median over seeds; x = a run diverged/failed")
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)
    return png
