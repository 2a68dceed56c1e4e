"""``ioc-mujoco sweep SPEC.toml --out DIR``: many runs over scenario fields x controllers x seeds.

``spec`` reads a spec into its runs, ``runs`` makes one run and its row, ``executors`` says
where the runs go, ``protocol`` is a sweep's course into its folder, ``report`` what it writes
(results.csv, timings.csv, results.png), ``tables`` what ``ioc-mujoco table`` prints of a
results.csv, and ``cli`` the commands. Their public names are gathered here.
"""

from .cli import main_sweep, main_table
from .executors import die_with_parent
from .protocol import SWEEP_FILES, sweep
from .report import META, TIMING, plot_results
from .runs import check_runs, row_of, run_one, scenario_of
from .spec import RunSpec, load_spec

__all__ = [
    "META",
    "SWEEP_FILES",
    "TIMING",
    "RunSpec",
    "check_runs",
    "die_with_parent",
    "load_spec",
    "main_sweep",
    "main_table",
    "plot_results",
    "row_of",
    "run_one",
    "scenario_of",
    "sweep",
]
