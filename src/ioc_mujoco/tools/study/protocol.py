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
from .report import (
    METRICS,
    ablation_table,
    convergence_figure,
    figure,
    kind_name,
    report_md,
    write_csv,
)
from .spread import seeds_report

# fixed trials per kind: (nominal, robust, batch: trials asked at once), the same for every kind
TRIALS = {"tiny": (4, 2, 4)}
# CMA-ES generations per kind: (nominal, robust); a generation is population(d) trials for a
# search of d dimensions, so that every kind gets the same number of CMA-ES updates
GENERATIONS = {"small": (20, 10), "full": (80, 30)}
BUDGETS = (*TRIALS, *GENERATIONS)
MARGINS = True  # the report's margins table of every tuned built-in controller
CONVERGENCE = True  # the report's convergence table and figure, its unfinished searches
SPREAD = True  # the report's paired tests (and with several seeds, its spread over them)
PLATEAU = tuning.PLATEAU  # log10: a search whose last quarter of trials gained less plateaued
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


def kinds_of(proto: tuning.Protocol, kinds) -> tuple[list[str], dict[str, str]]:
    """The kinds a study tunes on this arm, and those it leaves out with why."""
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
    return kinds, skipped


def budget_of(proto: tuning.Protocol, budget: str, kind: str) -> dict:
    """What ``budget`` gives ``kind``'s searches on this arm: its dimension d, the population
    (None for a fixed-trial budget), the nominal and robust trials (a robust search's two
    starts, the derived design and the nominal winner, come first and count)."""
    if budget not in BUDGETS:
        raise UserError(f"study: --budget must be one of {', '.join(BUDGETS)}")
    d = proto.dimensions(kind)
    if budget in TRIALS:
        trials, robust_trials, batch = TRIALS[budget]
        return {"d": d, "popsize": None, "trials": trials, "robust": robust_trials, "batch": batch}
    g, g_robust = GENERATIONS[budget]
    lam = tuning.population(d)
    return {"d": d, "popsize": lam, "trials": 1 + g * lam, "robust": 2 + g_robust * lam}


def inputs_record(proto: tuning.Protocol, kinds, budget: str, seed: int, seeds: int):
    """What a study's results depend on beyond its scenario: a --resume with any of it changed
    is refused (``tools.inputs``)."""
    record = proto.inputs()
    for kind in kinds:
        if kind.partition(":")[0].endswith(".py"):
            record.file("controller file", kind.partition(":")[0])
    record.setting("--budget", budget)
    record.setting("--seed", seed)
    record.setting("--kinds", list(kinds))
    if seeds != 1:  # a one-seed study's record stays what it was
        record.setting("--seeds", seeds)
    return record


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
    seeds: int = 1,
) -> Path:
    """Run the study into ``out`` (``seeds`` independent searches per kind, seeds ``seed``,
    ``seed`` + 1, ...); returns the path of report.md. ``inputs``: the files it reads (its
    scenario, its model), which it never writes over."""
    if budget not in BUDGETS:
        raise UserError(f"study: --budget must be one of {', '.join(BUDGETS)}")
    if seeds < 1:
        raise UserError(f"study: --seeds must be at least 1, not {seeds}")
    if seeds > 1:
        return run_seeds(
            proto,
            out,
            budget,
            seed,
            seeds,
            kinds,
            executor,
            workers,
            progress,
            resume,
            overwrite,
            inputs,
        )
    kinds, skipped = kinds_of(proto, kinds)
    budgets = {k: budget_of(proto, budget, k) for k in kinds}
    # the fixed budget's figures, as report.md has always stated them
    trials, robust_trials, batch = TRIALS.get(budget, (None, None, None))
    record = inputs_record(proto, kinds, budget, seed, seeds)
    with tuning.claimed(out, resume, overwrite, "study", record, inputs) as work:
        cases = proto.test_set()
        runs_per_ctl = sum(len(c.seeds) for c in cases)
        todo = [(k, r) for k in kinds for r in (False, True)]
        entries_n = 2 * len(kinds) + 1
        show = tuning.Progress(
            search_runs(proto, budgets) + runs_per_ctl * entries_n + 4,
            progress,
        )
        if progress:
            print(
                f"study {proto.label} ({proto.facts.n} joints), budget {budget} "
                f"({budget_words(budgets)}), seed {seed}, into "
                f"{out}" + "".join(f"; {k} left out: {why}" for k, why in skipped.items()),
                file=sys.stderr,
            )
        times: dict[str, float] = {}
        evaluator = tuning.Evaluator(executor, workers, "study")
        t_all = time.perf_counter()
        try:
            studies = searches(proto, todo, budgets, seed, work, None, evaluator, show, times)
            entries = [start_entry(proto)] + winners(kinds, studies)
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
            budget_line=None if budget in TRIALS else budget_sentence(proto, budget, budgets),
            marks=marks_of(studies) if CONVERGENCE else None,
            paired=SPREAD,
        )
        if CONVERGENCE:
            fig = convergence_figure(work / "convergence.png", {seed: studies}, proto.label)
            text += _convergence_section(studies, proto.window, fig.name)
        if margin_rows:
            text += _margins_section(margin_rows)
        (work / "report.md").write_text(text)
        (work / "timings.json").write_text(
            json.dumps({k: round(v, 2) for k, v in times.items()}, indent=1) + "\n"
        )
    return out / "report.md"


