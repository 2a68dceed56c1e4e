"""The ``ioc-mujoco`` command: run, replay, plot, sweep, table, check, tune, study, margins,
bench and verify.

Exit codes: 0 success; 2 bad input (one line on stderr; ``--debug`` shows the traceback);
3 the run diverged; 130 interrupted by SIGINT, 143 by SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time
from pathlib import Path

from .errors import UserError

EXIT_OK, EXIT_USAGE, EXIT_DIVERGED = 0, 2, 3
EXIT_SIGINT, EXIT_SIGTERM = 130, 143


DESCRIPTION = (
    "ioc-mujoco: discrete-time inverse optimal neural control of MuJoCo arms, with baselines, "
    "logs (MCAP, Rerun), sweeps and gain searches."
)
EPILOG = (
    "Exit codes: 0 success; 2 bad input (one line on stderr; --debug for the traceback); "
    "3 the run diverged (check: predicted unstable; 4 unknown); 130 interrupted (SIGINT), "
    "143 (SIGTERM). "
    "'ioc-mujoco COMMAND --help' describes each command."
)


class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """Defaults shown where there is one to show (not None, not an off switch) and the help
    does not already say it."""

    def _get_help_string(self, action) -> str:
        text = action.help or ""
        off = action.default is None or action.default is False  # 0 is a default to show
        if off or action.default == argparse.SUPPRESS or "default" in text:
            return text
        if isinstance(action.default, list):  # as it is typed: words, not a Python list
            return f"{text} (default: {' '.join(map(str, action.default))})"
        return super()._get_help_string(action)


class _RawHelp(_Help, argparse.RawDescriptionHelpFormatter):
    """_Help, with the epilog's lines kept as written (tune's table of search dimensions)."""


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _Help)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # one line, exit 2, as for every other bad input
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _int_in(low: int, high: int | None = None, what: str = "a whole number"):
    """An argparse type: an integer in [low, high]; anything else is the parser's one-line
    error (exit 2), before any work, not a traceback from deep inside."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < low or (high is not None and value > high):
            bound = f">= {low}" if high is None else f"from {low} to {high}"
            raise argparse.ArgumentTypeError(f"must be {what} {bound}, not {text!r}")
        return value

    parse.__name__ = "count"  # argparse names the type in some of its messages
    return parse


COUNT = _int_in(1)  # processes, trials, a batch: a non-positive count means nothing
SEED = _int_in(0, 2**32 - 1, "a seed")  # what numpy's and Optuna's generators take
PORT = _int_in(1, 65535, "a TCP port")


class _Version(argparse.Action):
    """--version: one line, unwrapped, read only when asked for."""

    def __call__(self, parser, namespace, values, option_string=None):
        print(version_line())
        parser.exit(EXIT_OK)


def version_line() -> str:
    """This package's version and those of the packages its figures depend on."""
    from importlib.metadata import PackageNotFoundError, version

    from .resources import version as own

    parts = []
    for dist in ("mujoco", "numpy", "rerun-sdk", "mcap"):
        try:
            parts.append(f"{dist} {version(dist)}")
        except PackageNotFoundError:
            parts.append(f"{dist} missing")
    return f"ioc-mujoco {own()} ({', '.join(parts)}; Python {sys.version.split()[0]})"


def _progress(total: int):
    """A progress observer for a terminal; prints to stderr between blocks of steps."""
    start = time.perf_counter()

    def show(block) -> None:
        hi = block.hi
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
    from .run.metrics import json_safe

    s = json_safe(summary)
    lines = [
        ("scenario", f"{s['scenario']} ({s['plant']} plant, {s['controller']})"),
        ("steps", f"{s['steps']} ({s['duration_s']:.3f} s simulated)"),
        window_line(s),
        ("max |error| in window (rad)", _fmt(s["max_abs_error_rad"])),
        ("max |torque| (N m)", _fmt(s["max_abs_torque_nm"])),
        ("RMS identification error (rad)", _fmt(s["rms_identification_error"])),
        ("steps where (10) fails, l < 0", _fmt(s["passivity_violations"])),
        (
            "stability radius (< 1: stable)",
            _fmt(s["stability_radius"])
            + ("" if all(h is not False for h in s["stability_condition_holds"]) else "  VIOLATED"),
        ),
        ("settling time to 1 mrad (s)", _fmt(s["settling_time_s"])),
        ("diverged", "no" if not s["diverged"] else f"yes, at step {s['diverged_at_step']}"),
        (
            "wall time (s)",
            f"{s['wall_time_s']:.3f}  (real-time factor {s['real_time_factor']:.1f})",
        ),
    ]
    if s.get("torque_unlimited"):
        lines.append(("torque unlimited (no force limit)", ", ".join(s["torque_unlimited"])))
    if "contacts" in s:
        pairs = [f"{c['geoms'][0]} | {c['geoms'][1]}: {c['steps']}" for c in s["contacts"]]
        more = f"; and {len(pairs) - 6} more pairs (summary.json)" if len(pairs) > 6 else ""
        lines.append(("steps in contact, per geom pair", "; ".join(pairs[:6]) + more or "none"))
    if s["interrupted"]:
        lines.append(("interrupted", "yes: the logs hold the steps done"))
    if out is not None:
        lines.append(("output", str(out)))
    width = max(len(k) for k, _ in lines)
    for key, value in lines:
        print(f"  {key:<{width}}  {value}")


