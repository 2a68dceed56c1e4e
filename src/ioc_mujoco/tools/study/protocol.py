"""What a study runs: the searches, the test set and the ablation, then its files written."""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ... import api
from ...errors import UserError
from .. import tuning
from .report import METRICS, figure, kind_name, report_md, write_csv

# trials per kind: (nominal, robust); batch: trials asked at once
BUDGETS = {"tiny": (4, 2, 4), "small": (300, 30, 16), "full": (1000, 300, 16)}
MARGINS = True  # the report's margins table of every tuned built-in controller
CONVERGENCE = True  # the report's table of how each search ended
PLATEAU = 0.01  # log10: a search whose last quarter of trials gained less has plateaued
MARGINS_S = 10.0  # its runs' length at most (the base scenario's duration if shorter)


@dataclass(frozen=True)
class Entry:
    """One controller of the test set: a name, its kind and tuning, its overrides."""

    name: str
    kind: str
    tuning: str  # "nominal", "robust", or "start" (the untuned starting design)
    overrides: tuple[str, ...]


def row_of(summary: dict, limits) -> dict:
    """The figures of one run, in mrad (None where it diverged or failed)."""
    if "error" in summary:
        return {"status": "error", **dict.fromkeys(METRICS)}
    if summary["diverged"]:
        return {"status": "diverged", **dict.fromkeys(METRICS)}
    rms = [v for v in summary["rms_error_rad"] if v is not None]
    ide = [v for v in summary.get("rms_identification_error") or [] if v is not None]
    torque = summary["max_abs_torque_nm"]
    share = max(
        (
            t / lim
            for t, lim in zip(torque, limits, strict=True)
            if t is not None and math.isfinite(lim)
        ),
        default=None,
    )
    return {
        "status": "ok",
        "worst_rms_mrad": max(rms) * 1e3,
        "mean_rms_mrad": sum(rms) / len(rms) * 1e3,
        "worst_identification_mrad": max(ide) * 1e3 if ide else None,
        "max_torque_share": share,
    }


