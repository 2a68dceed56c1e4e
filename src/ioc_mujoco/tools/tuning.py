"""Fair gain searches on any arm: every controller kind, the same budget and objective, two ways.

``ioc-mujoco tune [--model ARM.xml] [--scenario S] [--set P=V] [--kinds ...] [--out DIR]``
(Optuna, the ``studies`` extra).

Protocol:
- Objective, the same for every kind: the mean over a set of plants of log10 of the worst
  joint's RMS position error over [5 s, 20 s] (a diverged or failed run counts as 10 rad).
  Nominal tuning uses the set {nominal plant}; robust tuning the training plants of
  ``plant_sets.training`` (the Pelican's own, or any arm's, stated relative to the arm).
  Neither includes a case of the test set (``plant_sets.test_set``).
- Budget: the same number of trials for every kind and tuning, from the same seed, each
  starting with the kind's starting design as its first trial (on the Pelican the shipped
  configuration; on any other arm the design ``derive.py`` makes for it).
- Sampler: Optuna's CMA-ES, seeded (``--sampler tpe`` for TPE). CMA-ES because the objective
  is a smooth-ish, rugged function of a dozen continuous, strongly correlated log-scaled
  parameters (the neural controller's w'2, x and EKF values trade off against each other):
  CMA-ES learns that correlation; TPE models each parameter separately and stalled on both
  arms (docs/guide/study.md). Trials are asked in batches, run on every core (threads for the
  compiled loop, processes for a user's Python class, or a Dask cluster), then told in order;
  the sampler is re-seeded from (seed, trials done) before each batch, so a rerun, and a
  resumed run, give the same trials.
- Resumable: with an output folder, each search is an Optuna study in DIR/journal.log
  (``JournalStorage``); an interrupted tune goes on from it, first finishing the batch it was in.
- Spaces: ``spaces.py`` (shared across joints and scaled by the measured b_i on any arm).

Without ``--write`` the winners are written as full scenario files into the output folder
(``run --scenario DIR/tuned_<kind>.toml`` runs one). ``--write`` (the Pelican only) replaces the
shipped ``scenarios/tuned*.toml``, each ``base = "default"`` with its control and identifier
tables.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
import warnings
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from .. import api
from ..errors import UserError
from ..logs import outdir
from ..resources import scenarios_dir
from . import plant_sets
from .spaces import KINDS, PELICAN_START, arm_space, arm_start, dimensions, pelican_space
from .spaces import user_space as user_space

BASE = "default"
FAILED_RMS = 10.0  # rad: what a diverged or failed run scores
JOURNAL = "journal.log"

# The Pelican's instance, under the names the project has always used
TRAINING = plant_sets.PELICAN_TRAINING
START = PELICAN_START
space = pelican_space
SHORT = {
    "inverse_optimal": "neural",
    "pd": "pd",
    "pid": "pid",
    "computed_torque": "ct",
    "slotine_li": "sl",
}


@dataclass
class Protocol:
    """One arm's tuning protocol: the nominal scenario every trial overrides, what was measured
    on the arm, and whether the spaces carry per-joint factors."""

    base: object  # a Scenario
    facts: plant_sets.ArmFacts
    per_joint: bool = False
    label: str = "two_link_planar"
    _training: dict = field(default_factory=dict, repr=False)

    @property
    def pelican(self) -> bool:
        return self.facts.pelican

    def space(self, kind: str, trial) -> list[str]:
        if self.pelican:
            return pelican_space(kind, trial)
        w1 = [row[0] for row in self.base.identifier.w_fixed]
        return arm_space(kind, trial, self.facts.b, self.base.control.period, self.per_joint, w1)

    def start(self, kind: str) -> dict:
        if ":" in kind:
            return user_space(kind)[1]
        if self.pelican:
            return dict(PELICAN_START[kind])
        return arm_start(kind, self.base, self.facts.b, self.per_joint)

    def training(self) -> dict[str, list[str]]:
        if not self._training:
            self._training = plant_sets.training(self.facts)
        return self._training

    def test_set(self) -> list[plant_sets.TestCase]:
        return plant_sets.test_set(self.facts)

    def dimensions(self, kind: str) -> int | None:
        return dimensions(kind, self.facts.n, self.per_joint, self.pelican)

    def supports(self, kind: str) -> str | None:
        """None if ``kind`` can be tuned on this arm, else why not (one line)."""
        if kind == "slotine_li" and not self.pelican:
            return (
                "its regressor is the two-link planar arm's; one from MuJoCo's inverse "
                "dynamics is not built (docs/results/study_arms.md)"
            )
        return None


_PROTOCOLS: dict = {}


def protocol(
    scenario: str | None = None,
    model: str | None = None,
    sets=(),
    per_joint: bool = False,
    bandwidth: float | None = None,
) -> Protocol:
    """The protocol for an arm: ``model`` (an MJCF path or shipped name; derived as ``run
    --model`` does, ``bandwidth`` selecting derive.py's bandwidth design), ``scenario`` (the
    base; default ``default``) and ``--set`` overrides. The two-link planar arm without a
    model of another arm is the Pelican's protocol."""
    key = (scenario, model, tuple(sets), per_joint, bandwidth)
    if key in _PROTOCOLS:
        return _PROTOCOLS[key]
    from ..plants.mujoco_arm import model_file
    from ..resources import models_dir

    pelican_file = (models_dir() / "two_link_planar.xml").resolve()
    derive = model is not None and model_file(str(model)).resolve() != pelican_file
    if bandwidth is not None and not derive:
        raise UserError("--bandwidth: only with --model of an arm other than the Pelican")
    base = api.resolve(
        scenario or BASE, overrides=list(sets), model=model if derive else None, bandwidth=bandwidth
    )
    facts = plant_sets.arm_facts(base)
    label = facts.name if not facts.pelican else "two_link_planar"
    p = Protocol(base, facts, per_joint, label)
    _PROTOCOLS[key] = p
    return p