def search_runs(proto: tuning.Protocol, budgets: dict) -> int:
    """The runs the searches of ``budgets`` (kind -> budget_of) cost."""
    plants = len(proto.training())
    return sum(b["trials"] + b["robust"] * plants for b in budgets.values())


def budget_words(budgets: dict) -> str:
    """The trials per kind, for the progress line."""
    if len({(b["trials"], b["robust"]) for b in budgets.values()}) == 1:
        b = next(iter(budgets.values()))
        return f"{b['trials']} nominal / {b['robust']} robust trials per kind"
    return "; ".join(
        f"{kind_name(k)} {b['trials']} nominal / {b['robust']} robust trials"
        for k, b in budgets.items()
    )


def budget_sentence(proto: tuning.Protocol, budget: str, budgets: dict) -> str:
    """report.md's budget line for a generation-sized budget."""
    g, g_robust = GENERATIONS[budget]
    return (
        f"- Budget `{budget}`: {g} CMA-ES generations on the nominal plant and {g_robust} "
        f"robust ones (each trial on the {len(proto.training())} training plants) per kind, a "
        "generation being the population of the search's dimension d (4 + ⌊3 ln d⌋ trials); "
        "first the starts (the derived design; for a robust search also the nominal winner), "
        f"and a restart from the best trial with twice the population when a run's last "
        f"{tuning.STALL} generations gained less than {PLATEAU} in log10. Trials per kind "
        "(d, population, nominal / robust): "
        + "; ".join(
            f"{kind_name(k)} ({b['d']}, {b['popsize']}, {b['trials']} / {b['robust']})"
            for k, b in budgets.items()
        )
        + f". Objective: the mean over the plants of log10 of the worst joint's RMS error over "
        f"{proto.window}."
    )


def start_entry(proto: tuning.Protocol) -> Entry:
    """The untuned starting design, the first controller of the test set."""
    return Entry(
        f"neural ({'paper box, default' if proto.pelican else 'start'})",
        "inverse_optimal",
        "start",
        (),
    )


def winners(kinds, studies) -> list[Entry]:
    """Each search's winner, nominal then robust per kind."""
    out = []
    for kind in kinds:
        for robust in (False, True):
            best = studies[kind, robust].best_trial.user_attrs["overrides"]
            tag = "robust" if robust else "nominal"
            out.append(Entry(f"{kind_name(kind)} ({tag})", kind, tag, tuple(best)))
    return out


