"""The tuning protocol: what a fair gain search runs and how a trial is scored.

- Objective, the same for every kind: the mean over a set of plants of log10 of the worst
  joint's RMS position error over the scenario's evaluation window, clipped to the run
  ([5 s, 20 s] by default; a diverged or failed run counts as 10 rad).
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
  arms (docs/study_arms.md). Trials are asked in batches, run on every core (threads for the
  C engine, processes for a user's Python class, or a Dask cluster), then told in order;
  the sampler is re-seeded from (seed, trials done) before each batch, so a rerun, and a
  resumed run, give the same trials.
- Resumable: with an output folder, each search is an Optuna study in DIR/journal.log
  (``JournalStorage``); an interrupted tune goes on from it, first finishing the batch it was in.
- Spaces: ``spaces.py`` (shared across joints and scaled by the measured b_i on any arm).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from ... import api
from ...errors import UserError
from ...logs import digests, outdir
from ...run.metrics import evaluation_window
from ...scenario.kinds import KINDS as BUILTIN
from .. import plant_sets
from ..inputs import NAME as INPUTS
from ..inputs import Inputs
from ..spaces import KINDS, PELICAN_START, arm_space, arm_start, dimensions, pelican_space
from ..spaces import user_space as user_space
from .evaluator import Evaluator
from .progress import Progress

BASE = "default"
FAILED_RMS = 10.0  # rad: what a diverged or failed run scores
JOURNAL = "journal.log"

# The Pelican's instance, under the names the project has always used
TRAINING = plant_sets.PELICAN_TRAINING
START = PELICAN_START
space = pelican_space
SHORT = {k.name: k.short for k in BUILTIN}


@dataclass
class Protocol:
    """One arm's tuning protocol: the nominal scenario every trial overrides, what was measured
    on the arm, and whether the spaces carry per-joint factors."""

    base: object  # a Scenario
    facts: plant_sets.ArmFacts
    per_joint: bool = False
    label: str = "two_link_planar"
    _training: dict = field(default_factory=dict, repr=False)
    # what it was made of: (scenario, model, --set, bandwidth), for the inputs a resume checks
    sources: tuple = (None, None, (), None)

    def inputs(self) -> Inputs:
        """The record of what its searches depend on (``tools.inputs``): the base scenario's
        files, the model, ``--set`` and ``--bandwidth``; a command adds its own settings."""
        scenario, model, sets, bandwidth = self.sources
        record = Inputs()
        record.scenario(scenario or BASE, sets, self.base)
        if model is not None:
            from ...plants.mujoco_arm import model_file

            record.model(model_file(str(model)))
        record.setting("--scenario", scenario or BASE)
        record.setting("--set", list(sets))
        record.setting("--bandwidth", bandwidth)
        record.setting("--per-joint", self.per_joint)
        return record

    @property
    def pelican(self) -> bool:
        return self.facts.pelican

    @property
    def window(self) -> str:
        return window(self.base)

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
                "dynamics is not built (docs/study_arms.md)"
            )
        return None


def window(s) -> str:
    """The window the objective is taken over, as reports print it: the scenario's evaluation
    window clipped to the run (``run.metrics.evaluation_window``), e.g. "[5, 20] s"."""
    start, end, _ = evaluation_window(s)
    return f"[{start:g}, {end:g}] s"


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
    from ...plants.mujoco_arm import model_file
    from ...resources import models_dir

    pelican_file = (models_dir() / "two_link_planar.xml").resolve()
    derive = model is not None and model_file(str(model)).resolve() != pelican_file
    if bandwidth is not None and not derive:
        raise UserError("--bandwidth: only with --model of an arm other than the Pelican")
    base = api.resolve(
        scenario or BASE, overrides=list(sets), model=model if derive else None, bandwidth=bandwidth
    )
    facts = plant_sets.arm_facts(base)
    label = facts.name if not facts.pelican else "two_link_planar"
    p = Protocol(base, facts, per_joint, label, sources=(scenario, model, tuple(sets), bandwidth))
    _PROTOCOLS[key] = p
    return p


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


def study_name(kind: str, robust: bool, seed: int | None = None) -> str:
    """A search's name in its journal; with ``seed``, one of a study's independent seeds."""
    tail = f"-seed{seed}" if seed is not None else ""
    return f"{kind}-{'robust' if robust else 'nominal'}{tail}"


STALL = 5  # generations: a CMA-ES run whose last STALL gained less than PLATEAU restarts
PLATEAU = 0.01  # log10 of the objective


def population(dimension: int) -> int:
    """CMA-ES's default population for a search of ``dimension`` dimensions (cmaes, Hansen's
    4 + floor(3 ln d))."""
    return 4 + math.floor(3 * math.log(max(dimension, 1)))


def _restart_sampler(seed: int, x0: dict, popsize: int, run: int):
    """A fresh CMA-ES for restart ``run``: its own state in the trials' system attrs (prefix
    ``cma:`` for the first run, ``cma-rK:`` after), population ``popsize``, mean ``x0``."""
    import optuna

    with warnings.catch_warnings():  # x0 is deprecated in Optuna 4.9 but works until v6
        warnings.simplefilter("ignore", FutureWarning)
        sampler = optuna.samplers.CmaEsSampler(
            x0=x0, seed=seed, popsize=popsize, warn_independent_sampling=False
        )
    if run:  # Optuna keeps one optimizer per prefix; a new prefix is a new optimizer
        sampler._attr_prefix = f"cma-r{run}:"
    return sampler


def run_of(trial) -> tuple[int, int] | None:
    """(restart run, CMA-ES generation) a trial was sampled in; None for an enqueued start."""
    for key, value in trial.system_attrs.items():
        if key.endswith(":generation") and key.startswith("cma"):
            head = key[: -len(":generation")]
            return (int(head[len("cma-r") :]) if head != "cma" else 0), int(value)
    return None


def restart_state(trials, popsize: int) -> tuple[int, bool]:
    """The current CMA-ES run of a generation-sized search and whether it has stalled: its
    last STALL complete generations improved its own best by less than PLATEAU (log10).
    A function of the told trials only, so that a resumed search restarts where a whole one
    does."""
    told = [(t, run_of(t)) for t in trials if t.value is not None]
    runs = [r[0] for _, r in told if r is not None]
    if not runs:
        return 0, False
    run = max(runs)
    size = popsize * 2**run
    gens: dict[int, list[float]] = {}
    for t, r in told:
        if r is not None and r[0] == run:
            gens.setdefault(r[1], []).append(t.value)
    complete = [g for g in sorted(gens) if len(gens[g]) >= size]
    if len(complete) <= STALL:
        return run, False
    before = min(min(gens[g]) for g in complete[:-STALL])
    best = min(min(gens[g]) for g in complete)
    return run, before - best < PLATEAU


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
    popsize: int | None = None,
    starts: list[dict] | None = None,
    name: str | None = None,
):
    """Run one search (or go on with it, from ``journal``); returns the Optuna study (values:
    the objective, lower is better). Each trial's overrides are its ``overrides`` user attr.

    With ``popsize`` (CMA-ES only) the search runs by generations: its first batch is its
    starts (the kind's starting design and ``starts``), then each batch is one generation of
    ``popsize`` trials, and a run that stalls (``restart_state``) restarts from the best trial
    so far with twice the population (IPOP). ``name`` replaces ``study_name``'s."""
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

        # a torn last record is dropped before Optuna appends after it; garbage is refused
        outdir.complete_records(journal, "a record of an Optuna journal", _journal_record)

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
    extra = [x for x in starts or [] if x != first]
    if popsize is not None:  # only then, so that the journals of earlier tunes go on
        if sampler != "cmaes":
            raise UserError("tune: a generation-sized budget needs the cmaes sampler")
        config["popsize"] = popsize
        config["starts"] = 1 + len(extra)
    study = optuna.create_study(
        study_name=name or study_name(kind, robust),
        storage=storage,
        direction="minimize",
        load_if_exists=True,
        sampler=_sampler(sampler, seed, trials, first),
    )
    if not study.trials:
        study.set_user_attr("config", config)
        study.enqueue_trial(first)
        for x in extra:
            study.enqueue_trial(x)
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
            elif popsize is not None:
                asked = _generation(study, seed * 1_000_003 + done, popsize, trials - done)
            else:
                # within the 32 bits the samplers' generators take (the same seeds as ever
                # below seed 4295, where the product fits)
                reseed = (seed * 1_000_003 + done) % 2**32
                study.sampler = _sampler(sampler, reseed, trials, first)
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


def _journal_record(record) -> bool:
    return isinstance(record, dict) and "op_code" in record


def _generation(study, seed: int, popsize: int, left: int) -> list:
    """The next batch of a generation-sized search: its enqueued starts, or one generation of
    the current CMA-ES run (a new run, from the best trial, when the current one stalled)."""
    import optuna

    trials = study.get_trials(deepcopy=False)
    waiting = [t for t in trials if t.state == optuna.trial.TrialState.WAITING]
    if waiting:  # the starts, all in the first batch
        study.sampler = optuna.samplers.RandomSampler(seed=seed)  # unused: every param is fixed
        return [study.ask() for _ in waiting[:left]]
    run, stalled = restart_state(trials, popsize)
    run += stalled
    best = study.best_trial.params  # the mean of the first run and of every restart
    study.sampler = _restart_sampler(seed, best, popsize * 2**run, run)
    return [study.ask() for _ in range(min(popsize * 2**run, left))]


def runs_of(proto: Protocol, todo, trials: int, robust_trials: int) -> int:
    """The runs a list of (kind, robust) searches costs."""
    plants = len(proto.training())
    return sum(robust_trials * plants if r else trials for _, r in todo)


def finished(study) -> int:
    import optuna

    ok = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.FAIL)
    return sum(t.state in ok for t in study.get_trials(deepcopy=False))


