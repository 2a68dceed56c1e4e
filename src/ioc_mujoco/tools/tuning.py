"""Fair gain searches: every controller kind, the same budget and objective, two ways each.

``ioc-mujoco tune [--trials N] [--kinds ...] [--write]`` (Optuna, the ``studies`` extra).

Protocol:
- Objective, the same for every kind: the mean over a set of plants of log10 of the larger
  joint's RMS position error over [5 s, 20 s] (a diverged or failed run counts as 10 rad).
  Nominal tuning uses the set {nominal plant}; robust tuning the ``TRAINING`` set of perturbed
  plants. Neither includes a case of the test set (``studies/test_set.toml``).
- Budget: the same number of trials for every kind and tuning, from the same seed, each
  starting with the kind's shipped configuration (``START``) as its first trial.
- Sampler: Optuna's CMA-ES (IPOP restarts) from the kind's shipped configuration, seeded, the
  same for every kind (``--sampler tpe`` for TPE; on the neural controller's 21 dimensions CMA-ES
  reached 0.073 mrad in 752 trials where TPE stood at 0.18 after 1200). Trials are asked in
  batches of ``batch``, their runs spread over every core on threads (the compiled loop releases
  the GIL), then told in order, so a rerun with the same seed writes the same files.
- Search spaces (``space``) are per joint and wide; none reads the plant. For the neural
  controller: w'2 over six decades (1e-4 to 1e2), both laws, P's scale (through
  x = w'2^2 P22) and shape, K's position weight, the EKF's P(0), Q, R and eta, and beta.

The winners are written as shipped scenarios ``tuned_<kind>[_robust]`` (the neural controller's
nominal winner is ``tuned``), each ``base = "default"`` with its control and identifier tables.
"""

from __future__ import annotations

import functools
import json
import math
import sys
import time
import warnings
from pathlib import Path

from .. import api
from ..errors import UserError
from ..resources import scenarios_dir

BASE = "default"
FAILED_RMS = 10.0  # rad: what a diverged or failed run scores

# Perturbed plants for robust tuning: none of them is a case of the test set.
TRAINING = {
    "nominal": [],
    "payload 1 kg": ["plant.payload_mass=1.0"],
    "masses, inertias +15 %": ["plant.mass_scale=1.15", "plant.inertia_scale=1.15"],
    "masses, inertias -15 %": ["plant.mass_scale=0.85", "plant.inertia_scale=0.85"],
    "Coulomb friction 50 %": ["plant.coulomb_friction=[3.585, 0.867]"],
    "damping x 1.5": ["plant.damping_scale=1.5"],
    "sensor noise (small)": ["sensor.noise_std=[5e-5, 5e-3]", "seed=100"],
    "torque disturbance 10/1 N m": ["disturbance.kind=step", "disturbance.torque=[10.0, 1.0]",
                                    "disturbance.t0=8.0", "disturbance.duration=3.0"],
}  # fmt: skip

KINDS = ("inverse_optimal", "pd", "pid", "computed_torque", "slotine_li")
SHORT = {"inverse_optimal": "neural", "pd": "pd", "pid": "pid", "computed_torque": "ct",
         "slotine_li": "sl"}  # fmt: skip


def _log(trial, name: str, lo: float, hi: float) -> float:
    return trial.suggest_float(name, lo, hi, log=True)


def _pair(f) -> str:
    return json.dumps([f(0), f(1)])


