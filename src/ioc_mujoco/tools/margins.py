"""``ioc-mujoco margins``: how much of a real arm's signal chain a controller survives.

For one scenario, four margins, each by bisection over one stage of the chain on short runs
(``duration``, 10 s by default; errors over the scenario's window clipped to the run):

- **delay**: the largest command delay, in control periods, that still tracks;
- **gain**: the interval of drive gains (``chain.torque_gain``, the torque per unit of
  command on every joint) that still tracks;
- **encoder**: the coarsest encoder, in counts per joint revolution (powers of two), that still
  tracks, speeds then taken as the backward difference of the counts;
- **drive**: the smallest first-order drive bandwidth (Hz) that still tracks.

"Tracks" means: no divergence, and the worst joint's RMS error within ``FACTOR`` (10) times the
base run's, the scenario as given. Each stage is varied on top of the scenario's own chain
(``--chain``: around that chain). The bisection assumes that a run that tracks at a value also
tracks at every milder one; the tested values are in each result's ``runs``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .. import api
from ..scenario import Scenario

FACTOR = 10.0
DURATION = 10.0
MAX_DELAY = 64  # periods
GAIN_RANGE = (1e-3, 1e3)
COUNTS_RANGE = (4, 30)  # log2 of counts per joint revolution
BANDWIDTH_RANGE = (0.1, 1e5)  # Hz
STEPS = 14  # bisections of a continuous margin: a factor of about 1.001 to 1.0005 left


@dataclass
class Margins:
    name: str
    kind: str
    base_rms: float  # the worst joint's RMS error of the scenario as given (rad)
    delay: int | None = None  # periods; None: the base run does not track
    gain: tuple[float, float] | None = None
    counts: float | None = None  # counts per joint revolution
    bandwidth: float | None = None  # Hz
    runs: list = field(default_factory=list)  # (stage, value, worst RMS or None: diverged)


def _worst(s: Scenario, sets: list[str]) -> float | None:
    """The worst joint's RMS error of a run with ``sets``, or None if it diverged."""
    r = api.simulate(api.resolve(s, overrides=sets) if sets else s, keep="none")
    if r.summary["diverged"]:
        return None
    worst = max(r.summary["rms_error_rad"])
    return worst if math.isfinite(worst) else None


def measure(s: Scenario, duration: float = DURATION, factor: float = FACTOR) -> Margins:
    """The four margins of scenario ``s`` (see the module's docstring)."""
    s = api.resolve(s, duration=duration)
    base = _worst(s, [])
    m = Margins(s.name, s.control.kind, base if base is not None else math.nan)
    if base is None:
        return m
    limit = factor * base

    def tracks(stage: str, value, sets: list[str]) -> bool:
        worst = _worst(s, sets)
        m.runs.append((stage, value, worst))
        return worst is not None and worst <= limit

    def delay_ok(d: int) -> bool:
        return tracks("delay", d, [f"chain.command_delay={s.chain.command_delay + d}"])

    m.delay = _largest_int(delay_ok, MAX_DELAY)

    def gain_ok(g: float) -> bool:
        gains = [g * x for x in s.chain.torque_gain]
        return tracks("gain", g, [f"chain.torque_gain={gains}"])

    lo = _bisect_log(gain_ok, 1.0, GAIN_RANGE[0])
    hi = _bisect_log(gain_ok, 1.0, GAIN_RANGE[1])
    m.gain = (lo, hi)

    def counts_ok(e: float) -> bool:
        sets = [f"chain.encoder_counts={2.0**e}", "chain.encoder_gear=1.0"]
        if s.chain.velocity == "true":
            sets.append('chain.velocity="difference"')
        return tracks("encoder", 2**e, sets)

    e = _smallest_int(counts_ok, *COUNTS_RANGE)
    m.counts = None if e is None else float(2**e)

    def drive_ok(f: float) -> bool:
        return tracks("drive", f, [f"chain.drive_bandwidth={f}"])

    if drive_ok(BANDWIDTH_RANGE[1]):
        m.bandwidth = _bisect_log(drive_ok, BANDWIDTH_RANGE[1], BANDWIDTH_RANGE[0])
    return m


