"""A study's spread: the convergence figure, the paired tests between kinds, and the study of
several seeds (``--seeds K``), its report and verdict.

A difference between two kinds holds when Wilcoxon's signed-rank test (``stats``) on the
per-case errors of each seed's winners gives p < ALPHA on every seed, with the same kind lower
on each. The test on the per-case median over the seeds is printed beside it, but does not
decide.
"""

from __future__ import annotations

import itertools
import json
import math
import statistics
import sys
import time
from pathlib import Path

from .. import tuning
from .report import _fmt, _late, _mark, figure, kind_name, left_out, table, write_csv
from .stats import signed_rank

ALPHA = 0.05  # the paired tests' level, two-sided


def _best_so_far(study) -> list[float]:
    """The best objective after each told trial, in mrad."""
    out, best = [], math.inf
    for t in study.trials:
        if t.value is None:
            continue
        best = min(best, t.value)
        out.append(1e3 * 10**best)
    return out


def convergence_figure(path: Path, by_seed: dict, label: str) -> Path:
    """convergence.png: the best objective so far against trials, one panel per tuning, one
    colour per kind, one line per seed (no timestamp nor version in the PNG: a resumed study
    writes the same bytes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    kinds = list(dict.fromkeys(k for studies in by_seed.values() for k, _ in studies))
    styles = ["-", "--", ":", "-."]
    for ax, robust in zip(axes, (False, True), strict=True):
        for i, kind in enumerate(kinds):
            for j, studies in enumerate(by_seed.values()):
                ys = _best_so_far(studies[kind, robust])
                ax.plot(
                    range(1, len(ys) + 1),
                    ys,
                    styles[j % len(styles)],
                    color=f"C{i}",
                    label=kind_name(kind) if j == 0 else None,
                )
        ax.set_yscale("log")
        ax.set_xlabel("trials")
        ax.set_title(f"{'robust' if robust else 'nominal'} tunings", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("best objective so far (mrad)")
    seeds = ", ".join(
        f"{s} {('solid', 'dashed', 'dotted', 'dash-dot')[j % 4]}" for j, s in enumerate(by_seed)
    )
    fig.suptitle(f"{label}: best so far per search; seed{'s' * (len(by_seed) > 1)} {seeds}")
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata={"Software": None})
    plt.close(fig)
    return path


def _logs(tab: dict, name: str, cases: list[str]) -> list[float]:
    return [math.log10(v) if v > 0 else -math.inf for v in (tab[name, c] for c in cases)]


def pairs(entries: list, tabs: list[dict], cases: list[str]) -> list[dict]:
    """Each pair of controllers of one tuning (the starting design left out): the test on each
    seed's table, on the per-case median over the seeds, and whether the difference holds."""
    out = []
    for tag in ("robust", "nominal"):
        group = [e for e in entries if e.tuning == tag]
        for a, b in itertools.combinations(group, 2):
            per_seed = [signed_rank(_logs(t, a.name, cases), _logs(t, b.name, cases)) for t in tabs]
            median = {
                (e.name, c): statistics.median(t[e.name, c] for t in tabs)
                for e in (a, b)
                for c in cases
            }
            on_median = signed_rank(_logs(median, a.name, cases), _logs(median, b.name, cases))
            lower = [_lower(r, a, b) for r in per_seed]
            holds = all(r.p < ALPHA for r in per_seed) and len({x.name for x in lower}) == 1
            out.append(
                {
                    "tuning": tag,
                    "a": a,
                    "b": b,
                    "seeds": per_seed,
                    "lower": lower,
                    "median": on_median,
                    "median_lower": _lower(on_median, a, b),
                    "holds": holds and lower[0].name != "",
                }
            )
    return out


class _Nobody:
    name = ""
    kind = ""


def _lower(r, a, b):
    """The controller with the lower errors (the smaller rank sum of its differences)."""
    if r.t_plus < r.t_minus:
        return a
    if r.t_minus < r.t_plus:
        return b
    return _Nobody


