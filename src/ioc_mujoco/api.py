"""The Python API: ``simulate`` runs one scenario, with or without files."""

from __future__ import annotations

import dataclasses
import math
import threading
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import scenario as scn
from . import scenario_files
from .control.protocol import Adapter, signal_columns, user_class
from .control.registry import instantiate, is_builtin, make_controller, needs_nominal
from .errors import UserError
from .logs import outdir, rerun_log
from .logs.contacts import ContactScanner
from .logs.mcap_sink import McapSink
from .logs.worker import SinkWorker
from .plants import make_plant, nominal_model
from .run import kernel
from .run.chain import has_chain
from .run.engine import Record, StopFlag, make_engine, run_arm
from .run.inputs import StepInputs
from .run.metrics import RunningSummary, json_safe
from .run.result import ARRAY_NAMES, Keeper, Result, keep_rule
from .run.rows import RowLayout

OVERWRITE_HINT = "--overwrite (overwrite=True) replaces it"
MAX_LAG = 8  # blocks the writer thread may be behind the loop (a SIGKILL loses at most these)


def resolve(
    scenario: str | Path | dict | scn.Scenario = "default",
    duration: float | None = None,
    seed: int | None = None,
    overrides: list[str] | dict | None = None,
    model: str | Path | None = None,
    notes: list[str] | None = None,
    bandwidth: float | None = None,
) -> scn.Scenario:
    """A validated Scenario from a name, path, dict or Scenario, with the run's overrides.

    ``model`` (an MJCF path or shipped model name) derives the scenario for that arm from
    ``scenario`` as its base (``derive``; ``bandwidth``: its design's w in rad/s, None for
    the default design); its
    one-line notes are appended to ``notes``.
    """
    if model is not None:
        from .derive import derive

        if isinstance(scenario, scn.Scenario):
            base = scenario.to_dict()
        elif isinstance(scenario, dict):
            base = scenario_files.load(scenario).to_dict()
        else:
            base = scenario_files.read(scenario)[0]
        pairs = scenario_files.parse_overrides(overrides, "--set")
        if duration is not None:  # the references are checked over the run's whole length
            base = {**base, "duration": float(duration)}
        data, said = derive(base, model, pairs, bandwidth)
        if notes is not None:
            notes.extend(said)
        s = scn.build(data, f"--model {Path(str(model)).name}")
    elif isinstance(scenario, scn.Scenario):
        s = scenario_files.load(scenario.to_dict(), overrides) if overrides else scenario
    else:
        s = scenario_files.load(scenario, overrides)
    changes = {}
    if duration is not None:
        changes["duration"] = float(duration)
    if seed is not None:
        changes["seed"] = int(seed)
    return scn.with_changes(s, **changes) if changes else s


@dataclass(frozen=True)
class LogOptions:
    """Where and how a run is logged: ``out=None`` writes no file.

    ``mcap``, ``rrd``: write DIR/run.mcap, DIR/run.rrd. ``mcap_rate`` (Hz) decimates the MCAP
    log (default: every step); ``rrd_rate`` (Hz) sets the rate of the Rerun recording's min/max
    envelopes (default: every step up to ``rerun_log.FULL_RATE_S`` of simulated time, then
    ``rerun_log.ENVELOPE_HZ``). ``spawn`` (True, or a port) opens a Rerun viewer and
    ``connect`` (its address) reaches one; either streams the run to it, and a viewer that is
    not there is a warning, the run going on. ``background`` writes the logs on a second
    thread (``logs.worker``), overlapping the simulation; False writes them inline, between
    blocks.
    """

    out: Path | None = None
    mcap: bool = True
    rrd: bool = True
    mcap_rate: float | None = None
    rrd_rate: float | None = None
    spawn: bool | int = False
    connect: str | None = None
    background: bool = True


LOG_KEYWORDS = {"mcap", "rrd", "mcap_rate", "rrd_rate", "spawn", "connect"}


@dataclass
class RunPlan:
    """One run, ready: the scenario, its plant and controller, and what observes it."""

    s: scn.Scenario
    plant: object
    controller: object
    user: type | None  # the user's class that runs (the summary names it), None: a built-in
    signals: list  # a user's controller's (name, size) signals
    every: int  # rows kept: every K-th, 0 none
    logs: LogOptions
    observers: tuple = ()
    stop: StopFlag | None = None
    engine: str = "auto"
    verdict: object = None  # the run's stability verdict (``verdict.Verdict``), if computed

    @property
    def layout(self) -> RowLayout:
        return RowLayout.of(self.s.n_joints, self.controller.columns(), has_chain([self.s]))


