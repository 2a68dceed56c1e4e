"""``ioc-mujoco tune [--model ARM.xml] [--scenario S] [--set P=V] [--kinds ...] [--out DIR]``
(Optuna, the ``studies`` extra).

Without ``--write`` the winners are written as full scenario files into the output folder
(``run --scenario DIR/tuned_<kind>.toml`` runs one). ``--write`` (the Pelican only) replaces the
shipped ``scenarios/tuned*.toml``, each ``base = "default"`` with its control and identifier
tables.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ...errors import UserError
from .evaluator import Evaluator
from .progress import Progress
from .protocol import JOURNAL, KINDS, check_kinds, claimed, protocol, runs_of, tune
from .report import scenario_name, write_scenario, write_winner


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
    if len(set(tunings)) != len(tunings):
        raise UserError(f"tune: --tunings: {' '.join(tunings)}: each tuning once")
    if write and not proto.pelican:
        raise UserError(
            f"tune: --write replaces the shipped two-link scenarios; the winners on "
            f"{proto.label} go to --out"
        )
    folder = Path(out) if out else Path("tunes") / f"{proto.label}-{time.strftime('%Y%m%d-%H%M%S')}"
    record = proto.inputs()  # a --resume with any of these changed is refused
    for kind in kinds:
        if kind.partition(":")[0].endswith(".py"):
            record.file("controller file", kind.partition(":")[0])
    for name, value in (
        ("--kinds", list(kinds)),
        ("--tunings", list(tunings)),
        ("--trials", trials),
        ("--robust-trials", robust_trials),
        ("--seed", seed),
        ("--batch", batch),
        ("--sampler", sampler),
    ):
        record.setting(name, value)
    with claimed(folder, resume, overwrite, record=record, inputs=(scenario, model)) as work:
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
                    journal=work / JOURNAL,
                    evaluator=evaluator,
                )
                best = 10**study.best_value * 1e3
                path = write_winner(proto, kind, robust, study, work, n, seed, sampler)
                path = folder / path.relative_to(work)  # where it is once the tune ends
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