def window_line(s: dict) -> tuple[str, str]:
    """The RMS error's line: its window, cut where a run diverged or was interrupted."""
    w0, w1 = s["rms_error_window_s"]
    why = "diverged" if s["diverged"] else ("was interrupted" if s["interrupted"] else None)
    if why is None:
        return f"RMS error [{w0:g}, {w1:g}] s (rad)", _fmt(s["rms_error_rad"])
    end = s["duration_s"]
    if end <= w0:
        return (
            f"RMS error from {w0:g} s (rad)",
            f"none: the run {why} at t = {end:g} s, before the window",
        )
    cut = f"(window cut: the run {why} at t = {end:g} s)"
    return f"RMS error [{w0:g}, {end:g}] s (rad)", f"{_fmt(s['rms_error_rad'])}  {cut}"


class _Signals:
    """SIGINT/SIGTERM set the loop's stop flag; the run ends at the next step, files intact.

    A second signal while the run winds down raises KeyboardInterrupt (a hard stop).
    """

    def __init__(self, flag):
        self.flag, self.code, self._old = flag, None, {}

    def _handle(self, signum, frame):
        if self.flag.set:
            raise KeyboardInterrupt
        self.flag.set = True
        self.code = EXIT_SIGINT if signum == signal.SIGINT else EXIT_SIGTERM

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)