def simulate(
    scenario: str | Path | dict | scn.Scenario = "default",
    duration: float | None = None,
    seed: int | None = None,
    out: str | Path | None = None,
    *,
    overrides: list[str] | dict | None = None,
    model: str | Path | None = None,
    controller=None,
    keep: str | int | None = None,
    logs: LogOptions | None = None,
    engine: str = "auto",
    stop: StopFlag | None = None,
    observers: tuple[Callable, ...] = (),
    overwrite: bool = False,
    background_sinks: bool = True,
    verdict=None,
    **log_options,
) -> Result:
    """Run a scenario in closed loop and return its Result (arrays + ``summary``).

    ``out=None`` writes nothing; ``out=DIR`` writes summary.json and, unless turned off,
    DIR/run.mcap and DIR/run.rrd, under a lock on DIR (``logs.outdir``); a DIR that holds a
    run already is refused unless ``overwrite`` (the new run is written beside it and replaces
    it whole when it ends; a run stopped by ``stop`` then raises KeyboardInterrupt and DIR
    keeps the old run). How the logs are written is ``logs`` (``LogOptions``), or its fields
    as keywords (``mcap=False``, ``rrd_rate=50.0``, ``spawn=True`` ...). Sinks are passive:
    they read the engine's rows and change no number of the run.

    ``keep``: which rows the Result's arrays hold: "all", "none", or K (every K-th step and the
    last). By default all of them, up to ``result.KEEP_LIMIT_BYTES``; a longer run must say.
    The summary always covers every step, in constant memory.

    ``engine``: "c" the C engine (``run.kernel.engine``), "python" the reference engine
    (``run.engine.PyEngine``), "auto" the C one where it runs the arm (MuJoCo plant, a
    built-in controller) and builds. Both give bit-identical numbers. ``controller``: any
    object following ``control.protocol`` (it replaces ``control.kind``). ``model``: derive the
    scenario for that MJCF arm (``derive``), ``scenario`` being its base. ``observers``: called
    with each block of rows (``run.engine.Block``); ``stop``: a ``StopFlag`` that ends the run
    between steps. ``verdict``: the scenario's stability verdict (``verdict.verdict(s)``), which
    the summary (and the MCAP's summary metadata) then records under ``verdict``, its legacy
    ``stability_*`` fields taken from it; without one they hold the linear model's call alone.
    """
    unknown = set(log_options) - LOG_KEYWORDS
    if unknown:
        raise TypeError(f"simulate() got unexpected keyword arguments {sorted(unknown)}")
    logs = dataclasses.replace(logs or LogOptions(), background=background_sinks, **log_options)
    if out is not None:
        logs = dataclasses.replace(logs, out=Path(out))
    if logs.connect is not None:  # a malformed address is refused before anything is written
        rerun_log.viewer_url(logs.connect)
    s = resolve(scenario, duration, seed, overrides, model)
    plant = make_plant(s)
    given = controller is not None
    controller = build_controller(s, plant, controller)
    signals = []
    if isinstance(controller, Adapter):  # its signals' names and sizes, before the sinks open
        signals = controller.learn_signals(*start_inputs(s, plant))
    plan = RunPlan(
        s,
        plant,
        controller,
        user_class(controller.inner) if given else None,
        signals,
        0,
        logs,
        tuple(observers),
        stop,
        engine,
        verdict,
    )
    plan.every = keep_rule(keep, s.steps + 1, plan.layout.width + 2 * s.n_joints)
    if logs.out is None:
        return _run(plan)
    # one writer at a time, and an old run's files never left beside (or under) the new ones:
    # an overwrite writes beside DIR and swaps the whole new run in at the end
    inputs = (s.source, model)  # a run never writes over the log or files it was made from
    with outdir.claim(
        logs.out,
        outdir.RUN_FILES,
        "a run",
        overwrite,
        flags=OVERWRITE_HINT,
        command="run",
        inputs=inputs,
    ) as c:
        plan.logs = dataclasses.replace(logs, out=c.work)
        result = _run(plan)
        if c.replacing and result.interrupted:  # a stopped overwrite keeps the old run
            c.abandon()
    if c.abandoned:
        raise outdir.interrupted(KeyboardInterrupt(), logs.out)
    return result