def space(kind: str, trial) -> list[str]:
    """The overrides of one trial of ``kind``; per joint, wide ranges, nothing from the plant."""
    if kind == "inverse_optimal":
        # the law as a number (< 0.5: eq. 9), so that a continuous sampler can search it too
        law = "eq9" if trial.suggest_float("law", 0.0, 1.0) < 0.5 else "hamiltonian_min"
        p = {}
        for i in (0, 1):
            j = i + 1
            p[i] = {
                "w2": _log(trial, f"w2_{j}", 1e-4, 1e2),
                "x": _log(trial, f"x_{j}", 1e-2, 1e3),  # P22 = x / w'2^2 (K22 = 1)
                "rho": trial.suggest_float(f"rho_{j}", -0.95, 0.95),  # P12 / P22
                "k": _log(trial, f"k_{j}", 1.0, 1e4),  # K11
                "P0": _log(trial, f"P0_{j}", 1e-2, 1e6),
                "Q": _log(trial, f"Q_{j}", 1e-3, 1e5),
                "R": _log(trial, f"R_{j}", 1e-2, 1e6),
                "eta1": trial.suggest_float(f"eta1_{j}", 0.05, 1.0),
                "eta2": trial.suggest_float(f"eta2_{j}", 0.05, 1.0),
                "beta": _log(trial, f"beta_{j}", 0.1, 10.0),
            }
        P = []
        for i in (0, 1):
            p22 = p[i]["x"] / p[i]["w2"] ** 2
            P.append([[p22, p[i]["rho"] * p22], [p[i]["rho"] * p22, p22]])
        K = [[[p[i]["k"], 0.0], [0.0, 1.0]] for i in (0, 1)]
        return [
            f"control.law={law}",
            f"identifier.w_fixed={json.dumps([[0.001, p[i]['w2']] for i in (0, 1)])}",
            f"control.P={json.dumps(P)}",
            f"control.K={json.dumps(K)}",
            f"identifier.eta={json.dumps([[p[i]['eta1'], p[i]['eta2']] for i in (0, 1)])}",
            *(f"identifier.{k}={_pair(lambda i, k=k: p[i][k])}" for k in ("P0", "Q", "R")),
            f"identifier.beta={_pair(lambda i: p[i]['beta'])}",
        ]
    if kind in ("pd", "pid"):
        out = [f"control.kind={kind}",
               f"control.kp={_pair(lambda i: _log(trial, f'kp_{i + 1}', 1.0, 1e5))}",
               f"control.kd={_pair(lambda i: _log(trial, f'kd_{i + 1}', 1e-2, 1e3))}"]  # fmt: skip
        if kind == "pid":
            out.append(f"control.ki={_pair(lambda i: _log(trial, f'ki_{i + 1}', 1e-1, 1e6))}")
        return out
    if kind == "computed_torque":
        bw = _pair(lambda i: _log(trial, f"bw_{i + 1}", 1.0, 300.0))
        return ["control.kind=computed_torque", f"control.ct_bandwidth={bw}"]
    if kind == "slotine_li":
        gains = [_log(trial, f"g_{j + 1}", 1e-4, 1e5) for j in range(7)]
        return ["control.kind=slotine_li",
                f"control.sl_lambda={_pair(lambda i: _log(trial, f'lam_{i + 1}', 0.5, 200.0))}",
                f"control.sl_kd={_pair(lambda i: _log(trial, f'kds_{i + 1}', 1e-1, 1e4))}",
                f"control.sl_gain={json.dumps(gains)}"]  # fmt: skip
    if ":" in kind:  # a user's class: its own search_space over control.params
        space_of, _ = user_space(kind)
        params = {}
        for name, (lo, hi, scale) in space_of.items():
            params[name] = (_log(trial, name, lo, hi) if scale == "log"
                            else trial.suggest_float(name, lo, hi))  # fmt: skip
        table = ", ".join(f"{k} = {v!r}" for k, v in params.items())
        return [f'control.kind="{kind}"', f"control.params={{{table}}}"]
    raise UserError(f"tune: no search space for controller kind {kind!r}")


@functools.lru_cache(maxsize=16)  # asked once per trial: import and check the class once
def user_space(kind: str) -> tuple[dict, dict]:
    """A user's controller class's ``search_space`` ({param: (low, high, "log" | "linear")})
    and its first trial: the constructor's defaults, clipped into the space."""
    import inspect

    from ..scenario_files import load_class

    cls = load_class(kind)
    found = getattr(cls, "search_space", None)
    if not isinstance(found, dict) or not found:
        raise UserError(f"tune: {kind} has no search_space = {{param: (low, high, 'log' | "
                        "'linear')}} class attribute")  # fmt: skip
    defaults = {k: p.default for k, p in inspect.signature(cls).parameters.items()
                if p.default is not inspect.Parameter.empty}  # fmt: skip
    start = {}
    for name, bounds in found.items():
        ok = (isinstance(bounds, tuple | list) and len(bounds) == 3
              and bounds[2] in ("log", "linear") and bounds[0] < bounds[1]
              and (bounds[2] == "linear" or bounds[0] > 0))  # fmt: skip
        if not ok:
            raise UserError(f"tune: {kind}.search_space[{name!r}] must be (low, high, 'log' "
                            "or 'linear')")  # fmt: skip
        lo, hi = float(bounds[0]), float(bounds[1])
        start[name] = min(max(float(defaults.get(name, (lo + hi) / 2)), lo), hi)
    return dict(found), start


