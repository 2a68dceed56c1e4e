"""What a study writes of its runs: results.csv, the tables and verdict of report.md, the
figure."""

from __future__ import annotations

import csv
import io
import math
import statistics
from pathlib import Path

from ...logs.mcap_sink import versions
from ...scenario.kinds import KINDS as BUILTIN
from ..tuning import Protocol
from .paired import paired_section, paired_verdict

# a tracking error within this factor of the identification error: identification limits it
IDENTIFICATION_BOUND = 1.5
METRICS = ("worst_rms_mrad", "mean_rms_mrad", "worst_identification_mrad", "max_torque_share")


SHORT_NAMES = {k.name: k.display for k in BUILTIN}


def kind_name(kind: str) -> str:
    return SHORT_NAMES.get(kind, kind.rpartition(":")[2])


def _fmt(v) -> str:
    """A figure for the report: 3 significant digits, D for a diverged or failed run."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "**D**"
    return f"{v:.3g}"


def _cell(v) -> str:
    if v is None:
        return ""
    return repr(float(v)) if isinstance(v, float) else str(v)


def write_csv(path: Path, rows: list[dict], extra: tuple[str, ...] = ()) -> None:
    """results.csv; ``extra``: columns after the figures (a study of several seeds: the
    search's seed, empty for the starting design that every seed shares)."""
    cols = ["arm", "controller", "kind", "tuning", "case", "seed", "status", *METRICS, *extra]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: _cell(r.get(k)) for k in cols})
    tmp = path.with_suffix(".csv.tmp")
    tmp.write_text(buf.getvalue())
    tmp.replace(path)


def read_rows(path: Path) -> list[dict]:
    """results.csv back as rows, its figures as floats (None where a run diverged)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k in METRICS:
            r[k] = float(r[k]) if r[k] else None
        r["seed"] = int(r["seed"])
        if "search_seed" in r:
            r["search_seed"] = int(r["search_seed"]) if r["search_seed"] else None
    return rows


def table(rows: list[dict]) -> dict[tuple[str, str], float]:
    """(controller, case) -> the median over seeds of the worst joint's RMS error (mrad);
    inf where any seed diverged or failed."""
    vals: dict[tuple[str, str], list] = {}
    for r in rows:
        vals.setdefault((r["controller"], r["case"]), []).append(r["worst_rms_mrad"])
    return {
        k: (math.inf if any(x is None for x in v) else statistics.median(v))
        for k, v in vals.items()
    }


def _median(values) -> float:
    return statistics.median(values) if values else math.nan


def ablation_table(ablation: list[dict]) -> str:
    """The ablation's table, as report.md shows it."""
    lines = [
        "The nominal plant; identifier = the EKF's P(0), Q, R, η and β.",
        "",
        "| variant | worst tracking RMS (mrad) | worst identification RMS (mrad) |",
        "|---|---|---|",
    ]
    for a in ablation:
        lines.append(
            f"| {a['variant']} | {_fmt(a['worst_rms_mrad'])} | "
            f"{_fmt(a['worst_identification_mrad'])} |"
        )
    return "\n".join(lines) + "\n"