def _run(plan: RunPlan) -> Result:
    """The run of ``simulate`` once its folder is claimed: sinks, engine, summary."""
    s, plant, controller, logs = plan.s, plan.plant, plan.controller, plan.logs
    layout = plan.layout
    before: set[str] = set()  # the folder's files before the run: the rest are its own
    if logs.out is not None:
        check_disk(s, logs.out, logs.mcap, logs.rrd, logs.mcap_rate, logs.rrd_rate)
        before = {p.name for p in logs.out.iterdir()}
    verdict = None if plan.verdict is None else json_safe(plan.verdict.record())
    sinks = open_sinks(s, plant, logs, layout, plan.signals, verdict)
    workers = []
    running, keeper = RunningSummary(s), Keeper(plan.every)
    # first: it hands each block's contact points on to the sinks (block.contacts)
    contacts = ContactScanner(plant.model, plant.joint_names)
    if logs.background and sinks:  # one writer thread, at most MAX_LAG blocks behind the loop
        # The summary and the kept rows are folded there too, so that between blocks the loop
        # does as little as it can while holding the GIL.
        workers = [SinkWorker([contacts, running, keeper, *sinks], max_pending=MAX_LAG)]
    feeds = tuple(workers) if workers else (contacts, running, keeper, *sinks)
    diagnosis: list = [] if plan.verdict is None else verdict_diagnosis(s, plan.verdict)
    aside = None
    # it reads the model, which an event would change meanwhile
    if plan.verdict is None and not s.event:
        # The stability diagnosis (a third of a 20 s two-link run's time) depends on the
        # scenario only: on the writer thread, or a thread of its own, it overlaps the loop,
        # whose compiled blocks release the GIL, instead of adding to it.
        if workers:
            workers[0].run_later(lambda: diagnosis.extend(diagnose(s, plant)))
        else:
            aside = threading.Thread(target=lambda: diagnosis.extend(diagnose(s, plant)))
            aside.start()
    summary, failure = None, None
    try:
        arms = make_engine([plant], [s], [controller], layout, plan.engine)
        rec = run_arm(arms, 0, (*plan.observers, *feeds), plan.stop)
        for worker in workers:  # the Rerun file is finished on the writer thread, meanwhile
            for sink in worker.sinks:
                if isinstance(sink, rerun_log.RerunSink):
                    worker.run_later(sink.close)
        for worker in workers:  # every block folded into the summary before it is read
            worker.drain()
        if aside is not None:
            aside.join()
        result = finish_run(
            s,
            plant,
            rec,
            running,
            keeper,
            plan.every,
            controller.resets,
            diagnosis or diagnose(s, plant),
            plan.user,
            contacts,
        )
        summary = result.summary
        if verdict is not None:
            summary["verdict"] = verdict
    except BaseException as exc:
        failure = exc
        raise
    finally:
        closing = []  # errors met while closing: the first is raised if nothing else was
        for worker in workers:
            try:
                worker.drain()
            except BaseException as exc:
                closing.append(exc)
        for sink in sinks:  # even after an exception: the files stay readable up to it
            try:
                sink.close(summary) if isinstance(sink, McapSink) else sink.close()  # idempotent
            except Exception as exc:
                closing.append(exc)
        if closing and failure is None:
            raise closing[0]
    if logs.out is not None:
        write_summary(result, logs.out, before)
    return result


def finish_run(
    s: scn.Scenario,
    plant,
    rec: Record,
    running: RunningSummary,
    keeper: Keeper,
    every: int,
    resets,
    diagnosis: list,
    user: type | None = None,
    contacts: ContactScanner | None = None,
) -> Result:
    """The Result of a run from what its observers folded; ``user``: the class of the user's
    controller object that ran (the summary names it, whatever ``control.kind`` says);
    ``contacts``: the run's contact scanner, if it had one."""
    resets = np.array(resets).reshape(s.n_joints, 2)
    summary = running.finish(rec, plant.joint_names, resets, diagnosis)
    summary.update({f"passive_{k}": v for k, v in passive_parts(plant).items()})
    summary["torque_unlimited"] = [
        j for j, lim in zip(plant.joint_names, plant.torque_limit, strict=True) if math.isinf(lim)
    ]
    if contacts is not None:
        summary.update(contacts.summary())
    if user is not None:
        summary["controller"] = f"{user.__module__}:{user.__qualname__}"
    return _result(s, plant.joint_names, rec, keeper, every, resets, summary)