def cmd_run(args) -> int:
    from . import api
    from .run.engine import StopFlag

    notes: list[str] = []
    if args.bandwidth is not None and args.model is None:
        raise UserError("--bandwidth: only with --model (it sets the derived gains' design)")
    scenario = api.resolve(
        args.scenario, args.duration, args.seed, args.set, args.model, notes, args.bandwidth
    )
    out = Path(args.out) if args.out else None
    if out is None:  # a new folder, even for two runs started in the same second
        from .logs.outdir import fresh

        out = fresh(Path("runs") / f"{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}")
    mcap, rrd = not args.no_mcap, not args.no_rrd
    sizes = api.log_sizes(scenario, mcap, rrd, args.mcap_rate, args.rrd_rate)
    api.check_disk(scenario, out, mcap, rrd, args.mcap_rate, args.rrd_rate)
    if sum(sizes.values()) > 100e6:
        print(
            f"ioc-mujoco: note: logs of about {sizes['mcap'] / 1e6:,.0f} MB (MCAP) and "
            f"{sizes['rrd'] / 1e6:,.0f} MB (.rrd) expected",
            file=sys.stderr,
        )
    from .plants import make_plant

    plant = make_plant(scenario)
    for note in notes + list(getattr(plant, "notes", [])):
        print(f"ioc-mujoco: note: {note}", file=sys.stderr)
    lay = plant.layout
    if lay.passive_joints or lay.passive_actuators:
        joints = ", ".join(f"{j} ({why})" for j, why in lay.left_out) or "none"
        acts = (
            ", ".join(
                f"{a} at {c:g}"
                for a, c in zip(lay.passive_actuators, lay.passive_ctrl, strict=True)
            )
            or "none"
        )
        print(
            f"ioc-mujoco: note: left to the physics: joints {joints}; actuators (ctrl) {acts}",
            file=sys.stderr,
        )
    from .verdict import verdict

    flag = StopFlag()
    with _Signals(flag) as signals:  # Ctrl-C and SIGTERM stop the verdict's start run too
        try:
            judged = verdict(scenario, stop=flag)  # a warning if unstable, a note if unknown
        except KeyboardInterrupt:
            print("ioc-mujoco: interrupted before the run began; nothing written", file=sys.stderr)
            return signals.code or EXIT_SIGINT
        if judged.verdict == "unstable":
            print(
                f"ioc-mujoco: warning: predicted unstable: {judged.reason} (ioc-mujoco check)",
                file=sys.stderr,
            )
        elif judged.verdict == "unknown" and judged.covered:
            print(
                f"ioc-mujoco: note: stability unknown: {judged.reason} (ioc-mujoco check)",
                file=sys.stderr,
            )
        from .run.metrics import evaluation_window

        start, end, clipped = evaluation_window(scenario)
        if clipped:
            w0, w1 = scenario.evaluation.window
            print(
                f"ioc-mujoco: note: the evaluation window [{w0:g}, {w1:g}] s does not fit the "
                f"{scenario.duration:g} s run; errors are taken over [{start:g}, {end:g}] s",
                file=sys.stderr,
            )
        observers = (_progress(scenario.steps),) if sys.stderr.isatty() else ()
        try:
            result = api.simulate(
                scenario,
                out=out,
                observers=observers,
                mcap=mcap,
                rrd=rrd,
                spawn=args.viewer_port if args.spawn else False,
                connect=args.connect,
                stop=flag,
                engine=args.engine,
                keep="none",  # the CLI keeps no per-step arrays: the logs hold them
                mcap_rate=args.mcap_rate,
                rrd_rate=args.rrd_rate,
                overwrite=args.overwrite,
                verdict=judged,  # computed once: the summary records this one
            )
        except KeyboardInterrupt as exc:
            if not str(exc):
                raise
            # a stopped --overwrite: the folder keeps its old run, and the message says so
            print(f"ioc-mujoco: interrupted; {exc}", file=sys.stderr)
            return signals.code or EXIT_SIGINT
    print_summary(result.summary, out)
    from .logs.contacts import contact_note

    touched = contact_note(result.summary)
    if touched:
        print(f"ioc-mujoco: note: {touched}", file=sys.stderr)
    if result.interrupted:
        print("ioc-mujoco: interrupted; logs kept up to the last step", file=sys.stderr)
        return signals.code or EXIT_SIGINT
    if result.summary["diverged"]:
        print(
            f"ioc-mujoco: run diverged at step {result.diverged_at}; logs kept up to it",
            file=sys.stderr,
        )
        return EXIT_DIVERGED
    return EXIT_OK


def _warn_recovered(log, states: int, last_step: int) -> None:
    if log.recovered:
        print(
            f"ioc-mujoco: warning: {log.path}: {log.problem}; recovered "
            f"{states} states, up to step {last_step}",
            file=sys.stderr,
        )


def _warn_digest(path: Path) -> None:
    """One line if the file differs from the digest recorded beside it; the command goes on
    (a damaged log may still be partly readable, and its reader says what it recovers)."""
    from .logs.digests import mismatch

    if not path.is_file():
        return  # the reader's own error names it
    problem = mismatch(path)
    if problem:
        print(
            f"ioc-mujoco: warning: {path}: not the file its run wrote ({problem}); "
            f"going on (ioc-mujoco verify {path.parent})",
            file=sys.stderr,
        )


def cmd_replay(args) -> int:
    from .logs.outdir import guard_file
    from .tools.replay import replay

    path = Path(args.log)
    _warn_digest(path)
    rrd = Path(args.rrd) if args.rrd else None
    if rrd is None and not args.spawn and not args.connect:
        rrd = path.with_name(path.stem + "-replay.rrd")
    if rrd is not None:  # never over the log, nor into another run's folder unasked
        guard_file(rrd, [path], args.overwrite)
    spawn = args.viewer_port if args.spawn else False
    done, seconds = replay(path, rrd=rrd, spawn=spawn, connect=args.connect)
    _warn_recovered(done, done.states, done.last_step)
    where = f" -> {rrd}" if rrd else ""
    print(f"replayed {done.states} states of {path} in {seconds:.2f} s{where}")
    return EXIT_OK


def cmd_plot(args) -> int:
    from .logs.mcap_read import read_log_thinned, require_topics
    from .logs.outdir import guard_file
    from .tools.plot import check_format, plot_log

    path = Path(args.log)
    out = Path(args.output) if args.output else path.with_suffix(".png")
    guard_file(out, [path], args.overwrite)  # before the log is read: refused at once
    check_format(out)
    _warn_digest(path)
    log = require_topics(
        read_log_thinned(path)
    )  # a figure needs no more than 200,000 states of a long run
    _warn_recovered(log, len(log.steps), int(log.steps[-1]))
    out = plot_log(log, out)
    print(f"wrote {out}")
    return EXIT_OK