def report_md(
    proto: Protocol,
    studies: dict,
    entries: list,
    rows: list[dict],
    cases: list,
    ablation: list[dict],
    skipped: dict[str, str],
    budget: str,
    seed: int,
    sizes: tuple[int, int, int],
    figure: str,
    budget_line: str | None = None,
    marks: dict | None = None,
    paired: bool = False,
) -> str:
    """report.md: setup, tuning results, the test-set tables, the ablation and the verdict.

    ``budget_line`` replaces the fixed-trial budget's line; ``marks`` ((kind, robust) ->
    ``protocol.convergence``) marks the unfinished searches and leaves them out of the
    verdict's ranking; ``paired`` adds the Wilcoxon tests between the kinds."""
    trials, robust_trials, batch = sizes
    late = _late(marks or {})
    f = proto.facts
    tab = table(rows)
    names = [c.name for c in cases]
    lines = [f"# Fair study: {proto.label}", ""]
    lines += [
        f"- Arm: `{proto.label}`, {f.n} joints driven; moving mass {f.mass:.4g} kg; "
        "identification experiment b = T D⁻¹ᵢᵢ = " + ", ".join(f"{x:.3g}" for x in f.b) + ".",
        budget_line
        or (
            f"- Budget `{budget}`: {trials} trials per kind on the nominal plant, {robust_trials} "
            f"robust trials per kind (each on the {len(proto.training())} training plants); "
            f"CMA-ES, seed {seed}, batches of {batch}. Objective: the mean over the plants of "
            f"log10 of the worst joint's RMS error over {proto.window}."
        ),
        "- Search dimensions: "
        + ", ".join(f"{kind_name(k)} {proto.dimensions(k)}" for k, _ in studies if not _)
        + ".",
        "- Training plants: " + "; ".join(proto.training()) + ".",
        f"- Test set ({len(cases)} cases, seen by neither tuning): " + "; ".join(names) + ".",
        "- Wall times: `timings.json` (kept out of this file, so that a rerun repeats it).",
        "- Versions (the figures are bit-exact for these only): "
        + ", ".join(f"{k} {v}" for k, v in versions().items())
        + ".",
    ]
    for kind, why in skipped.items():
        lines.append(f"- {kind_name(kind)} is left out: {why}.")
    lines += [
        "",
        "## Tuning",
        "",
        "| controller | nominal tuning (mrad) | robust tuning (mrad) |",
        "|---|---|---|",
    ]
    for kind in dict.fromkeys(k for k, _ in studies):
        nom, rob = studies[kind, False].best_value, studies[kind, True].best_value
        lines.append(
            f"| {kind_name(kind)} | {_fmt(10**nom * 1e3)}{_mark(late, kind, 'nominal')} | "
            f"{_fmt(10**rob * 1e3)}{_mark(late, kind, 'robust')} |"
        )
    lines += [
        "",
        "(geometric mean over the plants of the worst joint's RMS error over "
        f"{proto.window}: 10^objective)",
        "",
    ]
    for tag in ("robust", "nominal"):
        group = [e for e in entries if e.tuning in (tag, "start")]
        lines += [
            f"## Test set, {tag} tunings",
            "",
            f"Worst joint's RMS error over {proto.window}, mrad (median over seeds); **D**: "
            "diverged.",
            "",
            "| case | " + " | ".join(e.name + _mark(late, e.kind, e.tuning) for e in group) + " |",
            "|---|" + "---|" * len(group),
        ]
        for case in names:
            cells = [tab[e.name, case] for e in group]
            finite = [c for c in cells[1:] if math.isfinite(c)]
            best = min(finite) if finite else None
            lines.append(
                f"| {case} | "
                + " | ".join(
                    (f"**{_fmt(c)}**" if c == best and i > 0 else _fmt(c))
                    for i, c in enumerate(cells)
                )
                + " |"
            )
        meds = [_median([tab[e.name, c] for c in names]) for e in group]
        lines.append("| *median over the cases* | " + " | ".join(_fmt(m) for m in meds) + " |")
        lines.append("")
    lines += [f"![worst joint's RMS error per case]({figure})", ""]
    if ablation:
        lines += ["## What limits the neural controller", ""]
        lines += ablation_table(ablation).splitlines() + [""]
    if paired:
        lines += paired_section(entries, [tab], names)
    lines += ["## Verdict", ""] + verdict(proto, entries, tab, names, ablation, late) + [""]
    if paired:
        lines[-1:-1] = paired_verdict(entries, [tab], names, late)
    return "\n".join(lines)


def _late(marks: dict) -> dict[tuple[str, str], float]:
    """(kind, tuning) -> the factor its last quarter gained, for each unfinished search."""
    return {
        (kind, "robust" if robust else "nominal"): 10 ** c.get("gain", math.inf)
        for (kind, robust), c in marks.items()
        if not c.get("trials") or not c["plateau"]
    }


def _mark(late: dict, kind: str, tuning: str) -> str:
    return " *unfinished*" if (kind, tuning) in late else ""


def left_out(name: str, gain: float) -> str:
    """The verdict's words for an unfinished search."""
    why = (
        f"its last quarter gained a factor {gain:.3g}" if math.isfinite(gain) else "no trial ended"
    )
    return f"{name}: unfinished ({why}), left out of the ranking"