def paired_section(entries: list, tabs: list[dict], cases: list[str]) -> list[str]:
    """report.md's table of the paired tests."""
    rows = pairs(entries, tabs, cases)
    several = len(tabs) > 1
    lines = [
        "## Paired tests",
        "",
        "Wilcoxon's signed-rank test, two-sided (docs/reference/statistics.md), per pair of "
        f"controllers of one tuning, on log10 of their worst joint's error in each of the "
        f"{len(cases)} test cases (the median over a case's noise seeds; a diverged case ranks "
        "worst; equal cases are dropped): n pairs left, the rank sums T+ (cases where the first "
        "is worse) and T−, p, and the controller with the lower errors. "
        + (
            f"One test per seed, on that seed's winners; a difference holds when p < {ALPHA} on "
            "every seed with the same controller lower. The test on the per-case median over "
            "the seeds is shown beside it and does not decide."
            if several
            else f"A difference with p < {ALPHA} is significant for this seed only: one seed "
            "does not measure the search's own noise (`--seeds K`)."
        ),
        "",
    ]
    if several:
        lines += [
            "| pair | p on each seed (lower) | on the median over seeds | holds |",
            "|---|---|---|---|",
        ]
        for r in rows:
            each = ", ".join(
                f"{x.p:.3g} ({kind_name(lo.kind) if lo.name else '='})"
                for x, lo in zip(r["seeds"], r["lower"], strict=True)
            )
            m, ml = r["median"], r["median_lower"]
            lines.append(
                f"| {r['a'].name} – {r['b'].name} | {each} | {m.p:.3g} "
                f"({kind_name(ml.kind) if ml.name else '='}) | {'yes' if r['holds'] else 'no'} |"
            )
    else:
        lines += ["| pair | n | T+ | T− | p | lower |", "|---|---|---|---|---|---|"]
        for r in rows:
            x, lo = r["seeds"][0], r["lower"][0]
            lines.append(
                f"| {r['a'].name} – {r['b'].name} | {x.n} | {x.t_plus:g} | {x.t_minus:g} | "
                f"{x.p:.3g} | {lo.name or '='} |"
            )
    return lines + [""]


def paired_verdict(entries: list, tabs: list[dict], cases: list[str], late: dict) -> list[str]:
    """The verdict's line of the differences that hold (an unfinished search's kind left
    out)."""
    rows = [
        r
        for r in pairs(entries, tabs, cases)
        if (r["a"].kind, r["tuning"]) not in late and (r["b"].kind, r["tuning"]) not in late
    ]
    several = len(tabs) > 1
    every = f"on every one of the {len(tabs)} seeds" if several else "on this seed"
    parts = []
    for tag in ("robust", "nominal"):
        held = [r for r in rows if r["tuning"] == tag and r["holds"]]
        if not [r for r in rows if r["tuning"] == tag]:
            continue
        if held:
            parts.append(
                f"{tag}: "
                + "; ".join(
                    f"{r['lower'][0].name} below {_other(r).name} "
                    f"(p ≤ {max(x.p for x in r['seeds']):.2g})"
                    for r in held
                )
            )
        else:
            parts.append(f"{tag}: no difference")
    if not parts:
        return []
    s = (
        f"- **Paired tests.** The differences with p < {ALPHA} {every} (finished searches "
        "only): " + "; ".join(parts) + "."
    )
    if not several:
        s += " One seed does not measure the search's own noise: `--seeds K` does."
    return [s]


def _gain(c: dict) -> float:
    """The gain an unfinished search's mark reports (-inf for a plateaued one)."""
    return c.get("gain", math.inf) if not c.get("trials") or not c["plateau"] else -math.inf


def _other(r: dict):
    """The pair's controller with the higher errors."""
    return r["b"] if r["lower"][0] is r["a"] else r["a"]


def _range(values: list[float]) -> str:
    finite = [v for v in values if math.isfinite(v)]
    med = statistics.median(values) if values else math.nan
    if not finite:
        return _fmt(med)
    return f"{_fmt(med)} [{_fmt(min(values))}–{_fmt(max(values))}]"