# ----------------------------------------------------------------------------- running trials
def _summary(base, overrides: list[str]) -> dict:
    try:
        r = api.simulate(api.resolve(base, overrides=overrides), out=None, keep="none")
        return r.summary
    except Exception as exc:  # a trial's invalid combination is a bad score, not a crash
        return {"error": str(exc).splitlines()[0]}


def _many(base, overrides: list[list[str]], threads: int) -> list[dict]:
    """Summaries of a batch on threads in this process; runs of one batched user's class run in
    lockstep under one object of it (``batch.simulate_many``)."""
    from ..batch import simulate_many

    out: list = [None] * len(overrides)
    items = []
    for i, ov in enumerate(overrides):
        try:
            items.append((i, api.resolve(base, overrides=ov)))
        except Exception as exc:  # a trial's invalid combination is a bad score, not a crash
            out[i] = {"error": str(exc).splitlines()[0]}
    results = simulate_many([sc for _, sc in items], threads)
    for (i, _), r in zip(items, results, strict=True):
        failed = isinstance(r, Exception)
        out[i] = {"error": (str(r).splitlines() or [type(r).__name__])[0]} if failed else r.summary
    return out


def _batched(base, overrides: list[list[str]]) -> bool:
    """Whether the batch's controller is a batched user's class (then lockstep beats processes)."""
    from ..batch import batched_class

    try:
        return (
            bool(overrides) and batched_class(api.resolve(base, overrides=overrides[0])) is not None
        )
    except Exception:
        return False


def _summaries(base, overrides: list[list[str]]) -> list[dict]:
    """One process's share of a batch (runs in a worker process: base is plain data)."""
    return [_summary(base, ov) for ov in overrides]