def run_study(
    proto: tuning.Protocol,
    out: Path,
    budget: str = "small",
    seed: int = 0,
    kinds=None,
    executor: str = "local",
    workers: int | None = None,
    progress: bool = True,
    resume: bool = False,
    overwrite: bool = False,
    inputs=(),
) -> Path:
    """Run the study into ``out``; returns the path of report.md. ``inputs``: the files it
    reads (its scenario, its model), which it never writes over."""
    if budget not in BUDGETS:
        raise UserError(f"study: --budget must be one of {', '.join(BUDGETS)}")
    trials, robust_trials, batch = BUDGETS[budget]
    kinds = list(kinds or tuning.KINDS)
    tuning.check_kinds(kinds)
    skipped = {k: proto.supports(k) for k in kinds if proto.supports(k)}
    kinds = [k for k in kinds if k not in skipped]
    if not kinds:
        raise UserError(
            f"study: no controller kind to tune on {proto.label} ("
            + "; ".join(f"{k}: {why}" for k, why in skipped.items())
            + ")"
        )
    record = proto.inputs()  # a --resume with any of these changed is refused
    for kind in kinds:
        if kind.partition(":")[0].endswith(".py"):
            record.file("controller file", kind.partition(":")[0])
    record.setting("--budget", budget)
    record.setting("--seed", seed)
    record.setting("--kinds", list(kinds))
    with tuning.claimed(out, resume, overwrite, "study", record, inputs) as work:
        cases = proto.test_set()
        runs_per_ctl = sum(len(c.seeds) for c in cases)
        todo = [(k, r) for k in kinds for r in (False, True)]
        entries_n = 2 * len(kinds) + 1
        show = tuning.Progress(
            tuning.runs_of(proto, todo, trials, robust_trials) + runs_per_ctl * entries_n + 4,
            progress,
        )
        if progress:
            print(
                f"study {proto.label} ({proto.facts.n} joints), budget {budget} "
                f"({trials} nominal / {robust_trials} robust trials per kind), seed {seed}, into "
                f"{out}" + "".join(f"; {k} left out: {why}" for k, why in skipped.items()),
                file=sys.stderr,
            )
        times: dict[str, float] = {}
        evaluator = tuning.Evaluator(executor, workers, "study")
        studies = {}
        t_all = time.perf_counter()
        try:
            for kind, robust in todo:
                t0 = time.perf_counter()
                n = robust_trials if robust else trials
                st = tuning.tune(
                    kind,
                    robust,
                    n,
                    seed,
                    batch,
                    progress=show,
                    proto=proto,
                    journal=work / tuning.JOURNAL,
                    evaluator=evaluator,
                )
                studies[kind, robust] = st
                tuning.write_winner(proto, kind, robust, st, work / "scenarios", n, seed, "cmaes")
                times[tuning.study_name(kind, robust)] = time.perf_counter() - t0
            entries = [
                Entry(
                    f"neural ({'paper box, default' if proto.pelican else 'start'})",
                    "inverse_optimal",
                    "start",
                    (),
                )
            ]
            for kind in kinds:
                for robust in (False, True):
                    best = studies[kind, robust].best_trial.user_attrs["overrides"]
                    tag = "robust" if robust else "nominal"
                    entries.append(Entry(f"{kind_name(kind)} ({tag})", kind, tag, tuple(best)))
            t0 = time.perf_counter()
            rows = _test(proto, entries, cases, evaluator, show)
            ablation = (
                _ablation(proto, studies, evaluator, show) if "inverse_optimal" in kinds else []
            )
            times["test set and ablation"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            margin_rows = _margins(proto, entries[1:], workers) if MARGINS else []
            times["margins"] = time.perf_counter() - t0
        finally:
            evaluator.close()
        times["total"] = time.perf_counter() - t_all
        write_csv(work / "results.csv", rows)
        png = figure(work / "test_set.png", rows, entries, cases, proto.label, proto.window)
        text = report_md(
            proto,
            studies,
            entries,
            rows,
            cases,
            ablation,
            skipped,
            budget,
            seed,
            (trials, robust_trials, batch),
            png.name,
        )
        if CONVERGENCE:
            text += _convergence_section(studies, proto.window)
        if margin_rows:
            text += _margins_section(margin_rows)
        (work / "report.md").write_text(text)
        (work / "timings.json").write_text(
            json.dumps({k: round(v, 2) for k, v in times.items()}, indent=1) + "\n"
        )
    return out / "report.md"


def _margins(proto, entries, workers) -> list:
    """``tools.margins`` of every tuned built-in controller, on threads (the C engine)."""
    import os
    from concurrent.futures import ThreadPoolExecutor

    from ..margins import measure

    builtin = [e for e in entries if ":" not in e.kind]
    duration = min(MARGINS_S, proto.base.duration)

    def one(e):
        s = api.resolve(proto.base, overrides=list(e.overrides))
        m = measure(s, duration)
        m.name = e.name
        return m

    with ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        return list(pool.map(one, builtin))


def convergence(study) -> dict:
    """How a search ended: its trials, its best objective (log10 of the RMS error in rad) at
    three quarters of them and at the end, and whether the last quarter gained less than
    PLATEAU."""
    values = [t.value for t in study.trials if t.value is not None]
    if not values:
        return {"trials": 0}
    best = [min(values[: i + 1]) for i in range(len(values))]
    quarter = best[max(len(best) * 3 // 4 - 1, 0)]
    gain = quarter - best[-1]
    return {
        "trials": len(values),
        "first": values[0],
        "three_quarters": quarter,
        "best": best[-1],
        "gain": gain,
        "plateau": gain < PLATEAU,
    }


def _convergence_section(studies, window: str) -> str:
    lines = [
        "",
        "## Convergence",
        "",
        f"Each search's best objective (worst joint's RMS error over {window}, geometric mean "
        "over its plants, mrad) after its first trial, after three quarters of its trials and at "
        f"its end. A search whose last quarter gained less than a factor {10**PLATEAU:.3f} "
        "(0.01 in log10) has plateaued; one that gained more may not have finished.",
        "",
        "| search | trials | first | at 3/4 | end | last quarter's gain | plateaued |",
        "|---|---|---|---|---|---|---|",
    ]
    for (kind, robust), st in studies.items():
        c = convergence(st)
        name = f"{kind_name(kind)} ({'robust' if robust else 'nominal'})"
        if not c["trials"]:
            lines.append(f"| {name} | 0 | — | — | — | — | — |")
            continue
        mrad = lambda v: f"{1e3 * 10**v:.3g}"  # noqa: E731
        lines.append(
            f"| {name} | {c['trials']} | {mrad(c['first'])} | {mrad(c['three_quarters'])} | "
            f"{mrad(c['best'])} | ×{10 ** c['gain']:.3g} | {'yes' if c['plateau'] else 'no'} |"
        )
    return "\n".join(lines) + "\n"


def _margins_section(rows) -> str:
    from ..margins import table

    return (
        "\n## Margins\n\n"
        "How far each stage of a real arm's signal chain can go before the tuned controller "
        "stops tracking (`ioc-mujoco margins`, docs/guide/chain.md), on the nominal plant:\n\n"
        + table(rows, first="controller")
        + "\n"
    )


def _test(proto, entries, cases, evaluator, show) -> list[dict]:
    jobs, meta = [], []
    for e in entries:
        for c in cases:
            for s in c.seeds:
                seed = [f"seed={s}"] if len(c.seeds) > 1 else []
                jobs.append(list(e.overrides) + list(c.overrides) + seed)
                meta.append((e, c.name, s))
    python = any(":" in e.kind for e in entries)
    summaries = evaluator(proto.base, jobs, python)
    show.runs(f"test set: {len(jobs)} runs", len(jobs))
    limits = proto.base.plant.torque_limit
    return [
        {
            "arm": proto.label,
            "controller": e.name,
            "kind": e.kind,
            "tuning": e.tuning,
            "case": case,
            "seed": s,
            **row_of(summ, limits),
        }
        for (e, case, s), summ in zip(meta, summaries, strict=True)
    ]


def _ablation(proto, studies, evaluator, show) -> list[dict]:
    """The nominal neural winner's law with the starting design's identifier (its EKF's P(0),
    Q, R, eta and beta), and the starting design's law with the winner's identifier, on the
    nominal plant: which of the two limits the tracking."""
    best = studies["inverse_optimal", False].best_trial.user_attrs["overrides"]
    start = api.resolve(proto.base)
    won = api.resolve(proto.base, overrides=best)
    variants = [
        ("the nominal winner", best),
        ("its law, the start's identifier", best + identifier_of(start)),
        ("the start's law, its identifier", identifier_of(won)),
        ("the start (derived design)", []),
    ]
    summaries = evaluator(proto.base, [v for _, v in variants])
    show.runs("ablation: 4 runs", len(variants))
    limits = proto.base.plant.torque_limit
    return [
        {"variant": name, **row_of(s, limits)}
        for (name, _), s in zip(variants, summaries, strict=True)
    ]


IDENTIFIER_FIELDS = ("P0", "Q", "R", "eta", "beta")  # what the ablation swaps


def identifier_of(s) -> list[str]:
    """The overrides that give another scenario ``s``'s identifier (its EKF and sigmoid)."""
    return [
        f"identifier.{k}={json.dumps(_plain(getattr(s.identifier, k)))}" for k in IDENTIFIER_FIELDS
    ]


def _plain(v):
    return [_plain(x) for x in v] if isinstance(v, tuple | list) else float(v)