def run_seeds(
    proto, out, budget, seed, seeds, kinds, executor, workers, progress, resume, overwrite
) -> Path:
    """The study of ``seeds`` independent searches per kind (seeds seed, seed + 1, ...), all in
    DIR/journal.log (searches named ``<kind>-<tuning>-seedN``), each seed's winners in
    DIR/scenarios/seed-N/; returns the path of report.md."""
    from . import protocol as sp

    kinds, skipped = sp.kinds_of(proto, kinds)
    budgets = {k: sp.budget_of(proto, budget, k) for k in kinds}
    todo = [(k, r) for k in kinds for r in (False, True)]
    with tuning.claimed(out, resume, overwrite, "study"):
        cases = proto.test_set()
        runs_per_ctl = sum(len(c.seeds) for c in cases)
        show = tuning.Progress(
            seeds * (sp.search_runs(proto, budgets) + runs_per_ctl * 2 * len(kinds))
            + runs_per_ctl
            + 4,
            progress,
        )
        ss = list(range(seed, seed + seeds))
        if progress:
            print(
                f"study {proto.label} ({proto.facts.n} joints), budget {budget} "
                f"({sp.budget_words(budgets)}), seeds {ss[0]}..{ss[-1]}, into {out}"
                + "".join(f"; {k} left out: {why}" for k, why in skipped.items()),
                file=sys.stderr,
            )
        times: dict[str, float] = {}
        evaluator = tuning.Evaluator(executor, workers)
        t_all = time.perf_counter()
        by_seed, entries, rows = {}, {}, []
        try:
            start = sp.start_entry(proto)
            rows += [
                {**r, "search_seed": None} for r in sp._test(proto, [start], cases, evaluator, show)
            ]
            for s in ss:
                studies = sp.searches(proto, todo, budgets, s, out, s, evaluator, show, times)
                by_seed[s] = studies
                entries[s] = sp.winners(kinds, studies)
                t0 = time.perf_counter()
                rows += [
                    {**r, "search_seed": s}
                    for r in sp._test(proto, entries[s], cases, evaluator, show)
                ]
                times[f"test set, seed {s}"] = time.perf_counter() - t0
            first = {k: by_seed[ss[0]][k] for k in by_seed[ss[0]]}
            ablation = (
                sp._ablation(proto, first, evaluator, show) if "inverse_optimal" in kinds else []
            )
            margin_rows = sp._margins(proto, entries[ss[0]], workers) if sp.MARGINS else []
        finally:
            evaluator.close()
        times["total"] = time.perf_counter() - t_all
        write_csv(out / "results.csv", rows, extra=("search_seed",))
        group = [start] + entries[ss[0]]
        mine = [r for r in rows if r["search_seed"] in (None, ss[0])]
        png = figure(out / "test_set.png", mine, group, cases, proto.label, proto.window)
        conv = convergence_figure(out / "convergence.png", by_seed, proto.label)
        text = seeds_report(
            proto, budget, budgets, ss, by_seed, start, entries, rows, cases, skipped, png.name
        )
        if ablation:
            text += (
                f"\n## What limits the neural controller (seed {ss[0]})\n\n"
                + sp.ablation_table(ablation)
                + "\n"
            )
        keyed = {(k, r, s): st for s, studies in by_seed.items() for (k, r), st in studies.items()}
        text += sp._convergence_section(keyed, proto.window, conv.name)
        if margin_rows:
            text += sp._margins_section(margin_rows).replace(
                "## Margins", f"## Margins (seed {ss[0]}'s winners)"
            )
        (out / "report.md").write_text(text)
        (out / "timings.json").write_text(
            json.dumps({k: round(v, 2) for k, v in times.items()}, indent=1) + "\n"
        )
    return out / "report.md"