# Each kind's first trial: its shipped configuration (the neural one is `default`).
START = {
    "inverse_optimal": {
        "law": 0.25, "w2_1": 8.0, "w2_2": 9.0, "x_1": 1.0, "x_2": 1.62, "rho_1": 0.5,
        "rho_2": 0.5, "k_1": 2500.0, "k_2": 95.0, "P0_1": 1e4, "P0_2": 1e4, "Q_1": 5e3,
        "Q_2": 5e3, "R_1": 1e4, "R_2": 1e4, "eta1_1": 0.8, "eta1_2": 0.8, "eta2_1": 0.85,
        "eta2_2": 0.85, "beta_1": 1.0, "beta_2": 1.0,
    },
    "pd": {"kp_1": 2000.0, "kp_2": 200.0, "kd_1": 100.0, "kd_2": 10.0},
    "pid": {"kp_1": 2000.0, "kp_2": 200.0, "kd_1": 100.0, "kd_2": 10.0, "ki_1": 1.0, "ki_2": 1.0},
    "computed_torque": {"bw_1": 30.0, "bw_2": 30.0},
    "slotine_li": {"lam_1": 20.0, "lam_2": 20.0, "kds_1": 50.0, "kds_2": 50.0,
                   **{f"g_{j + 1}": 1e-4 for j in range(7)}},
}  # fmt: skip


def evaluate(overrides: list[list[str]], threads: int | None = None) -> list[dict]:
    """Summaries of one run per override list (on ``BASE``), in order, spread over threads; a
    batched user's controller runs each trial's plants in lockstep (``simulate_many``)."""
    from ..batch import simulate_many

    items, out = [], []
    for ov in overrides:
        try:
            items.append(api.resolve(BASE, overrides=ov))
        except Exception as exc:  # a trial's invalid combination is a bad score, not a crash
            items.append(exc)
    runs = iter(simulate_many([s for s in items if not isinstance(s, Exception)], threads))
    for s in items:
        r = s if isinstance(s, Exception) else next(runs)
        failed = isinstance(r, Exception)
        out.append({"error": (str(r).splitlines() or [type(r).__name__])[0]} if failed
                   else r.summary)  # fmt: skip
    return out


def score(summary: dict) -> float:
    """log10 of the larger joint's RMS error (rad); FAILED_RMS for a diverged or failed run."""
    if "error" in summary or summary["diverged"] or summary["interrupted"]:
        return math.log10(FAILED_RMS)
    worst = max(summary["rms_error_rad"])
    return math.log10(worst) if math.isfinite(worst) and worst > 0 else math.log10(FAILED_RMS)


