"""Endurance: long runs in windows of 10 minutes: tracking, weights, EKF covariance, resets.

    python experiments/endurance.py --scenario default --hours 1 --csv runs/endurance/default-1h.csv
    python experiments/endurance.py --plot runs/endurance/*.csv -o docs/results/endurance.png

Each run keeps no arrays and writes no logs (the summary and these windows are streamed), so
its memory does not grow with its length. Per window and joint: the RMS position error, the
largest norm of the joint's four RHONN weights, the largest trace of each neuron's EKF
covariance, and the number of covariance resets (the trace passing identifier.trace_max, seen
as a drop of the logged trace to 2 P(0)).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

import ioc_mujoco

WINDOW_S = 600.0


class Windows:
    """A loop observer: per-window statistics of a run, in constant memory."""

    def __init__(self, s, window_s: float = WINDOW_S):
        self.n = s.n_joints
        self.period = s.control.period
        self.per = int(round(window_s / self.period))
        self.last = s.steps  # the final state closes the last window rather than opening one
        self.p0 = np.array(s.identifier.P0)
        self.rows: list[dict] = []
        self._new(0)
        self._prev_trace = None

    def _new(self, k: int) -> None:
        n = self.n
        self.k0 = k
        self.sq, self.count = np.zeros(n), 0
        self.wmax, self.tmax = np.zeros(n), np.zeros((n, 2))
        self.resets = np.zeros(n, dtype=np.int64)

    def _close(self) -> None:
        if not self.count:
            return
        row = {"t_start_s": self.k0 * self.period, "t_end_s": (self.k0 + self.count) * self.period}
        for j in range(self.n):
            row[f"rms_error_rad_{j + 1}"] = float(np.sqrt(self.sq[j] / self.count))
            row[f"max_weight_norm_{j + 1}"] = float(self.wmax[j])
            row[f"max_trace_x1_{j + 1}"] = float(self.tmax[j, 0])
            row[f"max_trace_x2_{j + 1}"] = float(self.tmax[j, 1])
            row[f"resets_{j + 1}"] = int(self.resets[j])
        self.rows.append(row)

    def __call__(self, block) -> None:
        a = block.arrays()
        steps = block.steps
        # split the block at window edges
        edges = np.flatnonzero((steps % self.per == 0) & (steps != self.last))
        cuts = [0, *[e for e in edges if e > 0], len(steps)]
        for lo, hi in zip(cuts[:-1], cuts[1:], strict=True):
            if steps[lo] % self.per == 0 and steps[lo] not in (self.k0, self.last):
                self._close()
                self._new(int(steps[lo]))
            e = (a["q"] - a["q_ref"])[lo:hi]
            self.sq += np.sum(e * e, axis=0)
            self.count += hi - lo
            w = np.linalg.norm(a["weights"][lo:hi].reshape(hi - lo, self.n, 4), axis=2)
            self.wmax = np.fmax(self.wmax, np.nanmax(w, axis=0))
            tr = a["ptrace"][lo:hi]
            self.tmax = np.fmax(self.tmax, np.nanmax(tr, axis=0))
            prev = (
                tr[:-1] if self._prev_trace is None else np.concatenate([self._prev_trace, tr[:-1]])
            )
            now = tr if self._prev_trace is not None else tr[1:]
            dropped = np.isclose(now, 2 * self.p0[None, :, None], rtol=1e-9) & (prev > now)
            self.resets += dropped.any(axis=2).sum(axis=0)
            self._prev_trace = tr[-1:]

    def finish(self) -> list[dict]:
        self._close()
        return self.rows


def run(scenario: str, hours: float, csv_path: Path) -> None:
    s = ioc_mujoco.load(scenario, [f"duration={hours * 3600.0}"])
    win = Windows(s)
    r = ioc_mujoco.simulate(s, keep="none", observers=(win,))
    rows = win.finish()
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    with open(csv_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    summ = r.summary
    print(
        f"{scenario} {hours:g} h: {len(rows)} windows, RMS over the run "
        f"{[round(v * 1e3, 4) for v in summ['rms_error_rad']]} mrad, EKF resets "
        f"{summ['ekf_trace_resets']}, wall {summ['wall_time_s']:.0f} s; wrote {csv_path}"
    )


def plot(paths: list[Path], png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    for path in paths:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        t = np.array([float(r["t_end_s"]) for r in rows]) / 3600.0
        for j in (1, 2):
            label = f"{path.stem}, joint {j}"

            def col(k, j=j, rows=rows):
                return np.array([float(r[f"{k}_{j}"]) for r in rows])

            axes[0].plot(t, col("rms_error_rad") * 1e3, marker=".", label=label)
            axes[1].plot(t, col("max_weight_norm"), marker=".", label=label)
            axes[2].plot(
                t, np.maximum(col("max_trace_x1"), col("max_trace_x2")), marker=".", label=label
            )
            axes[3].plot(t, col("resets"), marker=".", label=label)
    axes[0].set_ylabel("RMS error (mrad)")
    axes[1].set_ylabel("max |w| of the joint")
    axes[2].set_ylabel("max trace P (EKF)")
    axes[3].set_ylabel("P resets")
    for ax in axes[:2]:
        ax.set_yscale("log")
    axes[2].axhline(1e8, ls="--", color="grey", lw=0.8)
    axes[2].set_ylim(0, 1.15e8)
    note = "identifier.trace_max: P is reset to P(0) I when its trace passes it"
    axes[2].text(
        0.01, 1.02e8, note, fontsize=7, color="grey", transform=axes[2].get_yaxis_transform()
    )
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
    axes[-1].set_xlabel("simulated time (h), per 10-minute window")
    axes[0].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    print(f"wrote {png}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="default")
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--csv", type=Path)
    ap.add_argument("--plot", type=Path, nargs="+")
    ap.add_argument("-o", "--output", type=Path, default=Path("docs/results/endurance.png"))
    args = ap.parse_args()
    if args.plot:
        plot(args.plot, args.output)
    else:
        run(args.scenario, args.hours, args.csv or Path(f"runs/endurance/{args.scenario}.csv"))


if __name__ == "__main__":
    main()
