"""The fair study on one arm (``ioc-mujoco study --model ARM --out DIR``).

Every controller kind tuned nominally and robustly with the same budget (``tuning.tune``, one
journal for all of them, so an interrupted study goes on), the starting design and the winners
run on the test set neither tuning saw, an ablation of the neural controller (its winner's law
with the starting design's identifier), and:

- ``DIR/report.md``: the tables and a verdict in plain words generated from the numbers, the
  budgets, seeds and search dimensions;
- ``DIR/results.csv``: one row per test run;
- ``DIR/test_set.png``: the worst joint's RMS error per case and controller;
- ``DIR/convergence.png``: each search's best objective so far against its trials;
- ``DIR/scenarios/*.toml``: the winners, as scenarios ``run --scenario`` takes;
- ``DIR/timings.json``: wall times, kept apart so that the same seed gives the same
  report.md, results.csv and scenarios, byte for byte.

With ``--seeds K`` every kind is searched K times (seeds N, N + 1, ...), each seed's winners
run the test set, and the report gives medians and ranges over the seeds.

``protocol`` holds what is run (the budgets, the searches, the seeds), ``report`` what is
written of it (report.md, results.csv, the figures), ``spread`` the report of several seeds,
``paired`` the paired tests between kinds, ``stats`` Wilcoxon's signed-rank test, ``cli``
``ioc-mujoco study``. Their public names are gathered here.
"""

from .cli import main_study
from .protocol import BUDGETS, IDENTIFIER_FIELDS, Entry, identifier_of, row_of, run_study
from .report import (
    IDENTIFICATION_BOUND,
    METRICS,
    SHORT_NAMES,
    _fmt,
    figure,
    kind_name,
    read_rows,
    report_md,
    table,
    verdict,
    write_csv,
)

__all__ = [
    "BUDGETS",
    "IDENTIFICATION_BOUND",
    "IDENTIFIER_FIELDS",
    "METRICS",
    "SHORT_NAMES",
    "Entry",
    "_fmt",
    "figure",
    "identifier_of",
    "kind_name",
    "main_study",
    "read_rows",
    "report_md",
    "row_of",
    "run_study",
    "table",
    "verdict",
    "write_csv",
]