def seeds_report(
    proto, budget, budgets, ss, by_seed, start, entries, rows, cases, skipped, png
) -> str:
    """report.md of a study of several seeds: setup, the tunings' median and range over the
    seeds, the test set per tuning, the paired tests and the verdict."""
    from ...logs.mcap_sink import versions
    from . import protocol as sp

    f = proto.facts
    names = [c.name for c in cases]
    tabs = {
        s: table([r for r in rows if r["search_seed"] in (None, s)]) for s in ss
    }  # the start's rows are every seed's
    marks: dict = {}
    for studies in by_seed.values():  # a kind is unfinished if one of its seeds is: the
        for key, c in sp.marks_of(studies).items():  # seed whose last quarter gained most
            old = marks.get(key)
            if old is None or (sp.unfinished(c) and c.get("gain", math.inf) > _gain(old)):
                marks[key] = c
    late = _late(marks)
    budget_line = (
        sp.budget_sentence(proto, budget, budgets)
        if budget in sp.GENERATIONS
        else f"- Budget `{budget}`: "
        + sp.budget_words(budgets)
        + f". Objective: the mean over the plants of log10 of the worst joint's RMS error over "
        f"{proto.window}."
    )
    lines = [f"# Fair study: {proto.label}, {len(ss)} seeds", ""]
    lines += [
        f"- Arm: `{proto.label}`, {f.n} joints driven; moving mass {f.mass:.4g} kg.",
        budget_line,
        f"- Seeds: {len(ss)} independent searches per kind and tuning, seeds "
        f"{', '.join(map(str, ss))} (CMA-ES). The test-set figures of a seed are those of its "
        "winners; medians and ranges are over the seeds.",
        "- Training plants: " + "; ".join(proto.training()) + ".",
        f"- Test set ({len(cases)} cases, seen by neither tuning): " + "; ".join(names) + ".",
        "- Wall times: `timings.json`.",
        "- Versions: " + ", ".join(f"{k} {v}" for k, v in versions().items()) + ".",
    ]
    for kind, why in skipped.items():
        lines.append(f"- {kind_name(kind)} is left out: {why}.")
    kinds = list(dict.fromkeys(k for k, _ in by_seed[ss[0]]))
    lines += [
        "",
        "## Tuning",
        "",
        "Best objective (10^objective, mrad): median [range] over the seeds.",
        "",
        "| controller | nominal tuning | robust tuning |",
        "|---|---|---|",
    ]
    for kind in kinds:
        cells = []
        for robust in (False, True):
            vals = [1e3 * 10 ** by_seed[s][kind, robust].best_value for s in ss]
            tag = "robust" if robust else "nominal"
            cells.append(_range(vals) + _mark(late, kind, tag))
        lines.append(f"| {kind_name(kind)} | " + " | ".join(cells) + " |")
    lines.append("")
    for tag in ("robust", "nominal"):
        group = [e for e in entries[ss[0]] if e.tuning == tag]
        lines += [
            f"## Test set, {tag} tunings",
            "",
            f"Worst joint's RMS error over {proto.window}, mrad: the median over the seeds of "
            "each seed's winner (a case's noise seeds: their median); **D**: diverged. Last "
            "row: the median over the cases, its median [range] over the seeds.",
            "",
            f"| case | {start.name} | "
            + " | ".join(e.name + _mark(late, e.kind, e.tuning) for e in group)
            + " |",
            "|---|---|" + "---|" * len(group),
        ]
        first = tabs[ss[0]]
        for case in names:
            cells = [statistics.median(tabs[s][e.name, case] for s in ss) for e in group]
            lines.append(
                f"| {case} | {_fmt(first[start.name, case])} | "
                + " | ".join(_fmt(c) for c in cells)
                + " |"
            )
        meds = {
            e.name: [statistics.median(tabs[s][e.name, c] for c in names) for s in ss]
            for e in group
        }
        start_med = statistics.median(first[start.name, c] for c in names)
        lines.append(
            f"| *median over the cases* | {_fmt(start_med)} | "
            + " | ".join(_range(meds[e.name]) for e in group)
            + " |"
        )
        lines.append("")
    lines += [f"![worst joint's RMS error per case, seed {ss[0]}'s winners]({png})", ""]
    group = entries[ss[0]]
    keyed = [[tabs[s] for s in ss]]
    lines += paired_section(group, keyed[0], names)
    lines += ["## Verdict", ""]
    for tag in ("nominal", "robust"):
        gone = [e for e in group if e.tuning == tag and (e.kind, tag) in late]
        kept = [e for e in group if e.tuning == tag and (e.kind, tag) not in late]
        s = f"- **{tag.capitalize()} tunings.** "
        s += "; ".join(
            f"{e.name}: median over the cases "
            + _range([statistics.median(tabs[x][e.name, c] for c in names) for x in ss])
            + " mrad over the seeds"
            for e in kept
        )
        if gone:
            s += ("; " if kept else "") + "; ".join(
                left_out(e.name, late[e.kind, tag]) for e in gone
            )
        lines.append(s + ".")
    lines += paired_verdict(group, keyed[0], names, late)
    lines.append("")
    return "\n".join(lines)