def cmd_sweep(args) -> int:
    from .tools.sweep import main_sweep

    return main_sweep(args)


def cmd_table(args) -> int:
    from .tools.sweep import main_table

    return main_table(args)


def cmd_check(args) -> int:
    if args.fields:  # the page docs/reference/scenario.md
        from .scenario.field_docs import markdown

        print(markdown(), end="")
        return 0
    from . import api
    from .plants import make_plant
    from .verdict import format_verdict, verdict

    scenario, measured, held = args.scenario, None, None
    if args.log:
        scenario, measured, held = _logged_run(Path(args.log), args.scenario)
    s = api.resolve(scenario or "default", overrides=args.set, model=args.model)
    judged = verdict(s, nominal_arm=args.nominal)
    names = make_plant(s).joint_names
    print(format_verdict(s, judged, names, measured))
    if held is not None:  # what the log's window spent at the torque limits
        print(
            "  measured: commands at the torque limit in "
            + ", ".join(f"{j} {100 * h:.3g} %" for j, h in zip(names, held, strict=True))
            + " of the window's periods"
        )
    return judged.exit_code


def _logged_run(folder: Path, scenario: str | None) -> tuple[str, list, list | None]:
    """``check --log``: the run's scenario (its run.mcap, unless one is named), its measured
    RMS errors and its share of commands at the torque limits (its summary.json; None where
    the summary predates that field)."""
    summary = folder / "summary.json"
    if not summary.is_file():
        raise UserError(f"check --log: {folder} holds no summary.json (not a run's folder)")
    try:
        got = json.loads(summary.read_text(encoding="utf-8"))
        rms, held = got["rms_error_rad"], got.get("torque_at_limit_share")
    except (ValueError, KeyError, UnicodeDecodeError) as exc:
        raise UserError(f"check --log: {summary} is not a run's summary ({exc})") from None
    if scenario is None:
        log = folder / "run.mcap"
        if not log.is_file():
            raise UserError(f"check --log: {folder} has no run.mcap; name the scenario")
        scenario = str(log)
    number = lambda v: math.nan if v is None else float(v)  # noqa: E731 - JSON null: NaN
    return scenario, [number(v) for v in rms], None if held is None else [number(v) for v in held]


def cmd_margins(args) -> int:
    from .tools.margins import main_margins

    if not (args.duration > 0 and args.factor > 1):
        raise UserError("margins: --duration must be > 0 and --factor > 1")
    return main_margins(args)


def cmd_bench(args) -> int:
    from .tools.bench import main_bench

    if args.repeats < 1 or args.batch < 0 or args.batch_repeats < 1:
        raise UserError("bench: --repeats and --batch-repeats must be >= 1, --batch >= 0")
    return main_bench(args)


def cmd_tune(args) -> int:
    from .tools.tuning import main_tune

    robust = args.robust_trials
    return main_tune(
        args.trials,
        robust,
        args.seed,
        args.kinds,
        args.tunings,
        args.batch,
        args.sampler,
        args.write,
        model=args.model,
        scenario=args.scenario,
        sets=args.set or (),
        out=args.out,
        resume=args.resume,
        overwrite=args.overwrite,
        executor=args.executor,
        workers=args.workers,
        per_joint=args.per_joint,
        bandwidth=args.bandwidth,
    )


def cmd_verify(args) -> int:
    from .tools.verify import main_verify

    return main_verify(args)


def cmd_study(args) -> int:
    from .tools.study import main_study

    return main_study(args)


def _arm_args(p: argparse.ArgumentParser) -> None:
    """The options tune and study share: the arm, the base, the search's execution."""
    p.add_argument("--model", metavar="ARM.xml", help="any MuJoCo arm (default: the Pelican)")
    p.add_argument(
        "--bandwidth",
        type=float,
        metavar="RAD_S",
        help="with --model: derive.py's bandwidth design at RAD_S",
    )
    p.add_argument("--scenario", help="base scenario (default: default)")
    _set_arg(p)
    _chain_arg(p)
    p.add_argument("--seed", type=SEED, default=0, help="the searches' seed")
    p.add_argument("--executor", default="local", help="local | dask | dask://HOST:PORT")
    p.add_argument("--workers", type=COUNT, help="threads or processes (default: one per core)")
    again = p.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true", help="go on with the search in --out")
    again.add_argument("--overwrite", action="store_true", help="start again in --out")


