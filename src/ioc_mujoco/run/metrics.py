"""Summary figures of a run, the content of summary.json, accumulated block by block.

``RunningSummary`` is a loop observer: it folds each block into sums, maxima and counts, so a
run of any length is summarized in constant memory (the tests check it against the same
figures computed from a kept run's arrays).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

SETTLE_TOL = 1e-3  # rad: the settling time is to 1 mrad


def evaluation_window(s) -> tuple[float, float, bool]:
    """The scenario's evaluation window clipped to the run: (start, end, clipped).

    A run that ends before the window starts is evaluated over its whole length instead.
    """
    start, end = s.evaluation.window
    duration = s.steps * s.control.period
    if start >= duration:
        return 0.0, duration, True
    return start, min(end, duration), end > duration and not math.isinf(end)


class RunningSummary:
    """Folds blocks of a run (``run.arms.Block``) into the figures of ``finish``."""

    def __init__(self, s):
        self.s = s
        self.n = n = s.n_joints
        self.period = s.control.period
        self.start, self.end, self.clipped = evaluation_window(s)
        z = lambda: np.zeros(n)  # noqa: E731
        self.err_sq, self.ident_sq, self.count = z(), z(), 0
        self.err_max = np.full(n, -np.inf)
        self.u_max = np.full(n, -np.inf)
        # the commanded torque at its limit, per joint, over the window (a loop the limits hold)
        self.limit = np.array(s.plant.torque_limit, dtype=float)
        self.at_limit = np.zeros(n, dtype=np.int64)
        self.violated_steps = 0
        self.violated = np.zeros(n, dtype=np.int64)
        self.last_outside = np.full(n, -1, dtype=np.int64)  # last step with |e| > tol
        self.rows = 0

    def __call__(self, block) -> None:
        n, rows, lay = self.n, block.rows, block.layout
        count = block.hi - block.lo
        err = rows[:, :n] - block.inputs.q_ref[:count]
        # the neural controller's columns (an identifier, and Theorem 1's l), where it ran
        c0 = lay.start("neural") if lay.has("neural") else None
        # the window as a slice of the block (it is one interval of steps)
        first = max(0, int(np.ceil(self.start / self.period - 1e-9)) - block.lo)
        last = min(count, int(np.floor(self.end / self.period + 1e-9)) - block.lo + 1)
        if last > first:
            e = err[first:last]
            self.err_sq += np.einsum("ij,ij->j", e, e)
            self.err_max = np.maximum(self.err_max, np.abs(e).max(axis=0))
            if c0 is not None:  # each joint's position-neuron error
                ie = rows[first:last, c0 + 2 : c0 + 10 * n : 10]
                self.ident_sq += np.einsum("ij,ij->j", ie, ie)
            else:  # no identifier: no identification error
                self.ident_sq[:] = np.nan
            self.count += last - first
        cu = lay.start("u")
        u = rows[:, cu : cu + n]
        if last > first:  # NaN (no command yet) is never at the limit
            self.at_limit += (np.abs(u[first:last]) >= self.limit).sum(axis=0)
        controlled = ~np.isnan(u[:, 0])
        if controlled.all():
            self.u_max = np.maximum(self.u_max, np.abs(u).max(axis=0))
        elif controlled.any():
            self.u_max = np.maximum(self.u_max, np.abs(u[controlled]).max(axis=0))
        if c0 is not None and controlled.any():  # l of each joint
            ell = rows[:, c0 + 10 * n + 3 : c0 + 14 * n : 4]
            bad = (ell if controlled.all() else ell[controlled]) < 0
            self.violated_steps += int(bad.any(axis=1).sum())
            self.violated += bad.sum(axis=0)
        outside = ~(np.abs(err) <= SETTLE_TOL)
        if outside.any():
            last_out = count - 1 - np.argmax(outside[::-1], axis=0)  # per joint, -> count - 1 - 0
            hit = outside.any(axis=0)
            self.last_outside[hit] = block.lo + last_out[hit]
        self.rows = block.hi

    def finish(self, record, joint_names, ekf_resets, diagnosis: list[dict]) -> dict[str, Any]:
        """The summary: tracking over the evaluation window; torque, passivity counts and
        settling over the whole run; ``diagnosis`` from ``api.diagnose``."""
        s = self.s
        steps = max(self.rows - 1, 0)
        sim_time = steps * self.period
        nan = [math.nan] * self.n

        def per_joint(x: np.ndarray) -> list[float]:
            return x.tolist() if self.count else nan

        last_row = self.rows - 1
        settle = [
            None if k == last_row else float((k + 1) * self.period)
            for k in self.last_outside.tolist()
        ]
        u_max = self.u_max.tolist() if np.isfinite(self.u_max).all() else nan
        diag = diagnosis
        out = {
            "scenario": s.name,
            "plant": s.plant.kind,
            "controller": s.control.kind,
            "joint_names": list(joint_names),
            "seed": s.seed,
            "steps": steps,
            "duration_s": sim_time,
            "rms_error_rad": per_joint(np.sqrt(self.err_sq / max(self.count, 1))),
            "rms_error_window_s": [self.start, min(self.end, sim_time)],
            "evaluation_window_clipped": self.clipped,
            "max_abs_error_rad": per_joint(self.err_max),
            "max_abs_torque_nm": u_max,
            # the share of the window's periods whose command is at its torque limit
            "torque_at_limit_share": per_joint(self.at_limit / max(self.count, 1)),
            "settling_time_s": settle,  # to 1 mrad, from the start
            "rms_identification_error": per_joint(np.sqrt(self.ident_sq / max(self.count, 1))),
            "passivity_violations": self.violated_steps,
            "passivity_violations_per_joint": self.violated.tolist(),
            "ekf_trace_resets": int(np.sum(ekf_resets)),
            "stability_x": [d["x"] for d in diag],  # w'2^2 Pbar22 per joint
            "input_gain_ratio_min": [d["ratio"][0] for d in diag],  # b / w'2 along the reference
            "input_gain_ratio_max": [d["ratio"][1] for d in diag],
            "stability_radius": [d["radius"] for d in diag],  # < 1: the error model is stable
            "stability_peak_speed": [d["peak_speed"] for d in diag],  # of the start, rad/s
            "stability_condition_holds": [d["holds"] for d in diag],
            "diverged": record.diverged_at is not None,
            "diverged_at_step": record.diverged_at,
            "interrupted": record.interrupted,
            "wall_time_s": record.wall_time_s,
            "real_time_factor": sim_time / record.wall_time_s
            if record.wall_time_s > 0
            else math.nan,
        }
        if s.chain is not None and not s.chain.is_ideal():  # the sensors and actuators it ran
            out["chain"] = s.to_dict()["chain"]
        return out


def json_safe(obj: Any) -> Any:
    """NaN and infinities become null: JSON has no such numbers."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    return obj