def searches(proto, todo, budgets, seed, out, tag, evaluator, show, times) -> dict:
    """Every search of ``todo`` for one seed, its winners written into out/scenarios (out/
    scenarios/seed-N with ``tag``, the seed of a study of several); (kind, robust) -> study.
    A robust search of a generation-sized budget also starts from the nominal winner."""
    studies = {}
    folder = out / "scenarios" / (f"seed-{seed}" if tag is not None else "")
    for kind, robust in todo:
        t0 = time.perf_counter()
        b = budgets[kind]
        n = b["robust"] if robust else b["trials"]
        starts = None
        if robust and b["popsize"] is not None:
            starts = [studies[kind, False].best_trial.params]
            if starts[0] == proto.start(kind):
                n -= 1  # one start, not two
        st = tuning.tune(
            kind,
            robust,
            n,
            seed,
            b.get("batch", 16),
            progress=show,
            proto=proto,
            journal=out / tuning.JOURNAL,
            evaluator=evaluator,
            popsize=b["popsize"],
            starts=starts,
            name=tuning.study_name(kind, robust, tag),
        )
        studies[kind, robust] = st
        tuning.write_winner(proto, kind, robust, st, folder, n, seed, "cmaes")
        times[tuning.study_name(kind, robust, tag)] = time.perf_counter() - t0
    return studies


def marks_of(studies) -> dict:
    """(kind, robust) -> convergence(study), for the unfinished marks of the tables."""
    return {key: convergence(st) for key, st in studies.items()}


def run_seeds(
    proto,
    out,
    budget,
    seed,
    seeds,
    kinds,
    executor,
    workers,
    progress,
    resume,
    overwrite,
    inputs=(),
) -> Path:
    """The study of ``seeds`` independent searches per kind (seeds seed, seed + 1, ...), all in
    DIR/journal.log (searches named ``<kind>-<tuning>-seedN``), each seed's winners in
    DIR/scenarios/seed-N/; returns the path of report.md."""
    kinds, skipped = kinds_of(proto, kinds)
    budgets = {k: budget_of(proto, budget, k) for k in kinds}
    todo = [(k, r) for k in kinds for r in (False, True)]
    record = inputs_record(proto, kinds, budget, seed, seeds)
    with tuning.claimed(out, resume, overwrite, "study", record, inputs) as work:
        cases = proto.test_set()
        runs_per_ctl = sum(len(c.seeds) for c in cases)
        show = tuning.Progress(
            seeds * (search_runs(proto, budgets) + runs_per_ctl * 2 * len(kinds))
            + runs_per_ctl
            + 4,
            progress,
        )
        ss = list(range(seed, seed + seeds))
        if progress:
            print(
                f"study {proto.label} ({proto.facts.n} joints), budget {budget} "
                f"({budget_words(budgets)}), seeds {ss[0]}..{ss[-1]}, into {out}"
                + "".join(f"; {k} left out: {why}" for k, why in skipped.items()),
                file=sys.stderr,
            )
        times: dict[str, float] = {}
        evaluator = tuning.Evaluator(executor, workers, "study")
        t_all = time.perf_counter()
        by_seed, entries, rows = {}, {}, []
        try:
            start = start_entry(proto)
            rows += [
                {**r, "search_seed": None} for r in _test(proto, [start], cases, evaluator, show)
            ]
            for s in ss:
                studies = searches(proto, todo, budgets, s, work, s, evaluator, show, times)
                by_seed[s] = studies
                entries[s] = winners(kinds, studies)
                t0 = time.perf_counter()
                rows += [
                    {**r, "search_seed": s}
                    for r in _test(proto, entries[s], cases, evaluator, show)
                ]
                times[f"test set, seed {s}"] = time.perf_counter() - t0
            first = {k: by_seed[ss[0]][k] for k in by_seed[ss[0]]}
            ablation = (
                _ablation(proto, first, evaluator, show) if "inverse_optimal" in kinds else []
            )
            margin_rows = _margins(proto, entries[ss[0]], workers) if MARGINS else []
        finally:
            evaluator.close()
        times["total"] = time.perf_counter() - t_all
        write_csv(work / "results.csv", rows, extra=("search_seed",))
        group = [start] + entries[ss[0]]
        mine = [r for r in rows if r["search_seed"] in (None, ss[0])]
        png = figure(work / "test_set.png", mine, group, cases, proto.label, proto.window)
        conv = convergence_figure(work / "convergence.png", by_seed, proto.label)
        budget_line = (
            budget_sentence(proto, budget, budgets)
            if budget in GENERATIONS
            else f"- Budget `{budget}`: {budget_words(budgets)}. Objective: the mean over the "
            f"plants of log10 of the worst joint's RMS error over {proto.window}."
        )
        conv_marks = {s: marks_of(studies) for s, studies in by_seed.items()}
        text = seeds_report(
            proto,
            budget_line,
            ss,
            by_seed,
            start,
            entries,
            rows,
            cases,
            skipped,
            png.name,
            conv_marks,
        )
        if ablation:
            text += (
                f"\n## What limits the neural controller (seed {ss[0]})\n\n"
                + ablation_table(ablation)
                + "\n"
            )
        keyed = {(k, r, s): st for s, studies in by_seed.items() for (k, r), st in studies.items()}
        text += _convergence_section(keyed, proto.window, conv.name)
        if margin_rows:
            text += _margins_section(margin_rows).replace(
                "## Margins", f"## Margins (seed {ss[0]}'s winners)"
            )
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
    runs = [tuning.run_of(t) for t in study.trials if getattr(t, "system_attrs", None)]
    return {
        "trials": len(values),
        "restarts": max((r[0] for r in runs if r), default=0),
        "first": values[0],
        "three_quarters": quarter,
        "best": best[-1],
        "gain": gain,
        "plateau": gain < PLATEAU,
    }