def _set_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set",
        action="append",
        metavar="PATH=VALUE",
        help="override a scenario field by its dotted path; repeat it for more",
    )


def _chain_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--chain",
        metavar="NAME",
        help="the sensors and actuators between the arm and the controller: a shipped chain "
        "(ideal, lab, hobby_servo) or a chain file (docs/guide/chain.md); --set chain.FIELD=... "
        "changes one of its fields",
    )


def _viewer_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--spawn",
        action="store_true",
        help="open a Rerun viewer on this machine (or use the one already on "
        "--viewer-port) and stream to it",
    )
    p.add_argument(
        "--viewer-port",
        type=PORT,
        default=9876,
        metavar="PORT",
        help="the port of the viewer --spawn opens",
    )
    p.add_argument(
        "--connect",
        metavar="URL",
        help="stream to the Rerun viewer at URL (rerun+http://HOST:PORT/proxy, "
        "HOST:PORT or PORT); one that does not answer within 2 s is a "
        "warning, and the files are written all the same",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ioc-mujoco", description=DESCRIPTION, epilog=EPILOG)
    parser.add_argument(
        "--debug", action="store_true", help="show tracebacks on errors (here or after the command)"
    )
    parser.add_argument(
        "--version",
        action=_Version,
        nargs=0,
        help="print the versions of ioc-mujoco, MuJoCo, NumPy, Rerun and MCAP, and exit",
    )
    sub = parser.add_subparsers(
        dest="command", required=True, parser_class=_Parser, title="commands", metavar="COMMAND"
    )

    run = sub.add_parser(
        "run",
        help="run one scenario in closed loop",
        description="Run one scenario in closed loop (the arm, the identifier, "
        "the controller) and write DIR/run.mcap, DIR/run.rrd and "
        "DIR/summary.json; prints the summary.",
    )
    run.add_argument(
        "--scenario",
        default="default",
        help="shipped name, TOML path, or a run's MCAP log (its scenario)",
    )
    run.add_argument(
        "--model",
        metavar="ARM.xml",
        help="any MuJoCo arm: derive its scenario (--scenario: the base)",
    )
    run.add_argument(
        "--bandwidth",
        type=float,
        metavar="RAD_S",
        help="with --model: the design bandwidth of the gains (default: 20 rad/s)",
    )
    run.add_argument(
        "--duration", type=float, metavar="S", help="seconds simulated (default: the scenario's)"
    )
    run.add_argument(
        "--out", metavar="DIR", help="output folder (default: runs/<scenario>-<timestamp>)"
    )
    run.add_argument("--seed", type=int, metavar="N", help="random seed (default: the scenario's)")
    _set_arg(run)
    _chain_arg(run)
    run.add_argument(
        "--engine",
        choices=("auto", "c", "python"),
        default="auto",
        help="c: the C engine; python: the Python reference engine; auto: the "
        "compiled one where it applies",
    )
    run.add_argument("--no-mcap", action="store_true", help="do not write DIR/run.mcap")
    run.add_argument("--no-rrd", action="store_true", help="do not write DIR/run.rrd")
    run.add_argument(
        "--overwrite", action="store_true", help="replace the run in --out (old files removed)"
    )
    run.add_argument(
        "--mcap-rate",
        type=float,
        metavar="HZ",
        help="keep one step in 1/(HZ T) in the MCAP log (default: every step)",
    )
    run.add_argument(
        "--rrd-rate",
        type=float,
        metavar="HZ",
        help="min/max envelopes at HZ in the .rrd (default: every step up to 600 s, 10 Hz beyond)",
    )
    _viewer_args(run)
    run.set_defaults(func=cmd_run)

    rep = sub.add_parser(
        "replay",
        help="rebuild the Rerun recording of a run from its MCAP",
        description="Rebuild the Rerun recording of a run from its MCAP log "
        "alone, as the live run drew it: into an .rrd file or a "
        "viewer.",
    )
    rep.add_argument("log", metavar="RUN.mcap", help="the run's MCAP log")
    rep.add_argument(
        "--rrd",
        metavar="OUT.rrd",
        help="write here (default: RUN-replay.rrd, unless a viewer is asked for)",
    )
    rep.add_argument(
        "--overwrite",
        action="store_true",
        help="write OUT.rrd into another run's folder, or over its run's own files (never over "
        "the log itself)",
    )
    _viewer_args(rep)
    rep.set_defaults(func=cmd_replay)

    plot = sub.add_parser(
        "plot",
        help="draw the paper's Fig. 1 and Fig. 2 from an MCAP log",
        description="Draw the paper's Fig. 1 (tracking, per joint) and "
        "Fig. 2 (torques) from a run's MCAP log into a PNG.",
    )
    plot.add_argument("log", metavar="RUN.mcap", help="the run's MCAP log")
    plot.add_argument("-o", "--output", metavar="FIG.png", help="the figure (default: RUN.png)")
    plot.add_argument(
        "--overwrite",
        action="store_true",
        help="write FIG into another run's folder, or over its run's own files (never over the "
        "log itself)",
    )
    plot.set_defaults(func=cmd_plot)

    sw = sub.add_parser(
        "sweep",
        help="many runs: scenario fields x controllers x seeds",
        description="Many runs from a spec (controllers x cases, a grid or "
        "random draws, x seeds), one row of results.csv each; the spec is "
        "checked field by field before any run, and a sweep run again "
        "skips the runs it has.",
    )
    sw.add_argument("spec", metavar="SPEC.toml", help="the sweep's spec")
    sw.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="output folder (results.csv, timings.csv, results.png)",
    )
    sw.add_argument(
        "--executor",
        default="local",
        help="local (processes on this machine), dask (a local Dask cluster) or "
        "dask://HOST:PORT (a running scheduler)",
    )
    sw.add_argument(
        "--workers", type=COUNT, metavar="N", help="processes or threads (default: one per core)"
    )
    sw.add_argument("--logs", action="store_true", help="keep every run's logs in DIR/runs/")
    again = sw.add_mutually_exclusive_group()
    again.add_argument(
        "--resume", action="store_true", help="go on with the sweep in --out (runs done skipped)"
    )
    again.add_argument(
        "--overwrite", action="store_true", help="replace the sweep in --out (old files removed)"
    )
    sw.set_defaults(func=cmd_sweep)

    tab = sub.add_parser(
        "table",
        help="Markdown tables and a figure of a sweep's results.csv",
        description="Markdown tables of a sweep's results.csv: by default one row per case and "
        "controller (each joint's RMS error, median over seeds with their range, the largest "
        "torques, how many runs diverged).",
    )
    tab.add_argument("results", metavar="RESULTS.csv", help="a sweep's DIR/results.csv")
    pick = tab.add_mutually_exclusive_group()
    pick.add_argument(
        "--startup",
        action="store_true",
        help="instead: settling time to 1 mrad and peak torque in the cases named nominal*",
    )
    pick.add_argument(
        "--matrix",
        metavar="NAME_PART",
        help="instead: cases x the controllers whose name contains NAME_PART, RMS per joint",
    )
    tab.add_argument(
        "--figure", metavar="FIG.png", help="also draw each joint's errors per case (log scale)"
    )
    tab.add_argument(
        "--overwrite",
        action="store_true",
        help="write FIG into another command's folder, or over the sweep's own results.png "
        "(never over RESULTS.csv)",
    )
    tab.set_defaults(func=cmd_table)

    chk = sub.add_parser(
        "check",
        help="predict whether a scenario's loop is stable, before running it",
        description="The stability verdict (docs/guide/stability.md): stable, unstable or unknown, "
        "with its reason, and the RMS error it predicts when stable. It judges the plant the "
        "scenario states (perturbations, payload, friction, disturbance, events, signal "
        "chain), and runs at most the run's first second.",
        epilog="exit codes: 0 stable; 3 unstable; 4 unknown (outside what the model covers, "
        "or no diagnosis for the controller kind); 2 bad input",
    )
    chk.add_argument(
        "scenario", nargs="?", default=None, help="shipped name or TOML path (default: default)"
    )
    _set_arg(chk)
    chk.add_argument("--model", metavar="ARM.xml", help="derive the scenario for this arm")
    _chain_arg(chk)
    chk.add_argument(
        "--nominal",
        action="store_true",
        help="judge the ideal nominal arm instead: no perturbation, noise, disturbance, event "
        "or chain",
    )
    chk.add_argument(
        "--log",
        metavar="DIR",
        help="a run's folder: its measured RMS errors (summary.json) beside the predicted ones; "
        "without a scenario, the run's own scenario (its run.mcap) is judged",
    )
    chk.add_argument(
        "--fields",
        action="store_true",
        help="print the reference of every scenario field (Markdown) instead, and exit",
    )
    chk.set_defaults(func=cmd_check)

    from .tools.spaces import __doc__ as spaces_doc

    dims = spaces_doc.split("Any arm, shared", 1)[1].split("\n", 1)[1]
    tune = sub.add_parser(
        "tune",
        help="fair gain searches for every controller (Optuna)",
        formatter_class=_RawHelp,
        description="Fair gain searches (CMA-ES, seeded, resumable) on the Pelican or any arm.",
        epilog="search dimensions on any arm (shared; +per joint with --per-joint):\n" + dims,
    )
    _arm_args(tune)
    tune.add_argument("--trials", type=COUNT, default=1000, help="trials per kind, nominal")
    tune.add_argument(
        "--robust-trials",
        type=COUNT,
        default=300,
        help="trials per kind, robust (each runs every training plant)",
    )
    tune.add_argument(
        "--sampler", choices=("cmaes", "tpe"), default="cmaes", help="Optuna's sampler"
    )
    tune.add_argument("--batch", type=COUNT, default=16, help="trials asked at once")
    tune.add_argument(
        "--kinds",
        "--kind",
        nargs="+",
        help="controller kinds, or a class: file.py:Class | module:Class (default: the five "
        "built-in kinds that the arm supports)",
    )
    tune.add_argument(
        "--tunings",
        nargs="+",
        choices=("nominal", "robust"),
        default=["nominal", "robust"],
        help="which searches",
    )
    tune.add_argument(
        "--per-joint", action="store_true", help="add one factor per joint to the shared spaces"
    )
    tune.add_argument(
        "--out",
        help="folder for the journal and the winners' scenarios (default: tunes/<arm>-<timestamp>)",
    )
    tune.add_argument(
        "--write",
        action="store_true",
        help="the Pelican: also overwrite the shipped scenarios (tuned*.toml in the package) "
        "with the winners",
    )
    tune.set_defaults(func=cmd_tune)

    st = sub.add_parser(
        "study",
        help="tune every kind both ways and run the test set: "
        "DIR/report.md, results.csv, figure, scenarios",
        description="The fair study on one arm (docs/guide/study.md): every "
        "controller kind tuned on the nominal plant and robustly with the same "
        "budget, then run on a test set neither tuning saw; the same seed "
        "gives the same files.",
    )
    _arm_args(st)
    st.add_argument(
        "--budget",
        choices=("tiny", "small", "full"),
        default="small",
        help="trials per tuning: tiny, 4 nominal and 2 robust (a test's seconds); small and "
        "full, 20 / 10 and 80 / 30 CMA-ES generations of the population of each search's "
        "dimension",
    )
    st.add_argument(
        "--seeds",
        type=int,
        default=1,
        metavar="K",
        help="K independent searches per kind (seeds --seed, --seed + 1, ...): medians, ranges "
        "and paired tests over them",
    )
    st.add_argument("--kinds", "--kind", nargs="+", help="controller kinds (default: all five)")
    st.add_argument("--out", help="output folder (default: studies_out/<arm>-<timestamp>)")
    st.set_defaults(func=cmd_study)

    mg = sub.add_parser(
        "margins",
        help="the delay, gain, encoder and drive bandwidth a controller survives",
        description="Margins of one or more scenarios (docs/guide/chain.md): the largest "
        "command delay, the interval of drive gains, the coarsest encoder and the smallest "
        "drive bandwidth that still track, each by bisection on short runs. Default: the "
        "shipped tuned scenario of each kind; with --model, each kind's derived design on "
        "that arm.",
    )
    mg.add_argument(
        "--scenario", action="append", help="shipped name or TOML path; repeat it for more"
    )
    mg.add_argument("--model", metavar="ARM.xml", help="derive each kind's scenario for this arm")
    mg.add_argument("--kinds", "--kind", nargs="+", help="with --model: the kinds (default: all)")
    _set_arg(mg)
    _chain_arg(mg)
    mg.add_argument(
        "--duration", type=float, default=10.0, metavar="S", help="each run's length (10 s)"
    )
    mg.add_argument(
        "--factor",
        type=float,
        default=10.0,
        help="tracks: the worst RMS error within FACTOR times the scenario's own (10)",
    )
    mg.set_defaults(func=cmd_margins)

    bench = sub.add_parser(
        "bench",
        help="closed loop against MuJoCo's own speed, one process",
        description="The closed loop's speed against MuJoCo's own (bare "
        "mj_step), each engine, logs on and off, side by side in one "
        "process; and a batch of arms on threads.",
    )
    bench.add_argument("--scenario", default="default", help="shipped name or TOML path")
    bench.add_argument("--duration", type=float, help="seconds per run (default: scenario's)")
    bench.add_argument("--repeats", type=int, default=5, help="repeats of each case")
    bench.add_argument("--batch", type=int, default=256, help="arms in the batched case (0: skip)")
    bench.add_argument(
        "--batch-duration",
        type=float,
        metavar="S",
        help="seconds per batched arm (default: --duration)",
    )
    bench.add_argument("--batch-repeats", type=int, default=3, help="repeats of the batched case")
    bench.add_argument("--json", action="store_true", help="print JSON instead of a table")
    bench.add_argument(
        "--vector",
        action="store_true",
        help="many arms per call instead: a batched numpy PD, the built-in PD in "
        "simulate_batch, TrackingVectorEnv, SyncVectorEnv (docs/results/vector_speed.md)",
    )
    bench.add_argument("--arms", type=int, default=64, help="arms of --vector (default 64)")
    bench.set_defaults(func=cmd_bench)

    ver = sub.add_parser(
        "verify",
        help="check a run, sweep or study folder: digests, MCAP CRCs, rerun rrd verify",
        description="Check every file of a run, sweep, study or tune folder (and of the run "
        "folders inside it) against the SHA-256 its summary.json or manifest.json records, "
        "every MCAP log by its CRCs, and every .rrd with 'rerun rrd verify' where Rerun is "
        "installed; one line per file, then a summary line.",
        epilog="exit codes: 0 every file ok; 1 a file is wrong (damaged, altered, missing or "
        "unfinished); 2 bad input (no such folder, not a folder ioc-mujoco wrote)",
    )
    ver.add_argument("dir", metavar="DIR", help="a run, sweep, study or tune folder")
    ver.set_defaults(func=cmd_verify)
    for command in sub.choices.values():  # --debug after the command too
        command.add_argument(
            "--debug",
            action="store_true",
            default=argparse.SUPPRESS,
            help="show tracebacks on errors",
        )
    return parser


