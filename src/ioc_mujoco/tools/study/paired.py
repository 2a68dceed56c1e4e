"""The paired tests between the kinds of a study: Wilcoxon's signed-rank test (``stats``) per
pair of controllers of one tuning, on the per-case errors of each seed's winners.

A difference holds when p < ALPHA on every seed, with the same kind lower on each. The test on
the per-case median over the seeds is printed beside it, but does not decide.
"""

from __future__ import annotations

import itertools
import math
import statistics

from ...scenario.kinds import KINDS as BUILTIN
from .stats import signed_rank

ALPHA = 0.05  # the paired tests' level, two-sided
_NAMES = {k.name: k.display for k in BUILTIN}


def _name(kind: str) -> str:
    return _NAMES.get(kind, kind.rpartition(":")[2])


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
                f"{x.p:.3g} ({_name(lo.kind) if lo.name else '='})"
                for x, lo in zip(r["seeds"], r["lower"], strict=True)
            )
            m, ml = r["median"], r["median_lower"]
            lines.append(
                f"| {r['a'].name} – {r['b'].name} | {each} | {m.p:.3g} "
                f"({_name(ml.kind) if ml.name else '='}) | {'yes' if r['holds'] else 'no'} |"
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


def _other(r: dict):
    """The pair's controller with the higher errors."""
    return r["b"] if r["lower"][0] is r["a"] else r["a"]