STUDY_FILES = ("results.csv", "report.md", "test_set.png", "timings.json", "scenarios")


@contextmanager
def claimed(
    out: Path,
    resume: bool,
    overwrite: bool,
    what: str = "tune",
    record: Inputs | None = None,
    inputs=(),
) -> Iterator[Path]:
    """Hold ``out`` for a search (one writer per folder, ``logs.outdir``); yields the folder to
    write into. A folder that already holds a search is refused unless ``resume`` or
    ``overwrite`` (the new search is then built beside it, and replaces it whole at the end).
    ``record``: its inputs, written into the folder, and compared on a resume. A folder that
    holds another command's results, or one of ``inputs`` (the files read), is refused as well
    (``outdir.guard``). When the body
    ends without an error, ``manifest.json`` records the SHA-256 of every file of the folder
    (``logs.digests``); until then the folder has none."""
    out = Path(out)
    names = [JOURNAL, INPUTS, digests.MANIFEST, *(p.name for p in out.glob(JOURNAL + ".lock*"))]
    names += [p.name for p in out.glob("tuned*.toml")]  # a tune's winners
    if what == "study":
        names += STUDY_FILES
    flags = "--resume to go on with it, --overwrite to start again"
    with outdir.claim(out, names, f"a {what}", overwrite, resume, flags, what, inputs) as c:
        if record is not None:  # a resume of changed inputs is refused before any trial
            record.check(c.work, out, what, resumed=bool(c.present))
        # a torn journal is repaired, a garbage one refused, before the command says anything
        outdir.complete_records(c.work / JOURNAL, "a record of an Optuna journal", _journal_record)
        for stale in c.work.glob(JOURNAL + ".lock*"):  # a killed writer's: DIR's lock is ours
            stale.unlink(missing_ok=True)
        digests.drop_manifest(c.work)  # stale once the search goes on
        yield c.work
        digests.write_manifest(c.work)


def check_kinds(kinds: list[str]) -> None:
    """Each kind a built-in one or a loadable class, and each given once (a kind twice would
    search twice into one journal's study and report its winner twice)."""
    twice = next((k for k in kinds if kinds.count(k) > 1), None)
    if twice is not None:
        raise UserError(f"--kinds: {twice!r} is given twice (each kind once)")
    for kind in kinds:
        if kind not in KINDS and ":" not in kind:
            raise UserError(
                f"tune: --kinds: {kind!r} is not one of {', '.join(KINDS)} nor "
                "'package.module:Class' or 'file.py:Class'"
            )
        if ":" in kind:
            user_space(kind)  # a bad class or space is refused before any trial