# Between blocks the engine needs the GIL back from the log writer thread at once, not after
# Python's default 5 ms switch interval (a whole block of simulation): the logged run's median
# time falls 11 % (docs: performance). The command line owns its interpreter; the library
# sets no interpreter state.
SWITCH_INTERVAL_S = 0.0005


class Terminated(KeyboardInterrupt):
    """SIGTERM outside a run's own handler: stopped as Ctrl-C stops, exit 143."""


def _terminate(signum, frame):
    raise Terminated


class _Deferred:
    """A signal while the command's modules load is noted, and acted on once they have: an
    extension module interrupted in its initialization (MuJoCo's) fails with an ImportError."""

    def __init__(self):
        self.code = None

    def __call__(self, signum, frame):
        self.code = EXIT_SIGTERM if signum == signal.SIGTERM else EXIT_SIGINT


def _start(argv: list[str] | None) -> tuple[argparse.Namespace, int | None]:
    """The arguments parsed and MuJoCo, numpy and the API loaded, signals held meanwhile; the
    exit code of a signal that came then, or None."""
    deferred = _Deferred()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, deferred)
    try:
        args = build_parser().parse_args(argv)
        from . import api  # noqa: F401 - numpy, MuJoCo and the package's core with it
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, _terminate)  # until a run installs its own (_Signals)
    return args, deferred.code


def main(argv: list[str] | None = None) -> int:
    args, code = _start(argv)
    if code is not None:
        print("ioc-mujoco: interrupted", file=sys.stderr)
        return code
    if getattr(args, "chain", None):  # the chain first: --set chain.FIELD changes it
        args.set = [f"chain={json.dumps(args.chain)}", *(args.set or [])]
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    try:
        return args.func(args)
    except UserError as exc:
        if args.debug:
            raise
        print(f"ioc-mujoco: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as exc:
        if args.debug:
            raise
        # an overwrite's interruption says what its folder holds
        print("ioc-mujoco: interrupted" + (f"; {exc}" if str(exc) else ""), file=sys.stderr)
        return EXIT_SIGTERM if isinstance(exc, Terminated) else EXIT_SIGINT
    except OSError as exc:  # an output folder that cannot be written, a full disk, ...
        if args.debug:
            raise
        where = f": {exc.filename}" if exc.filename else ""
        print(f"ioc-mujoco: {exc.strerror or exc}{where}", file=sys.stderr)
        return EXIT_USAGE