def unfinished(c: dict) -> bool:
    """A search that has not plateaued (or has no trial): its result may not be its best."""
    return not c.get("trials") or not c["plateau"]


def _convergence_section(studies, window: str, figure: str | None = None, seeds=None) -> str:
    lines = [
        "",
        "## Convergence",
        "",
        f"Each search's best objective (worst joint's RMS error over {window}, geometric mean "
        "over its plants, mrad) after its first trial, after three quarters of its trials and at "
        "its end, and the CMA-ES restarts it made (a generation-sized budget's). A search "
        f"whose last quarter gained less than a factor {10**PLATEAU:.3f} "
        '(0.01 in log10) has plateaued ("at its first trial": it never improved on its start); '
        "one that gained more is **unfinished**: the tables mark it, and the verdict leaves it "
        "out of its ranking.",
        "",
        "| search | trials | restarts | first | at 3/4 | end | last quarter's gain | plateaued |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for key, st in studies.items():
        kind, robust = key[:2]
        c = convergence(st)
        name = f"{kind_name(kind)} ({'robust' if robust else 'nominal'})"
        if len(key) > 2:
            name += f", seed {key[2]}"
        if not c["trials"]:
            lines.append(f"| {name} | 0 | — | — | — | — | — | — |")
            continue
        mrad = lambda v: f"{1e3 * 10**v:.3g}"  # noqa: E731
        lines.append(
            f"| {name} | {c['trials']} | {c['restarts']} | {mrad(c['first'])} | "
            f"{mrad(c['three_quarters'])} | "
            f"{mrad(c['best'])} | ×{10 ** c['gain']:.3g} | "
            f"{_ended(c)} |"
        )
    if figure:
        lines += ["", f"![best objective so far against trials]({figure})"]
    return "\n".join(lines) + "\n"


def _ended(c: dict) -> str:
    """The convergence table's last cell: plateaued (at the start when the search never
    improved on its first trial), or unfinished."""
    if not c["plateau"]:
        return "no: **unfinished**"
    return "yes, at its first trial" if c["best"] >= c["first"] else "yes"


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