def verdict(proto, entries, tab, names, ablation, late=None) -> list[str]:
    """Plain sentences generated from the numbers; a search of ``late`` (unfinished) is left
    out of the ranking, and said to be."""
    out = []
    late = late or {}
    neural = {e.tuning: e.name for e in entries if e.kind == "inverse_optimal"}
    for tag in ("nominal", "robust"):
        if tag not in neural:
            continue
        mine = neural[tag]
        gone = [e for e in entries if e.tuning == tag and (e.kind, tag) in late]
        if gone:
            out.append(
                f"- **{tag.capitalize()} tunings, unfinished searches.** "
                + "; ".join(left_out(e.name, late[e.kind, tag]) for e in gone)
                + "."
            )
        if ("inverse_optimal", tag) in late:
            continue  # no ranking on a search that has not ended
        others = [
            e
            for e in entries
            if e.tuning == tag and e.kind != "inverse_optimal" and (e.kind, tag) not in late
        ]
        if gone and not others:  # every rival unfinished: nothing to rank against
            med = _median([tab[mine, c] for c in names])
            out.append(
                f"- **{tag.capitalize()} tunings.** The neural controller's median worst-joint "
                f"error over the {len(names)} test cases is {_fmt(med)} mrad; no other {tag} "
                "search has finished, so there is no ranking."
            )
            continue
        wins = [c for c in names if all(tab[mine, c] < tab[o.name, c] for o in others)]
        div = [c for c in names if not math.isfinite(tab[mine, c])]
        med = _median([tab[mine, c] for c in names])
        s = (
            f"- **{tag.capitalize()} tunings.** The neural controller's median worst-joint "
            f"error over the {len(names)} test cases is {_fmt(med)} mrad"
        )
        parts = []
        for o in others:
            om = _median([tab[o.name, c] for c in names])
            beat = [c for c in names if tab[mine, c] < tab[o.name, c]]
            ratio = (om / med) if med > 0 and math.isfinite(om) and math.isfinite(med) else None
            rel = (
                f"{ratio:.3g} times its"
                if ratio is not None and ratio >= 1
                else f"1/{1 / ratio:.3g} of its"
                if ratio
                else "against its"
            )
            parts.append(
                f"{o.name} {_fmt(om)} ({rel}; the neural one is better in "
                f"{len(beat)} of {len(names)} cases)"
            )
        s += ("; " + "; ".join(parts)) if parts else ""
        s += (
            f". It is the best of the {tag} controllers in {len(wins)} case"
            f"{'s' if len(wins) != 1 else ''}"
            + (f" ({', '.join(wins)})" if wins else "")
            + (
                f" and diverged in {len(div)} ({', '.join(div)})."
                if div
                else " and never diverged."
            )
        )
        pid = next((o for o in others if o.kind == "pid"), None)
        if pid is not None:
            pm = _median([tab[pid.name, c] for c in names])
            s += (
                " On the median of the test set it "
                + ("beats" if med < pm else "does not beat")
                + f" the {tag} PID ({_fmt(med)} against {_fmt(pm)} mrad)."
            )
            beat = [c for c in names if tab[mine, c] < tab[pid.name, c]]
            lost = [c for c in names if c not in beat]
            for verb, group in (("beats", beat), ("loses to", lost)):
                if group:
                    pairs = [
                        f"{c} ({_fmt(tab[mine, c])} against {_fmt(tab[pid.name, c])})"
                        for c in group
                    ]
                    s += f" It {verb} that PID on {', '.join(pairs)}."
        out.append(s)
    if ablation:
        a = {r["variant"]: r for r in ablation}
        won, swap = a["the nominal winner"], a["its law, the start's identifier"]
        other = a["the start's law, its identifier"]
        if won["worst_rms_mrad"] is not None:
            s = (
                f"- **What limits it.** On the nominal plant the winner tracks at "
                f"{_fmt(won['worst_rms_mrad'])} mrad with an identification error of "
                f"{_fmt(won['worst_identification_mrad'])} mrad. With the starting design's "
                f"identifier its law tracks at {_fmt(swap['worst_rms_mrad'])} mrad "
                f"(identification {_fmt(swap['worst_identification_mrad'])} mrad); the "
                f"starting design's law with the winner's identifier tracks at "
                f"{_fmt(other['worst_rms_mrad'])} mrad."
            )
            worse_id = _ratio(swap["worst_rms_mrad"], won["worst_rms_mrad"])
            worse_law = _ratio(other["worst_rms_mrad"], won["worst_rms_mrad"])
            if worse_id >= worse_law:
                s += (
                    f" The starting design's identifier costs the winner more ({worse_id:.3g} "
                    f"times its error) than its law does ({worse_law:.3g} times)."
                )
            else:
                s += (
                    f" The starting design's law costs the winner more ({worse_law:.3g} times "
                    f"its error) than its identifier does ({worse_id:.3g} times)."
                )
            track, ident = won["worst_rms_mrad"], won["worst_identification_mrad"]
            if ident:
                ratio = track / ident
                close = ratio <= IDENTIFICATION_BOUND
                s += (
                    f" The winner's tracking error is {ratio:.3g} times its identification "
                    "error: "
                    + ("identification sets most of it." if close else "the law adds most of it.")
                )
            out.append(s)
    return out


def _ratio(a, b) -> float:
    if a is None:
        return math.inf
    return a / b if b else math.inf


def figure(
    path: Path, rows: list[dict], entries: list, cases: list, label: str, window: str
) -> Path:
    """The worst joint's RMS error over ``window`` per case, one line per controller (log
    scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tab = table(rows)
    names = [c.name for c in cases]
    fig, ax = plt.subplots(figsize=(max(8.0, 0.7 * len(names)), 4.8))
    top = max((v for v in tab.values() if math.isfinite(v)), default=1.0) * 3
    for i, e in enumerate(entries):
        ys = [tab[e.name, c] for c in names]
        style = "-" if e.tuning == "robust" else (":" if e.tuning == "nominal" else "--")
        color = f"C{(i + 1) // 2 if e.tuning != 'start' else 9}"
        ax.plot(
            range(len(names)),
            [y if math.isfinite(y) else math.nan for y in ys],
            style,
            marker="o",
            ms=3,
            color=color,
            label=e.name,
        )
        bad = [k for k, y in enumerate(ys) if not math.isfinite(y)]
        ax.plot(bad, [top] * len(bad), "x", color=color, ms=8)
    ax.set_yscale("log")
    ax.set_ylabel(f"worst joint's RMS error over {window} (mrad)")
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels(names, rotation=30, ha="right", fontsize=7)
    ax.grid(alpha=0.3)
    ax.set_title(
        f"{label}: solid robust, dotted nominal tunings; x at the top: diverged", fontsize=9
    )
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata={"Software": None})
    plt.close(fig)
    return path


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