def _largest_int(ok, top: int) -> int:
    """The largest d in 0..top with ok(d) (0 and milder values assumed to pass), by doubling
    then bisection."""
    good, d = 0, 1
    while d <= top and ok(d):
        good, d = d, 2 * d
    if d > top:
        return good
    bad = d
    while bad - good > 1:
        mid = (good + bad) // 2
        good, bad = (mid, bad) if ok(mid) else (good, mid)
    return good


def _smallest_int(ok, lo: int, hi: int) -> int | None:
    """The smallest e in lo..hi with ok(e), ok assumed to hold from there up; None if hi
    fails."""
    if not ok(hi):
        return None
    if ok(lo):
        return lo
    bad, good = lo, hi
    while good - bad > 1:
        mid = (good + bad) // 2
        good, bad = (mid, bad) if ok(mid) else (good, mid)
    return good


def _bisect_log(ok, good: float, far: float) -> float:
    """How far from ``good`` (which passes) towards ``far`` ok holds, by bisection in log
    space: ``far`` itself if it passes, else the last value found to pass."""
    if ok(far):
        return far
    bad = far
    for _ in range(STEPS):
        mid = math.sqrt(good * bad)
        good, bad = (mid, bad) if ok(mid) else (good, mid)
    return good


def _fmt(x: float | None, unit: str = "") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    return f"{x:.3g}{unit}"


def table(rows: list[Margins], factor: float = FACTOR, first: str = "scenario") -> str:
    """The margins as a Markdown table, with its criterion; ``first`` heads the column of the
    rows' names."""
    lines = [
        f"| {first} | kind | base RMS (mrad) | delay (periods) | gain interval | "
        "coarsest encoder (counts/rev) | smallest drive bandwidth (Hz) |",
        "|---|---|---|---|---|---|---|",
    ]
    for m in rows:
        if m.delay is None:
            lines.append(f"| {m.name} | {m.kind} | diverges | — | — | — | — |")
            continue
        lo, hi = m.gain
        gain = f"[{_fmt(lo)}, {'≥ ' if hi >= GAIN_RANGE[1] else ''}{_fmt(hi)}]"
        delay = f"≥ {m.delay}" if m.delay >= MAX_DELAY else str(m.delay)
        counts = "none tracks" if m.counts is None else f"{m.counts:.0f}"
        bandwidth = "none tracks" if m.bandwidth is None else _fmt(m.bandwidth)
        lines.append(
            f"| {m.name} | {m.kind} | {_fmt(1e3 * m.base_rms)} | {delay} | {gain} | {counts} "
            f"| {bandwidth} |"
        )
    lines += [
        "",
        f"Tracks: no divergence and the worst joint's RMS error within {factor:g} times the "
        "scenario's own (base RMS); each stage varied alone on top of the scenario's chain, "
        "by bisection on short runs.",
    ]
    return "\n".join(lines)


TUNED = {  # the shipped tuned scenario of each kind, on the Pelican
    "inverse_optimal": "tuned",
    "pd": "tuned_pd",
    "pid": "tuned_pid",
    "computed_torque": "tuned_ct",
    "slotine_li": "tuned_sl",
}


def main_margins(args) -> int:
    """``ioc-mujoco margins``: the table of every scenario asked for, on stdout."""
    from ..control.registry import is_builtin
    from ..errors import UserError

    sets = list(args.set or [])
    scenarios = []
    if args.model is not None:
        kinds = args.kinds or [k for k in TUNED if k != "slotine_li"]
        for kind in kinds:
            if not is_builtin(kind):
                raise UserError(f"margins: --kinds: {kind!r} is not a built-in kind")
            s = api.resolve(
                args.scenario[0] if args.scenario else "default",
                model=args.model,
                overrides=[f"control.kind={kind}", *sets],
            )
            scenarios.append(s)
    else:
        names = args.scenario or [TUNED[k] for k in (args.kinds or TUNED)]
        scenarios = [api.resolve(name, overrides=sets) for name in names]
    rows = [measure(s, args.duration, args.factor) for s in scenarios]
    print(table(rows, args.factor))
    return 0
