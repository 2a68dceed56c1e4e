"""Command line: ``ioc-mujoco run | check ...``. Thin front end over the API.

Exit codes: 0 success; 2 bad input (one line on stderr; ``--debug`` shows the traceback);
3 the run diverged; 130 interrupted by SIGINT, 143 by SIGTERM.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

from .errors import UserError

EXIT_OK, EXIT_USAGE, EXIT_DIVERGED = 0, 2, 3
EXIT_SIGINT, EXIT_SIGTERM = 130, 143


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, as for every other bad input
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _progress(total: int):
    """A progress observer for a terminal; prints to stderr between blocks of steps."""
    start = time.perf_counter()

    def show(rows, lo: int, hi: int) -> None:
        frac = hi / (total + 1)
        bar = "#" * int(30 * frac)
        rate = hi / max(time.perf_counter() - start, 1e-9)
        sys.stderr.write(f"\r[{bar:<30}] {100 * frac:5.1f}%  {rate:,.0f} steps/s ")
        if hi >= total + 1:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return show


def _fmt(values) -> str:
    if isinstance(values, list):
        return "  ".join("—" if v is None else f"{v:.4g}" for v in values)
    return (
        "—" if values is None else (f"{values:.4g}" if isinstance(values, float) else str(values))
    )


def print_summary(summary: dict, out: Path | None) -> None:
    from .metrics import json_safe

    s = json_safe(summary)
    w0, w1 = s["rms_error_window_s"]
    lines = [
        ("scenario", f"{s['scenario']} ({s['plant']} plant, {s['controller']})"),
        ("steps", f"{s['steps']} ({s['duration_s']:.3f} s simulated)"),
        (f"RMS error [{w0:g}, {w1:g}] s (rad)", _fmt(s["rms_error_rad"])),
        ("max |error| in window (rad)", _fmt(s["max_abs_error_rad"])),
        ("max |torque| (N m)", _fmt(s["max_abs_torque_nm"])),
        ("RMS identification error (rad)", _fmt(s["rms_identification_error"])),
        ("steps where (10) fails, l < 0", _fmt(s["passivity_violations"])),
        ("diverged", "no" if not s["diverged"] else f"yes, at step {s['diverged_at_step']}"),
        (
            "wall time (s)",
            f"{s['wall_time_s']:.3f}  (real-time factor {s['real_time_factor']:.1f})",
        ),
    ]
    if s["interrupted"]:
        lines.append(("interrupted", "yes: the logs hold the steps done"))
    if out is not None:
        lines.append(("output", str(out)))
    width = max(len(k) for k, _ in lines)
    for key, value in lines:
        print(f"  {key:<{width}}  {value}")


def cmd_run(args) -> int:
    from . import api

    scenario = api.resolve(args.scenario, args.duration, args.seed, args.set)
    out = Path(args.out) if args.out else None
    if out is None:
        out = Path("runs") / f"{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    observers = (_progress(scenario.steps),) if sys.stderr.isatty() else ()
    stopped: dict[str, int] = {}

    def on_term(signum, frame):
        from .loop import Stop

        stopped["code"] = EXIT_SIGTERM
        raise Stop()

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        result = api.simulate(scenario, out=out, observers=observers)
    finally:
        signal.signal(signal.SIGTERM, previous)
    print_summary(result.summary, out)
    if result.interrupted:
        return stopped.get("code", EXIT_SIGINT)
    if result.summary["diverged"]:
        print(
            f"ioc-mujoco: run diverged at step {result.diverged_at}; logs kept up to it",
            file=sys.stderr,
        )
        return EXIT_DIVERGED
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ioc-mujoco", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="run one scenario in closed loop")
    run.add_argument("--scenario", default="default", help="shipped name or TOML path")
    run.add_argument("--duration", type=float, help="seconds (default: the scenario's)")
    run.add_argument("--out", help="output folder (default: runs/<scenario>-<timestamp>)")
    run.add_argument("--seed", type=int, help="random seed (default: the scenario's)")
    run.add_argument(
        "--set", action="append", metavar="PATH=VALUE", help="override a scenario field"
    )
    run.set_defaults(func=cmd_run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except UserError as exc:
        if args.debug:
            raise
        print(f"ioc-mujoco: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        if args.debug:
            raise
        print("ioc-mujoco: interrupted", file=sys.stderr)
        return EXIT_SIGINT
