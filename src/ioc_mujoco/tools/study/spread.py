"""The report of a study of several seeds (``--seeds K``): each kind's median and range over
the seeds, the test set, the paired tests (``paired``) and a verdict that names only the
differences that hold on every seed."""

from __future__ import annotations

import math
import statistics

from ...logs.mcap_sink import versions
from .paired import paired_section, paired_verdict
from .report import _fmt, _late, _mark, kind_name, left_out, table


def _gain(c: dict) -> float:
    """The gain an unfinished search's mark reports (-inf for a plateaued one)."""
    return c.get("gain", math.inf) if not c.get("trials") or not c["plateau"] else -math.inf


def _range(values: list[float]) -> str:
    finite = [v for v in values if math.isfinite(v)]
    med = statistics.median(values) if values else math.nan
    if not finite:
        return _fmt(med)
    return f"{_fmt(med)} [{_fmt(min(values))}–{_fmt(max(values))}]"


def seeds_report(
    proto, budget_line, ss, by_seed, start, entries, rows, cases, skipped, png, conv
) -> str:
    """report.md of a study of several seeds: setup, the tunings' median and range over the
    seeds, the test set per tuning, the paired tests and the verdict. ``conv``: seed ->
    (kind, robust) -> ``protocol.convergence``."""

    f = proto.facts
    names = [c.name for c in cases]
    tabs = {
        s: table([r for r in rows if r["search_seed"] in (None, s)]) for s in ss
    }  # the start's rows are every seed's
    marks: dict = {}
    for per_seed in conv.values():  # a kind is unfinished if one of its seeds is: the seed
        for key, c in per_seed.items():  # whose last quarter gained most
            old = marks.get(key)
            if old is None or _gain(c) > _gain(old):
                marks[key] = c
    late = _late(marks)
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