class Evaluator:
    """Runs a batch of override lists on one base scenario, on every core: threads for the
    compiled loop (it releases the GIL), processes for a user's Python class, or Dask."""

    def __init__(self, executor: str = "local", workers: int | None = None):
        self.executor, self.workers = executor, workers or os.cpu_count() or 1
        self._client = self._cluster = self._procs = None
        if executor not in ("local", "dask") and not executor.startswith(("dask://", "tcp://")):
            raise UserError(
                f"tune: --executor must be local, dask or dask://HOST:PORT, not {executor}"
            )

    def __call__(self, base, overrides: list[list[str]], python: bool = False) -> list[dict]:
        if self.executor != "local":
            return self._dask(base, overrides)
        if not python or self.workers == 1 or _batched(base, overrides):
            return _many(base, overrides, self.workers)
        if self._procs is None:
            self._procs = ProcessPoolExecutor(max_workers=self.workers)
        chunks = [overrides[i :: self.workers] for i in range(self.workers)]
        data = base.to_dict()
        parts = list(self._procs.map(_summaries, [data] * len(chunks), chunks))
        out = [None] * len(overrides)
        for i, part in enumerate(parts):
            out[i :: self.workers] = part
        return out

    def _dask(self, base, overrides):
        if self._client is None:
            try:
                from distributed import Client, LocalCluster
            except ImportError:
                raise UserError(
                    "tune: --executor dask needs dask distributed (pip install 'ioc-mujoco[dask]')"
                ) from None
            if self.executor == "dask":
                self._cluster = LocalCluster(
                    n_workers=self.workers,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=None,
                )
                self._client = Client(self._cluster)
            else:
                self._client = Client(self.executor.replace("dask://", "tcp://"))
        data = base.to_dict()
        futures = self._client.map(_summary, [data] * len(overrides), overrides, pure=False)
        return self._client.gather(futures)

    def close(self) -> None:
        if self._procs is not None:
            self._procs.shutdown()
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        self._client = self._cluster = self._procs = None


def score(summary: dict) -> float:
    """log10 of the worst joint's RMS error (rad); FAILED_RMS for a diverged or failed run."""
    if "error" in summary or summary["diverged"] or summary["interrupted"]:
        return math.log10(FAILED_RMS)
    worst = max(summary["rms_error_rad"])
    return math.log10(worst) if math.isfinite(worst) and worst > 0 else math.log10(FAILED_RMS)