def _sampler(name: str, seed: int, trials: int, start: dict):
    import optuna

    if name == "tpe":
        startup = min(20, max(trials // 5, 1))
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True,
                                          n_startup_trials=startup)  # fmt: skip
    if name == "cmaes":  # needs the cmaes package; starts from the kind's shipped configuration
        with warnings.catch_warnings():  # x0 is deprecated in Optuna 4.9 but works until v6
            warnings.simplefilter("ignore", FutureWarning)
            return optuna.samplers.CmaEsSampler(x0=start, seed=seed)
    raise UserError(f"tune: --sampler must be tpe or cmaes, not {name!r}")


def tune(kind: str, robust: bool, trials: int, seed: int = 0, batch: int = 16,
         threads: int | None = None, progress: bool = True, sampler: str = "cmaes"):  # fmt: skip
    """Run one search; returns the Optuna study (values: the objective, lower is better)."""
    try:
        import optuna
    except ImportError:
        raise UserError("tune: needs optuna (pip install 'ioc-mujoco[studies]')") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    plants = list(TRAINING.values()) if robust else [TRAINING["nominal"]]
    first = user_space(kind)[1] if ":" in kind else START[kind]
    study = optuna.create_study(direction="minimize",
                                sampler=_sampler(sampler, seed, trials, first))  # fmt: skip
    study.enqueue_trial(first)
    start = time.perf_counter()
    done = 0
    while done < trials:
        asked = [study.ask() for _ in range(min(batch, trials - done))]
        sets = [space(kind, t) for t in asked]
        runs = evaluate([ov + plant for ov in sets for plant in plants], threads)
        for k, trial in enumerate(asked):
            mine = runs[k * len(plants) : (k + 1) * len(plants)]
            trial.set_user_attr("overrides", sets[k])
            study.tell(trial, sum(score(r) for r in mine) / len(mine))
        done += len(asked)
        if progress:
            print(f"  {SHORT.get(kind, kind)}{' robust' if robust else ''}: {done}/{trials} "
                  "trials, best "
                  f"{10 ** study.best_value * 1e3:.4g} mrad (geometric mean), "
                  f"{time.perf_counter() - start:.0f} s", file=sys.stderr)  # fmt: skip
    return study


def scenario_name(kind: str, robust: bool) -> str:
    if ":" in kind:
        return f"tuned_{kind.rpartition(':')[2].lower()}" + ("_robust" if robust else "")
    name = "tuned" if kind == "inverse_optimal" else f"tuned_{SHORT[kind]}"
    return name + ("_robust" if robust else "")


def write_scenario(kind: str, robust: bool, study, trials: int, seed: int, sampler: str) -> Path:
    """The winner as ``scenarios/<name>.toml``: base default plus its control/identifier tables."""
    name = scenario_name(kind, robust)
    overrides = study.best_trial.user_attrs["overrides"]
    s = api.resolve(BASE, overrides=overrides)
    data = s.to_dict()
    how = (f"robustly, on the {len(TRAINING)} training plants of tuning.TRAINING" if robust
           else "on the nominal plant")  # fmt: skip
    description = f"{kind} tuned {how} ({trials} {sampler} trials, seed {seed})."
    lines = [f'base = "{BASE}"', f'name = "{name}"', f"description = {json.dumps(description)}"]
    for table in ("identifier", "control"):
        lines += ["", f"[{table}]"] + [f"{k} = {_toml(v)}" for k, v in data[table].items()]
    head = (f"# Written by `ioc-mujoco tune --write` (tuning.py; {trials} {sampler} trials, "
            f"seed {seed}): {kind}, tuned {how}.\n"
            f"# Objective: mean log10 of the larger joint's RMS error over [5, 20] s = "
            f"{study.best_value:.4f} ({10 ** study.best_value * 1e3:.4g} mrad).\n")  # fmt: skip
    # A user's controller's winner goes to the working directory, not into the package.
    path = (Path.cwd() if ":" in kind else scenarios_dir()) / f"{name}.toml"
    path.write_text(head + "\n".join(lines) + "\n")
    return path


def _toml(v) -> str:
    """A TOML literal on one line (numbers, strings, nested arrays)."""
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + "}"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return repr(v)


def main_tune(trials: int, robust_trials: int, seed: int, kinds: list[str], tunings: list[str],
              batch: int, sampler: str, write: bool) -> int:  # fmt: skip
    for kind in kinds:
        if kind not in KINDS and ":" not in kind:
            raise UserError(f"tune: --kinds: {kind!r} is not one of {', '.join(KINDS)} nor "
                            "'package.module:Class'")  # fmt: skip
        if ":" in kind:
            user_space(kind)  # a bad class or space is refused before any trial
    for kind in kinds:
        for tuning in tunings:
            robust = tuning == "robust"
            n = robust_trials if robust else trials
            study = tune(kind, robust, n, seed, batch, sampler=sampler)
            best = 10**study.best_value * 1e3
            print(f"{scenario_name(kind, robust)}: objective {study.best_value:.4f} "
                  f"({best:.4g} mrad)")  # fmt: skip
            if write:
                print(f"  wrote {write_scenario(kind, robust, study, n, seed, sampler)}")
    return 0
