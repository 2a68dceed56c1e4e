"""Gain search on the nominal plant with Optuna; writes the shipped `tuned` scenarios.

    python scripts/tune.py [--trials 80] [--seed 0] [--write]

Objective (both controllers): the larger of the two joints' RMS position errors over the
evaluation window [5 s, 20 s] of the default scenario (nominal plant, paper references and
initial state), with the same torque limits. A trial that diverges is pruned; so is one whose
running error, reported after every simulated second, is worse than the median of earlier trials
at that point (Optuna's MedianPruner). Sampler: TPE, seeded, so the search is repeatable.

- inverse optimal: x_i = w'2_i^2 * Pbar22_i (the stability margin, searched in (0.2, 1.95)), the
  position gain K_i[0][0], and the EKF's P(0), Q and R;
- PD: kp_i and kd_i.

Each trial is one run of the sweep's machinery (``sweep.RunSpec`` through ``sweep.run_one``, as
in ``ioc-mujoco sweep``); trials run one after another so that the seeded search repeats exactly.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import optuna

import ioc_mujoco
from ioc_mujoco import api
from ioc_mujoco.sweep import RunSpec, run_one

SCENARIOS = Path(ioc_mujoco.__file__).parent / "scenarios"


class _Pruned(BaseException):  # a BaseException: sweep.run_one records Exceptions as errors
    pass


def _objective_run(overrides: list[str], trial: optuna.Trial) -> float:
    s = api.resolve("default", overrides=overrides)
    n = s.n_joints
    t = np.arange(s.steps + 1) * s.control.period
    ref, _ = ioc_mujoco.reference.sample(list(s.reference), t)
    win = t >= s.evaluation.window[0]

    def report(rows, lo, hi):  # the running objective after every simulated second
        part = win[:hi]
        if part.any():
            err = rows[:hi][part, :n] - ref[:hi][part]
            trial.report(float(np.sqrt(np.mean(err * err, axis=0)).max()), hi)
            if trial.should_prune():
                raise _Pruned

    run = RunSpec(index=trial.number, run_id=f"trial-{trial.number}", controller="tune",
                  case="nominal", seed=s.seed, scenario="default", overrides=tuple(overrides),
                  duration=None)  # fmt: skip
    try:
        row = run_one(run, observers=(report,))
    except _Pruned:
        raise optuna.TrialPruned() from None
    if row["status"] != "ok":  # diverged (or failed): pruned, never a best trial
        raise optuna.TrialPruned()
    return max(row[f"rms_error_rad_{i + 1}"] for i in range(n))


def _matrix(x: float, w2: float) -> list:
    p = x / w2**2  # Pbar22 = P22 with K22 = 1
    return [[p, p / 2], [p / 2, p]]


def io_overrides(p: dict) -> list[str]:
    P = [_matrix(p["x1"], 8.0), _matrix(p["x2"], 9.0)]
    K = [[[p["k1"], 0.0], [0.0, 1.0]], [[p["k2"], 0.0], [0.0, 1.0]]]
    return [f"control.P={json.dumps(P)}", f"control.K={json.dumps(K)}",
            f"identifier.P0={p['P0']:.6g}", f"identifier.Q={p['Q']:.6g}",
            f"identifier.R={p['R']:.6g}"]  # fmt: skip


def pd_overrides(p: dict) -> list[str]:
    return ["control.kind=pd", f"control.kp=[{p['kp1']:.6g}, {p['kp2']:.6g}]",
            f"control.kd=[{p['kd1']:.6g}, {p['kd2']:.6g}]"]  # fmt: skip


IO_SPACE = {  # name: (low, high, log scale)
    "x1": (0.2, 1.95, False), "k1": (100.0, 8000.0, True),
    "x2": (0.2, 1.95, False), "k2": (10.0, 3000.0, True),
    "P0": (1.0, 1e5, True), "Q": (1.0, 1e5, True), "R": (1.0, 1e5, True),
}  # fmt: skip
IO_START = {"x1": 1.0, "k1": 2500.0, "x2": 1.62, "k2": 95.0, "P0": 1e4, "Q": 5e3, "R": 1e4}
PD_SPACE = {"kp1": (10.0, 1e5, True), "kd1": (1.0, 1e3, True),
            "kp2": (1.0, 1e4, True), "kd2": (0.1, 1e2, True)}  # fmt: skip
PD_START = {"kp1": 2000.0, "kd1": 100.0, "kp2": 200.0, "kd2": 10.0}


def tune(space: dict, to_overrides, start: dict, trials: int, seed: int) -> optuna.Study:
    """Minimize the objective over ``space``, starting from the hand-tuned ``start``."""

    def objective(trial):
        p = {k: trial.suggest_float(k, lo, hi, log=log) for k, (lo, hi, log) in space.items()}
        return _objective_run(to_overrides(p), trial)

    study = optuna.create_study(direction="minimize", sampler=optuna.samplers.TPESampler(seed=seed),
                                pruner=optuna.pruners.MedianPruner(n_startup_trials=8))  # fmt: skip
    study.enqueue_trial(start)
    study.optimize(objective, n_trials=trials)
    return study


def _write(name: str, description: str, overrides: list[str], study: optuna.Study, trials: int):
    s = api.resolve("default", overrides=overrides)
    lines = [
        f"# Written by scripts/tune.py ({trials} Optuna TPE trials, seed 0, MedianPruner):",
        f"# best objective max_i RMS error [5, 20] s = {study.best_value:.4g} rad, nominal plant.",
        "# Re-create: python scripts/tune.py --write",
        'base = "default"',
        f'name = "{name}"',
        f'description = "{description}"',
        "",
        "[identifier]",
        f"P0 = {s.identifier.P0!r}",
        f"Q = {s.identifier.Q!r}",
        f"R = {s.identifier.R!r}",
        "",
        "[control]",
        f'kind = "{s.control.kind}"',
        f"P = {json.dumps([list(map(list, m)) for m in s.control.P])}",
        f"K = {json.dumps([list(map(list, m)) for m in s.control.K])}",
        f"kp = {json.dumps(list(s.control.kp))}",
        f"kd = {json.dumps(list(s.control.kd))}",
    ]
    (SCENARIOS / f"{name}.toml").write_text("\n".join(lines) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=80)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--write", action="store_true", help="write scenarios/tuned*.toml")
    args = ap.parse_args()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    io = tune(IO_SPACE, io_overrides, IO_START, args.trials, args.seed)
    pd = tune(PD_SPACE, pd_overrides, PD_START, args.trials, args.seed)
    for label, st in (("inverse optimal", io), ("PD", pd)):
        pruned = sum(t.state == optuna.trial.TrialState.PRUNED for t in st.trials)
        print(f"{label}: best {st.best_value:.4g} rad  {st.best_params}  ({pruned} pruned)")
    if args.write:
        _write("tuned", "Inverse optimal gains and EKF tuned by Optuna on the nominal plant.",
               io_overrides(io.best_params), io, args.trials)  # fmt: skip
        _write("tuned_pd", "PD gains tuned by Optuna on the nominal plant (same torque limits).",
               pd_overrides(pd.best_params), pd, args.trials)  # fmt: skip
        print(f"wrote {SCENARIOS / 'tuned.toml'} and {SCENARIOS / 'tuned_pd.toml'}")
    assert math.isfinite(io.best_value)


if __name__ == "__main__":
    main()