def _sampler(name: str, seed: int, trials: int, start: dict):
    import optuna

    if name == "tpe":
        startup = min(20, max(trials // 5, 1))
        return optuna.samplers.TPESampler(
            seed=seed, multivariate=True, constant_liar=True, n_startup_trials=startup
        )
    if name == "cmaes":  # needs the cmaes package; starts from the kind's starting design
        with warnings.catch_warnings():  # x0 is deprecated in Optuna 4.9 but works until v6
            warnings.simplefilter("ignore", FutureWarning)
            return optuna.samplers.CmaEsSampler(x0=start, seed=seed)
    raise UserError(f"tune: --sampler must be tpe or cmaes, not {name!r}")


def study_name(kind: str, robust: bool) -> str:
    return f"{kind}-{'robust' if robust else 'nominal'}"


class Progress:
    """One line on stderr per batch: the search's trials, its trials/s, the best so far, and
    the time left for the whole tune, counted in runs (a robust trial runs every plant)."""

    def __init__(self, total_runs: int, enabled: bool = True):
        self.total, self.enabled = total_runs, enabled
        self.done = self.first = 0
        self.start = time.perf_counter()

    def skip(self, runs: int) -> None:
        """Runs a resumed search had done already: counted, but not in the rate."""
        self.done += runs
        self.first += runs

    def runs(self, label: str, runs: int) -> None:
        """Runs that are not trials (a study's test set)."""
        self.done += runs
        if self.enabled:
            print(f"  {label}; {100 * self.done / max(self.total, 1):.0f} % done", file=sys.stderr)

    def __call__(
        self, label: str, done_here: int, of: int, best: float, runs: int, per_trial: int
    ) -> None:
        self.done += runs
        if not self.enabled:
            return
        rate = (self.done - self.first) / max(time.perf_counter() - self.start, 1e-9)
        left = (self.total - self.done) / rate if rate > 0 else float("nan")
        tty = sys.stderr.isatty()
        line = (
            f"  {label}: {done_here}/{of} trials, {rate / per_trial:.2f} trials/s, best "
            f"{10**best * 1e3:.4g} mrad; {100 * self.done / max(self.total, 1):.0f} % "
            f"done, {_clock(left)} left"
        )
        print(("\r" + line + "   ") if tty else line, end="" if tty else "\n", file=sys.stderr)
        if tty and done_here >= of:
            print(file=sys.stderr)


def _clock(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    m, s = divmod(int(round(seconds)), 60)
    return f"{m // 60}h{m % 60:02d}m" if m >= 60 else f"{m}m{s:02d}s"


def tune(
    kind: str,
    robust: bool,
    trials: int,
    seed: int = 0,
    batch: int = 16,
    threads: int | None = None,
    progress: bool | Progress = True,
    sampler: str = "cmaes",
    proto: Protocol | None = None,
    journal: Path | None = None,
    evaluator: Evaluator | None = None,
):
    """Run one search (or go on with it, from ``journal``); returns the Optuna study (values:
    the objective, lower is better). Each trial's overrides are its ``overrides`` user attr."""
    try:
        import optuna
    except ImportError:
        raise UserError("tune: needs optuna (pip install 'ioc-mujoco[studies]')") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    proto = proto or protocol()
    why = proto.supports(kind)
    if why:
        raise UserError(f"tune: {kind} on {proto.label}: {why}")
    plants = list(proto.training().values()) if robust else [[]]
    first = proto.start(kind)
    storage = None
    if journal is not None:
        from optuna.storages.journal import JournalFileBackend, JournalStorage

        storage = JournalStorage(JournalFileBackend(str(journal)))
    config = {
        "kind": kind,
        "robust": robust,
        "trials": trials,
        "seed": seed,
        "batch": batch,
        "sampler": sampler,
        "arm": proto.label,
        "per_joint": proto.per_joint,
    }
    study = optuna.create_study(
        study_name=study_name(kind, robust),
        storage=storage,
        direction="minimize",
        load_if_exists=True,
        sampler=_sampler(sampler, seed, trials, first),
    )
    if not study.trials:
        study.set_user_attr("config", config)
        study.enqueue_trial(first)
    elif study.user_attrs.get("config") != config:
        raise UserError(
            f"tune: {journal} holds a search with other settings "
            f"({study.user_attrs.get('config')}); use --overwrite or another "
            "--out"
        )
    show = (
        progress
        if isinstance(progress, Progress)
        else Progress(trials * len(plants), bool(progress))
    )
    own = evaluator is None
    evaluator = evaluator or Evaluator("local", threads)
    python = ":" in kind
    label = f"{SHORT.get(kind, kind.rpartition(':')[2])}{' robust' if robust else ''}"
    state = optuna.trial.TrialState
    show.skip(finished(study) * len(plants))
    try:
        while True:
            everything = study.get_trials(deepcopy=False)
            running = [t for t in everything if t.state == state.RUNNING]
            done = sum(t.state in (state.COMPLETE, state.FAIL) for t in everything)
            if running:  # a batch an interruption left asked but not told: finish it
                asked = [optuna.Trial(study, t._trial_id) for t in running]
            elif done >= trials:
                break
            else:
                study.sampler = _sampler(sampler, seed * 1_000_003 + done, trials, first)
                asked = [study.ask() for _ in range(min(batch, trials - done))]
            sets = [proto.space(kind, t) for t in asked]
            runs = evaluator(proto.base, [ov + plant for ov in sets for plant in plants], python)
            for k, trial in enumerate(asked):
                mine = runs[k * len(plants) : (k + 1) * len(plants)]
                trial.set_user_attr("overrides", sets[k])
                study.tell(trial, sum(score(r) for r in mine) / len(mine))
            show(
                label,
                done + len(asked),
                trials,
                study.best_value,
                len(asked) * len(plants),
                len(plants),
            )
    finally:
        if own:
            evaluator.close()
    return study


def runs_of(proto: Protocol, todo, trials: int, robust_trials: int) -> int:
    """The runs a list of (kind, robust) searches costs."""
    plants = len(proto.training())
    return sum(robust_trials * plants if r else trials for _, r in todo)


def finished(study) -> int:
    import optuna

    ok = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.FAIL)
    return sum(t.state in ok for t in study.get_trials(deepcopy=False))


# ----------------------------------------------------------------------------- the winners
def scenario_name(kind: str, robust: bool) -> str:
    if ":" in kind:
        return f"tuned_{kind.rpartition(':')[2].lower()}" + ("_robust" if robust else "")
    name = "tuned" if kind == "inverse_optimal" else f"tuned_{SHORT[kind]}"
    return name + ("_robust" if robust else "")


def _how(proto: Protocol, robust: bool) -> str:
    return (
        f"robustly, on the {len(proto.training())} training plants of plant_sets.training"
        if robust
        else "on the nominal plant"
    )


def write_scenario(kind: str, robust: bool, study, trials: int, seed: int, sampler: str) -> Path:
    """The Pelican's winner as ``scenarios/<name>.toml`` (``--write``): base default plus its
    control/identifier tables (a user's class: into the working directory)."""
    name = scenario_name(kind, robust)
    overrides = study.best_trial.user_attrs["overrides"]
    s = api.resolve(BASE, overrides=overrides)
    data = s.to_dict()
    how = (
        f"robustly, on the {len(TRAINING)} training plants of tuning.TRAINING"
        if robust
        else "on the nominal plant"
    )
    description = f"{kind} tuned {how} ({trials} {sampler} trials, seed {seed})."
    lines = [f'base = "{BASE}"', f'name = "{name}"', f"description = {json.dumps(description)}"]
    for table in ("identifier", "control"):
        lines += ["", f"[{table}]"] + [f"{k} = {_toml(v)}" for k, v in data[table].items()]
    head = (
        f"# Written by `ioc-mujoco tune --write` (tuning.py; {trials} {sampler} trials, "
        f"seed {seed}): {kind}, tuned {how}.\n"
        f"# Objective: mean log10 of the larger joint's RMS error over [5, 20] s = "
        f"{study.best_value:.4f} ({10**study.best_value * 1e3:.4g} mrad).\n"
    )
    path = (Path.cwd() if ":" in kind else scenarios_dir()) / f"{name}.toml"
    path.write_text(head + "\n".join(lines) + "\n")
    return path


def write_winner(
    proto: Protocol,
    kind: str,
    robust: bool,
    study,
    folder: Path,
    trials: int,
    seed: int,
    sampler: str,
) -> Path:
    """The winner as a complete scenario file ``folder/<name>.toml`` (no base: it runs
    anywhere the arm's MJCF is), written to a temporary name and renamed."""
    import tomli_w

    from ..resources import models_dir

    name = scenario_name(kind, robust)
    s = api.resolve(proto.base, overrides=study.best_trial.user_attrs["overrides"])
    data = s.to_dict()
    model = Path(data["plant"]["model"])
    if model.parent.resolve() == models_dir().resolve():
        data["plant"]["model"] = model.stem  # a shipped model by its name
    data["name"] = f"{name}-{proto.label}"
    data["description"] = (
        f"{kind} tuned {_how(proto, robust)} of {proto.label} "
        f"({trials} {sampler} trials, seed {seed}) by ioc-mujoco tune"
    )
    head = (
        f"# Written by ioc-mujoco tune ({trials} {sampler} trials, seed {seed}): {kind} on "
        f"{proto.label}, tuned {_how(proto, robust)}.\n"
        f"# Objective: mean log10 of the worst joint's RMS error over [5, 20] s = "
        f"{study.best_value:.4f} ({10**study.best_value * 1e3:.4g} mrad).\n"
    )
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.toml"
    tmp = path.with_suffix(".toml.tmp")
    tmp.write_text(head + tomli_w.dumps(data))
    tmp.replace(path)
    return path


def _toml(v) -> str:
    """A TOML literal on one line (numbers, strings, nested arrays)."""
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + "}"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return repr(v)


@contextmanager
def claimed(out: Path, resume: bool, overwrite: bool, what: str = "tune") -> Iterator[None]:
    """Hold ``out`` for a search (one writer per folder, ``logs.outdir``); a folder that already
    holds a search is refused unless ``resume`` or ``overwrite`` (its journal removed first)."""
    names = [JOURNAL, *(p.name for p in Path(out).glob(JOURNAL + ".lock*"))]
    flags = "--resume to go on with it, --overwrite to start again"
    with outdir.claim(Path(out), names, f"a {what}", overwrite, resume, flags):
        yield


def check_kinds(kinds: list[str]) -> None:
    for kind in kinds:
        if kind not in KINDS and ":" not in kind:
            raise UserError(
                f"tune: --kinds: {kind!r} is not one of {', '.join(KINDS)} nor "
                "'package.module:Class' or 'file.py:Class'"
            )
        if ":" in kind:
            user_space(kind)  # a bad class or space is refused before any trial


def main_tune(
    trials: int,
    robust_trials: int,
    seed: int,
    kinds: list[str] | None,
    tunings: list[str],
    batch: int,
    sampler: str,
    write: bool,
    model: str | None = None,
    scenario: str | None = None,
    sets=(),
    out: str | None = None,
    resume: bool = False,
    overwrite: bool = False,
    executor: str = "local",
    workers: int | None = None,
    per_joint: bool = False,
    bandwidth: float | None = None,
) -> int:
    proto = protocol(scenario, model, sets, per_joint, bandwidth)
    if not kinds:  # every built-in kind the arm supports
        for kind in KINDS:
            if proto.supports(kind):
                print(
                    f"tune: note: {kind} left out on {proto.label}: {proto.supports(kind)}",
                    file=sys.stderr,
                )
        kinds = [k for k in KINDS if not proto.supports(k)]
    check_kinds(kinds)
    if write and not proto.pelican:
        raise UserError(
            f"tune: --write replaces the shipped two-link scenarios; the winners on "
            f"{proto.label} go to --out"
        )
    folder = Path(out) if out else Path("tunes") / f"{proto.label}-{time.strftime('%Y%m%d-%H%M%S')}"
    with claimed(folder, resume, overwrite):
        todo = [(k, t == "robust") for k in kinds for t in tunings]
        for kind, _ in todo:
            why = proto.supports(kind)
            if why:
                raise UserError(f"tune: {kind} on {proto.label}: {why}")
        dims = ", ".join(f"{k} {proto.dimensions(k)}" for k in kinds)
        print(
            f"tune {proto.label} ({proto.facts.n} joints) into {folder}; search dimensions: {dims}",
            file=sys.stderr,
        )
        show = Progress(runs_of(proto, todo, trials, robust_trials))
        evaluator = Evaluator(executor, workers)
        try:
            for kind, robust in todo:
                n = robust_trials if robust else trials
                study = tune(
                    kind,
                    robust,
                    n,
                    seed,
                    batch,
                    progress=show,
                    sampler=sampler,
                    proto=proto,
                    journal=folder / JOURNAL,
                    evaluator=evaluator,
                )
                best = 10**study.best_value * 1e3
                path = write_winner(proto, kind, robust, study, folder, n, seed, sampler)
                print(
                    f"{scenario_name(kind, robust)}: objective {study.best_value:.4f} "
                    f"({best:.4g} mrad): {path}"
                )
                if write:
                    written = write_scenario(kind, robust, study, n, seed, sampler)
                    print(f"  overwrote the shipped scenario {written}")
        finally:
            evaluator.close()
    return 0