def start_inputs(s: scn.Scenario, plant) -> tuple[list, list, list, list]:
    """q, dq of the plant's start state and q_ref, dq_ref at step 0: what a controller's
    first call is given (sensor noise aside)."""
    plant.reset()
    q, dq = plant.state()
    first = StepInputs(s).block(0, 1)
    return q, dq, first.q_ref[0].tolist(), first.dq_ref[0].tolist()


def log_sizes(s: scn.Scenario, mcap: bool, rrd: bool, mcap_rate=None, rrd_rate=None) -> dict:
    """The estimated bytes of the run's MCAP and .rrd (``logs.sizes``)."""
    from .logs.sizes import estimate
    from .logs.topics import steps_per_sample

    every = rerun_log.envelope_every(s, rrd_rate)
    pose = rerun_log.RerunLogger.pose_steps(every, s.control.period)
    mcap_every = steps_per_sample(mcap_rate, s.control.period, "mcap_rate")
    return estimate(s.steps, s.n_joints, mcap_every if mcap else None, every if rrd else None, pose)


def check_disk(s: scn.Scenario, out: Path, mcap: bool, rrd: bool, mcap_rate, rrd_rate) -> None:
    """Refuse a run whose logs the disk cannot hold, before it starts."""
    from .logs.sizes import free_bytes

    need = sum(log_sizes(s, mcap, rrd, mcap_rate, rrd_rate).values())
    free = free_bytes(out)
    if need > 0.9 * free:
        raise UserError(
            f"a {s.duration:g} s run would write about {need / 1e6:,.0f} MB of logs, more than "
            f"the {free / 1e6:,.0f} MB free at {out}; shorten it, decimate (--mcap-rate, "
            "--rrd-rate) or turn logs off (--no-mcap, --no-rrd)"
        )


def _result(s, joint_names, rec, keeper, every, resets, summary) -> Result:
    arrays = dict.fromkeys(ARRAY_NAMES)
    step_index = None
    if every:
        arrays.update(keeper.arrays(rec.layout))
        step_index = arrays.pop("step_index")
        arrays["t"] = step_index * s.control.period
    kept = {0: "none", 1: "all"}.get(every, f"every {every}")
    signals = rec.layout.group("signals").names if rec.layout.has("signals") else ()
    return Result(
        scenario=s,
        joint_names=joint_names,
        **arrays,
        diverged_at=rec.diverged_at,
        interrupted=rec.interrupted,
        wall_time_s=rec.wall_time_s,
        ekf_resets=resets,
        summary=summary,
        steps=max(rec.steps_done - 1, 0),
        kept=kept,
        step_index=step_index,
        signal_names=tuple(signals),
    )


def diagnose(s: scn.Scenario, plant) -> list[dict]:
    """The linear model's diagnosis per joint on this plant, for a run's summary (x, b/w'2,
    the worst radius, ``holds``: True / False / None where too close to call or no model for
    the kind). The full verdict, start included, is ``verdict.verdict``."""
    from .control.stability import linear_call, linear_part, linearizations, sample_steps

    if s.control.kind != "inverse_optimal":
        return [
            {
                "joint": i,
                "x": None,
                "ratio": [None, None],
                "radius": None,
                "peak_speed": None,
                "holds": None,
            }
            for i in range(s.n_joints)
        ]
    from .run.chain import linear_blocks

    ks = sample_steps(s)
    maps = linearizations(s, plant.model, plant.layout, ks * s.control.period)
    sense, act, _, _ = linear_blocks(s, plant.torque_limit)
    lin = linear_part(s, ks, maps, kernel.ekf_gain_path, sense, act)
    holds = linear_call(lin)[0]
    return [
        {**d, "radius": lin["radius"], "peak_speed": None, "holds": holds} for d in lin["joints"]
    ]


def verdict_diagnosis(s: scn.Scenario, v) -> list[dict]:
    """The summary's per-joint ``stability_*`` fields from the run's verdict (``holds``: True
    stable, False unstable, None unknown), so that they never disagree with it."""
    holds = {"stable": True, "unstable": False}.get(v.verdict)
    peak = v.start.get("peak_speed") if v.start else None
    by_joint = {d["joint"]: d for d in v.joints}
    return [
        {
            "joint": i,
            "x": by_joint.get(i, {}).get("x"),
            "ratio": by_joint.get(i, {}).get("ratio", [None, None]),
            "radius": v.radius,
            "peak_speed": peak,
            "holds": holds,
        }
        for i in range(s.n_joints)
    ]


