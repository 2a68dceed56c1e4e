"""The stability verdict against random grids of the neural controller.

The grids are studies/stability_grid.toml; the commands of docs/results/stability.md:

    python experiments/stability_grid.py --arm two_link --runs 300 --seed 3 --twins
    python experiments/stability_grid.py --arm vertical --runs 200 --seed 3 --twins
    python experiments/stability_grid.py --arm seven_joint_design --runs 150 --seed 3 --twins
    python experiments/stability_grid.py --arm lite6 --runs 100 --seed 3 --twins --menagerie DIR
    python experiments/stability_grid.py --arm wx250s --runs 100 --seed 3 --twins --menagerie DIR
    python experiments/stability_grid.py --arm two_link --runs 300 --seed 3 --twins --chain lab
    python experiments/stability_grid.py --arm vertical --runs 200 --seed 3 --twins --chain lab
    python experiments/stability_grid.py --arm two_link --runs 300 --seed 1 --twins
    python experiments/stability_grid.py --arm vertical --runs 200 --seed 1 --twins
    python experiments/stability_grid.py --arm vertical --runs 200 --seed 1 --twins --chain lab

and seed 4, held out for the model's last two changes (the same seven grids as seed 3):

    python experiments/stability_grid.py --arm two_link --runs 300 --seed 4 --twins
    python experiments/stability_grid.py --arm vertical --runs 200 --seed 4 --twins
    python experiments/stability_grid.py --arm seven_joint_design --runs 150 --seed 4 --twins
    python experiments/stability_grid.py --arm lite6 --runs 100 --seed 4 --twins --menagerie DIR
    python experiments/stability_grid.py --arm wx250s --runs 100 --seed 4 --twins --menagerie DIR
    python experiments/stability_grid.py --arm two_link --runs 300 --seed 4 --twins --chain lab
    python experiments/stability_grid.py --arm vertical --runs 200 --seed 4 --twins --chain lab

``--twins`` runs each configuration again on a perturbed plant (the study's [perturb] table):
the verdict is taken on the plant each run simulates. Beside the confusion table the script
prints how the predicted RMS error of the stable runs that track compares with the measured one.

Each run draws every joint at once (the study's [draw] table): w'2 log-uniform or b times a
log-uniform factor, both laws, x = w'2^2 Pbar22, P's shape, K, P(0), Q, R, eta and beta. Every
configuration runs 20 s in closed loop (the compiled kernel, threads over the cores) and is
classed diverged / limited (no divergence, and some joint's command at its torque limit in
more than 1 % of the periods of [5, 20] s: a loop the limits hold, whatever its error) /
tracked (neither, and the worst-joint RMS over [5, 20] s below 10 mrad) / neither; the verdict
(``ioc-mujoco check``) is computed on its own, from the scenario alone.
The runs' outcomes are kept in runs/stability_grid/ (delete them to run again); the script
prints the confusion table verdict x outcome in Markdown.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "studies" / "stability_grid.toml"
OUTCOMES = ("diverged", "limited", "tracked", "neither")
VERDICTS = ("stable", "unstable", "unknown")


def load_study(path: Path = STUDY) -> dict:
    with open(path, "rb") as f:
        return tomllib.load(f)


MENAGERIE: Path | None = None  # --menagerie: the prepared copies' folder


def base_scenario(study: dict, arm: str):
    from ioc_mujoco import api

    a = study["arms"][arm]
    model = str(ROOT / a["model"]) if a.get("model") else None
    if a.get("menagerie"):
        if MENAGERIE is None:
            raise SystemExit(f"stability_grid: --arm {arm} needs --menagerie DIR")
        model = str(MENAGERIE / a["menagerie"])
    return api.resolve(
        a["scenario"], duration=study["duration"], model=model, bandwidth=a.get("bandwidth")
    )


def start_gains(s) -> np.ndarray:
    """b = T [D^-1]_ii at the start pose, per joint (what w'2 is drawn around)."""
    from ioc_mujoco.arms.dynamics import input_gains
    from ioc_mujoco.plants import make_plant

    plant = make_plant(s)
    q0 = np.array(s.plant.initial_q)[None, :]
    return input_gains(plant.model, q0, s.control.period, plant.layout)[0]


def _log_uniform(rng, lo_hi) -> float:
    return float(10.0 ** rng.uniform(*lo_hi))


def draw(rng: np.random.Generator, d: dict, b: np.ndarray) -> dict:
    """One configuration: the scenario fields it sets (every joint drawn at once)."""
    n = len(b)
    w_fixed, P, K, eta = [], [], [], []
    for i in range(n):
        if rng.uniform() < d["w2_free_share"]:
            w2 = _log_uniform(rng, d["w2_log10"])
        else:
            w2 = float(b[i]) * _log_uniform(rng, d["w2_ratio_log10"])
        x = _log_uniform(rng, d["x_log10"])
        rho = float(rng.uniform(*d["rho"]))
        k1, k2 = _log_uniform(rng, d["k1_log10"]), _log_uniform(rng, d["k2_log10"])
        p = x / (w2 * w2 * k2 * k2)  # Pbar22 = p k2^2
        w_fixed.append([0.001, w2])
        P.append([[p, rho * p], [rho * p, p]])
        K.append([[k1, 0.0], [0.0, k2]])
        eta.append([float(rng.uniform(*d["eta"])), float(rng.uniform(*d["eta"]))])
    law = d["laws"][int(rng.integers(len(d["laws"])))]
    p0 = [_log_uniform(rng, d["P0_log10"]) for _ in range(n)]
    q = [
        0.0 if rng.uniform() < d["Q_zero_share"] else _log_uniform(rng, d["Q_log10"])
        for _ in range(n)
    ]
    r = [_log_uniform(rng, d["R_log10"]) for _ in range(n)]
    beta = [_log_uniform(rng, d["beta_log10"]) for _ in range(n)]
    return {
        "identifier.w_fixed": w_fixed,
        "control.P": P,
        "control.K": K,
        "control.law": law,
        "identifier.eta": eta,
        "identifier.P0": p0,
        "identifier.Q": q,
        "identifier.R": r,
        "identifier.beta": beta,
    }


def draw_around(rng: np.random.Generator, d: dict, s) -> dict:
    """One configuration around the scenario ``s``'s design: each value times 10^U(range)."""
    idf, ctl = s.identifier, s.control
    n = s.n_joints
    w_fixed, P, K, eta = [], [], [], []
    for i in range(n):
        w2 = idf.w_fixed[i][1] * _log_uniform(rng, d["w2_log10"])
        k = np.array(ctl.K[i])
        k[0, 0] *= _log_uniform(rng, d["k1_log10"])
        p = np.array(ctl.P[i])
        x0 = idf.w_fixed[i][1] ** 2 * (k.T @ p @ k)[1, 1]
        p *= x0 * _log_uniform(rng, d["x_log10"]) / (w2 * w2 * (k.T @ p @ k)[1, 1])
        w_fixed.append([idf.w_fixed[i][0], w2])
        P.append(p.tolist())
        K.append(k.tolist())
        eta.append([float(rng.uniform(*d["eta"])), float(rng.uniform(*d["eta"]))])
    law = d["laws"][int(rng.integers(len(d["laws"])))]
    scaled = {
        f"identifier.{f}": [float(v) * _log_uniform(rng, d[f"{f}_log10"]) for v in getattr(idf, f)]
        for f in ("P0", "Q", "R", "beta")
    }
    return {
        "identifier.w_fixed": w_fixed,
        "control.P": P,
        "control.K": K,
        "control.law": law,
        "identifier.eta": eta,
        **scaled,
    }


def perturbation(rng: np.random.Generator, d: dict, s) -> dict:
    """A perturbed plant for the configuration: the scenario fields it sets."""
    n = s.n_joints
    limit = np.array(s.plant.torque_limit, dtype=float)
    limit = np.where(np.isfinite(limit), limit, 0.0)
    return {
        "plant.mass_scale": [float(rng.uniform(*d["mass_scale"])) for _ in range(n)],
        "plant.inertia_scale": [float(rng.uniform(*d["inertia_scale"])) for _ in range(n)],
        "plant.damping_scale": [_log_uniform(rng, d["damping_log10"]) for _ in range(n)],
        "plant.payload_mass": float(rng.uniform(*d["payload_kg"])),
        "plant.coulomb_friction": [
            float(rng.uniform(*d["coulomb_share"]) * lim) for lim in limit.tolist()
        ],
    }


def grid(
    study: dict, arm: str, seed: int, twins: bool = False, chain: str | None = None
) -> tuple[object, list[dict]]:
    """The base scenario and the arm's configurations for this seed, in order (``twins``:
    each followed by its perturbed twin; ``chain``: every one with that signal chain)."""
    s = base_scenario(study, arm)
    a = study["arms"][arm]
    if a.get("draw") == "around":
        configs = [
            draw_around(np.random.default_rng([seed, k]), study["around"], s)
            for k in range(a["runs"])
        ]
    else:
        b = start_gains(s)
        configs = [
            draw(np.random.default_rng([seed, k]), study["draw"], b) for k in range(a["runs"])
        ]
    if chain:
        configs = [{**c, "chain": chain} for c in configs]
    if not twins:
        return s, configs
    out = []
    for k, c in enumerate(configs):
        out.append(c)
        out.append({**c, **perturbation(np.random.default_rng([seed, k, 1]), study["perturb"], s)})
    return s, out


def outcome(summary: dict, tracked_mrad: float, limited_share: float) -> str:
    if summary["diverged"]:
        return "diverged"
    if max(summary["torque_at_limit_share"]) > limited_share:
        return "limited"
    worst = max(summary["rms_error_rad"])
    return "tracked" if np.isfinite(worst) and worst < tracked_mrad * 1e-3 else "neither"


def run_grid(
    study: dict, arm: str, seed: int, cache: Path, twins: bool = False, chain: str | None = None
) -> list[dict]:
    """Every configuration's 20 s run (cached in ``cache``): its overrides and outcome."""
    from ioc_mujoco import api
    from ioc_mujoco.batch import simulate_batch

    base, configs = grid(study, arm, seed, twins, chain)
    if cache.exists():
        rows = [json.loads(line) for line in cache.read_text().splitlines()]
        same = [r["set"] for r in rows] == json.loads(json.dumps(configs))
        if same and all("torque_at_limit_share" in r for r in rows):
            return rows
    scenarios = [api.resolve(base, overrides=c) for c in configs]
    start = time.perf_counter()
    results = simulate_batch(scenarios, keep_arrays=False)
    print(
        f"{len(results)} runs of {study['duration']:g} s in {time.perf_counter() - start:.0f} s",
        file=sys.stderr,
    )
    rows = []
    for k, (c, res) in enumerate(zip(configs, results, strict=True)):
        summ = res.summary
        rows.append(
            {
                "index": k,
                "set": c,
                "outcome": outcome(summ, study["tracked_mrad"], study["limited_share"]),
                "diverged_at_step": summ["diverged_at_step"],
                "rms_error_rad": [float(v) for v in summ["rms_error_rad"]],
                "torque_at_limit_share": [float(v) for v in summ["torque_at_limit_share"]],
            }
        )
    cache.parent.mkdir(parents=True, exist_ok=True)
    cache.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return rows


def verdicts(study: dict, arm: str, rows: list[dict], dump: Path | None = None) -> list[dict]:
    """The verdict of every configuration, from its scenario alone (``dump``: its figures,
    one JSON line per configuration)."""
    from ioc_mujoco import api
    from ioc_mujoco.run.metrics import json_safe
    from ioc_mujoco.verdict import verdict

    base = base_scenario(study, arm)
    out = []
    f = open(dump, "w") if dump else None  # noqa: SIM115 - closed below
    try:
        for r in rows:
            v = verdict(api.resolve(base, overrides=r["set"]))
            out.append({"verdict": v.verdict, "reason": v.reason, "predicted": v.predicted_rms})
            if f:
                figures = {
                    "index": r["index"],
                    "outcome": r["outcome"],
                    "verdict": v.verdict,
                    "reason": v.reason,
                    "radius": v.radius,
                    "start": {
                        k: v.start.get(k)
                        for k in (
                            "duration_s",
                            "diverged_at_step",
                            "peak_speed",
                            "end_error",
                            "end_at_limit",
                        )
                    }
                    if v.start
                    else None,
                    "predicted": v.predicted_rms,
                    "measured": r["rms_error_rad"],
                }
                f.write(json.dumps(json_safe(figures)) + "\n")
    finally:
        if f:
            f.close()
    return out


def grid_tag(arm: str, seed: int, runs: int, twins: bool, chain: str | None) -> str:
    """The name of a grid's files in --out: <tag>.jsonl (its runs), <tag>-verdicts.jsonl."""
    tag = f"{arm}-seed{seed}-{runs}" + ("-twins" if twins else "")
    return tag + (f"-{chain}" if chain else "")


def dump_parser(doc: str) -> argparse.ArgumentParser:
    """The options of a script that reads a grid's runs and verdicts (``--dump``)."""
    p = argparse.ArgumentParser(description=doc.splitlines()[0])
    p.add_argument("--arm", required=True)
    p.add_argument("--runs", type=int, required=True)
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--twins", action="store_true")
    p.add_argument("--chain")
    p.add_argument("--menagerie")
    p.add_argument("--out", default=str(ROOT / "runs" / "stability_grid"))
    return p


def read_dump(args: argparse.Namespace) -> tuple:
    """The grid's base scenario, its runs and their verdicts, as ``main --dump`` kept them."""
    global MENAGERIE
    MENAGERIE = Path(args.menagerie) if args.menagerie else None
    study = load_study()
    study["arms"][args.arm]["runs"] = args.runs
    base, _ = grid(study, args.arm, args.seed, args.twins, args.chain)
    tag = grid_tag(args.arm, args.seed, args.runs, args.twins, args.chain)
    lines = lambda name: (Path(args.out) / name).read_text().splitlines()  # noqa: E731
    rows = [json.loads(x) for x in lines(f"{tag}.jsonl")]
    judged = [json.loads(x) for x in lines(f"{tag}-verdicts.jsonl")]
    return base, rows, judged


def reason_key(reason: str) -> str:
    """The part of the verdict that made it: its reason's head, or the rule within it."""
    if "sit at the torque limits" in reason:
        return "held at the limits"
    if "alternate in sign" in reason:
        return "sign alternation"
    return reason.split(":")[0]


def confusion(rows: list[dict], judged: list[dict]) -> dict:
    table = {v: dict.fromkeys(OUTCOMES, 0) for v in VERDICTS}
    for r, j in zip(rows, judged, strict=True):
        table[j["verdict"]][r["outcome"]] += 1
    return table


def prediction(rows: list[dict], judged: list[dict]) -> dict:
    """How the predicted RMS error compares with the measured one on the stable runs that
    track: the share within a factor of 3 (worst joint against worst joint, and every joint),
    and the ratios' quartiles."""
    ratios, every = [], []
    for r, j in zip(rows, judged, strict=True):
        if j["verdict"] != "stable" or r["outcome"] != "tracked" or not j.get("predicted"):
            continue
        got, want = np.array(r["rms_error_rad"]), np.array(j["predicted"])
        ratios.append(float(got.max() / max(want.max(), 1e-300)))
        every.append(
            bool(
                np.all(
                    (got / np.maximum(want, 1e-300) <= 3)
                    & (got / np.maximum(want, 1e-300) >= 1 / 3)
                )
            )
        )
    if not ratios:
        return {"runs": 0}
    a = np.array(ratios)
    return {
        "runs": len(a),
        "within_3": float(np.mean((a <= 3) & (a >= 1 / 3))),
        "every_joint_within_3": float(np.mean(every)),
        "quartiles": [float(v) for v in np.quantile(a, [0.25, 0.5, 0.75])],
    }


def markdown(table: dict) -> str:
    lines = ["| verdict | " + " | ".join(OUTCOMES) + " | all |", "|---" * (len(OUTCOMES) + 2) + "|"]
    for v in VERDICTS:
        counts = [table[v][o] for o in OUTCOMES]
        lines.append(f"| {v} | " + " | ".join(map(str, counts)) + f" | {sum(counts)} |")
    tot = [sum(table[v][o] for v in VERDICTS) for o in OUTCOMES]
    lines.append("| all | " + " | ".join(map(str, tot)) + f" | {sum(tot)} |")
    return "\n".join(lines)


def figures(table: dict) -> dict:
    """The done-when figures: missed divergences, tracked runs called unstable / stable,
    the share of unknown verdicts."""
    tracked = sum(table[v]["tracked"] for v in VERDICTS)
    total = sum(sum(table[v].values()) for v in VERDICTS)
    return {
        "stable_diverged": table["stable"]["diverged"],
        "tracked_unstable": table["unstable"]["tracked"] / max(tracked, 1),
        "tracked_stable": table["stable"]["tracked"] / max(tracked, 1),
        "unknown": sum(table["unknown"].values()) / max(total, 1),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--arm", default="two_link", help="an [arms] entry of the study")
    p.add_argument("--seed", type=int, help="the grid's seed (default: the validation seed)")
    p.add_argument("--out", default=str(ROOT / "runs" / "stability_grid"))
    p.add_argument("--reasons", action="store_true", help="also count the verdicts' reasons")
    p.add_argument("--dump", action="store_true", help="keep every verdict's figures in --out")
    p.add_argument(
        "--twins", action="store_true", help="each configuration on a perturbed twin too"
    )
    p.add_argument("--menagerie", help="the folder of prepare.py's Menagerie copies")
    p.add_argument("--runs", type=int, help="the first RUNS configurations only")
    p.add_argument("--chain", help="every configuration with this signal chain (e.g. lab)")
    args = p.parse_args(argv)
    global MENAGERIE
    MENAGERIE = Path(args.menagerie) if args.menagerie else None
    study = load_study()
    if args.arm not in study["arms"]:
        print(f"stability_grid: --arm must be one of {', '.join(study['arms'])}", file=sys.stderr)
        return 2
    seed = study["validate_seed"] if args.seed is None else args.seed
    if args.runs:
        study["arms"][args.arm]["runs"] = min(args.runs, study["arms"][args.arm]["runs"])
    tag = grid_tag(args.arm, seed, study["arms"][args.arm]["runs"], args.twins, args.chain)
    rows = run_grid(study, args.arm, seed, Path(args.out) / f"{tag}.jsonl", args.twins, args.chain)
    start = time.perf_counter()
    dump = Path(args.out) / f"{tag}-verdicts.jsonl" if args.dump else None
    judged = verdicts(study, args.arm, rows, dump)
    took = time.perf_counter() - start
    table = confusion(rows, judged)
    print(
        f"{args.arm}{', chain ' + args.chain if args.chain else ''}, seed {seed}: {len(rows)} "
        f"runs of {study['duration']:g} s; verdicts in "
        f"{took:.0f} s ({1e3 * took / len(rows):.0f} ms each)"
    )
    print(markdown(table))
    low = sum(
        r["outcome"] == "limited" and max(r["rms_error_rad"]) < study["tracked_mrad"] * 1e-3
        for r in rows
    )
    print(f"limited runs whose worst-joint RMS is below {study['tracked_mrad']:g} mrad: {low}")
    f = figures(table)
    print(
        f"predicted stable and diverged: {f['stable_diverged']}; tracked runs called unstable "
        f"{100 * f['tracked_unstable']:.0f} %, stable {100 * f['tracked_stable']:.0f} %; "
        f"unknown {100 * f['unknown']:.0f} % of all"
    )
    for name, part in (("nominal", slice(0, None, 2)), ("perturbed", slice(1, None, 2))):
        if not args.twins:
            break
        sub = confusion(rows[part], judged[part])
        g = figures(sub)
        print(f"\n{name} plants:")
        print(markdown(sub))
        print(
            f"predicted stable and diverged: {g['stable_diverged']}; tracked runs called "
            f"unstable {100 * g['tracked_unstable']:.0f} %, stable "
            f"{100 * g['tracked_stable']:.0f} %; unknown {100 * g['unknown']:.0f} % of all"
        )
    pr = prediction(rows, judged)
    if pr["runs"]:
        q = pr["quartiles"]
        print(
            f"predicted RMS error on {pr['runs']} stable runs that track: measured / predicted "
            f"(worst joints) within a factor of 3 for {100 * pr['within_3']:.0f} % "
            f"(every joint: {100 * pr['every_joint_within_3']:.0f} %); quartiles "
            f"{q[0]:.2f}, {q[1]:.2f}, {q[2]:.2f}"
        )
    if args.reasons:
        from collections import Counter

        keyed, held = Counter(), {}
        for r, j in zip(rows, judged, strict=True):
            key = (j["verdict"], r["outcome"], reason_key(j["reason"]))
            keyed[key] += 1
            held[key] = max(held.get(key, 0.0), max(r["torque_at_limit_share"]))
        # after it: the largest share of [5, 20] s that any of those runs spends at a limit
        for (v, o, why), count in sorted(keyed.items()):
            at = "" if o == "diverged" else f"  (at a limit: {100 * held[v, o, why]:.3g} %)"
            print(f"  {v:8s} {o:8s} {count:5d}  {why}{at}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
