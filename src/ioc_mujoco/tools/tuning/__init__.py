"""Fair gain searches on any arm: every controller kind, the same budget and objective, two ways.

``protocol`` holds what is run (the arm's protocol, the objective, the search), ``evaluator``
where the runs go, ``progress`` the lines on stderr, ``report`` the winners' scenario files and
``cli`` ``ioc-mujoco tune``. Their public names are gathered here.
"""

from .cli import main_tune
from .evaluator import Evaluator
from .progress import Progress
from .protocol import (
    BASE,
    FAILED_RMS,
    JOURNAL,
    KINDS,
    PLATEAU,
    SHORT,
    STALL,
    START,
    TRAINING,
    Protocol,
    check_kinds,
    claimed,
    finished,
    population,
    protocol,
    restart_state,
    run_of,
    runs_of,
    score,
    space,
    study_name,
    tune,
    user_space,
)
from .report import scenario_name, write_scenario, write_winner

__all__ = [
    "BASE",
    "FAILED_RMS",
    "JOURNAL",
    "KINDS",
    "PLATEAU",
    "SHORT",
    "STALL",
    "START",
    "TRAINING",
    "Evaluator",
    "Progress",
    "Protocol",
    "check_kinds",
    "claimed",
    "finished",
    "main_tune",
    "population",
    "protocol",
    "restart_state",
    "run_of",
    "runs_of",
    "scenario_name",
    "score",
    "space",
    "study_name",
    "tune",
    "user_space",
    "write_scenario",
    "write_winner",
]