def build_controller(s: scn.Scenario, plant, controller=None):
    """The scenario's controller (or ``controller``, any object following the protocol of
    ``control.protocol``); a model-based one is handed the nominal model here."""
    if controller is None and not is_builtin(s.control.kind):  # "module:Class": imported here
        controller = instantiate(scenario_files.load_class(s.control.kind), s)
    nominal = nominal_model(s) if controller is None and needs_nominal(s.control.kind) else None
    return make_controller(s, plant.torque_limit, nominal, plant.joint_names, controller)


def open_sinks(
    s: scn.Scenario,
    plant,
    logs: LogOptions,
    layout: RowLayout,
    signals: list | None = None,
    verdict: dict | None = None,
) -> list:
    """The sinks of a run's logs (``logs``): the MCAP file, the Rerun recording or viewer;
    their topics and panels follow the rows' ``layout`` (a controller's own columns).
    ``verdict``: the run's stability verdict (its ``record``), which the MCAP keeps."""
    sinks: list = []
    recording_id = str(uuid.uuid4())
    out, signals = logs.out, signals or []
    neural = layout.has("neural")
    try:
        if out is not None and logs.mcap:
            sinks.append(
                McapSink(
                    out / "run.mcap",
                    s,
                    plant.joint_names,
                    plant.model,
                    plant.xml,
                    measured=s.sensor.noise_std != (0.0, 0.0),
                    recording_id=recording_id,
                    rate=logs.mcap_rate,
                    assets=plant.assets,
                    passive=passive_parts(plant),
                    signals=signals,
                    neural=neural,
                    chain=layout.has("measured"),
                    verdict=verdict,
                )
            )
        rrd_path = out / "run.rrd" if out is not None and logs.rrd else None
        viewers, problems = rerun_log.viewer_sinks(logs.spawn, logs.connect)
        if problems:
            rest = "the run goes on" + (", writing its files" if out is not None else "")
            rerun_log.warn_viewers(problems, rest)
        if rrd_path is not None or viewers:

            def stream():
                return rerun_log.open_stream(
                    recording_id,
                    plant.joint_names,
                    rrd=rrd_path,
                    viewers=viewers,
                    signals=bool(signals),
                    model=plant.model,
                    neural=neural,
                    steady=steady_start(s),
                )

            sinks.append(
                rerun_log.RerunSink(
                    stream,
                    plant.model,
                    plant.joint_names,
                    s.control.period,
                    rerun_log.envelope_every(s, logs.rrd_rate),
                    signals=tuple(signal_columns(signals)),
                    rrd=rrd_path,
                    neural=neural,
                    chain=layout.has("measured"),
                )
            )
    except BaseException:
        for sink in sinks:
            sink.close()
        raise
    return sinks


def steady_start(s: scn.Scenario) -> float | None:
    """Where the recording's diagnostic panels open: the evaluation window's start within the
    run, or None (the whole run) for a run that ends before it."""
    from .run.metrics import evaluation_window

    start, _, clipped = evaluation_window(s)
    return start if start > 0 and not clipped else None


def passive_parts(plant) -> dict:
    """The joints and actuators of the plant's model that no controller drives: names, why
    each joint is left out, and the ctrl each actuator holds."""
    lay = plant.layout
    return {
        "joints": list(lay.passive_joints),
        "actuators": list(lay.passive_actuators),
        "why": dict(lay.left_out),
        "ctrl": dict(zip(lay.passive_actuators, lay.passive_ctrl, strict=True)),
    }


def write_summary(result: Result, out: Path, before: set[str] | None = None) -> Path:
    """DIR/summary.json, written under a temporary name and renamed; its ``files`` holds the
    SHA-256 of each file the run wrote (its logs, and any file not in ``before``, the names
    the folder held when it began), read once the writers closed them, and its ``sha256``
    seals the rest (``logs.digests``)."""
    from .logs import digests

    out.mkdir(parents=True, exist_ok=True)
    files = digests.digests(out, digests.run_files(out, before))
    text = digests.sealed({**json_safe(result.summary), digests.KEY: files})
    return outdir.write_text(out / "summary.json", text)
