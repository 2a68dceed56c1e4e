"""The command line as users expect it: --debug anywhere, --version, a description per command,
help on every option and positional with its default, and a summary whose window line is right
for a run that diverged."""

import argparse
import subprocess
import sys
from importlib.metadata import version

import pytest

from ioc_mujoco import cli

CLI = [sys.executable, "-m", "ioc_mujoco"]
COMMANDS = (
    "run",
    "replay",
    "plot",
    "sweep",
    "table",
    "check",
    "tune",
    "study",
    "margins",
    "bench",
    "verify",
)


def _commands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


def test_the_top_help_lists_every_command_in_plain_words():
    done = subprocess.run(CLI + ["--help"], capture_output=True, text=True)
    assert done.returncode == 0
    text = done.stdout
    assert "``" not in text and "thin over" not in text
    for name in COMMANDS:
        assert f"\n    {name} " in text, name
    assert "Exit codes: 0 success; 2 bad input" in text
    assert set(_commands(cli.build_parser())) == set(COMMANDS)


def test_version_names_the_packages_figures_depend_on():
    done = subprocess.run(CLI + ["--version"], capture_output=True, text=True)
    assert done.returncode == 0
    line = done.stdout.strip()
    assert "\n" not in line and line.startswith("ioc-mujoco ")
    for dist in ("mujoco", "numpy", "rerun-sdk", "mcap"):
        assert f"{dist} {version(dist)}" in line


def test_every_command_has_a_description_and_every_argument_a_help():
    for name, parser in _commands(cli.build_parser()).items():
        assert parser.description and len(parser.description) > 40, name
        for action in parser._actions:
            assert action.help, (name, action.dest)


def _help(parser) -> str:
    return " ".join(parser.format_help().split())  # as one line, whatever the wrapping


def test_defaults_are_shown_and_set_says_it_repeats():
    commands = _commands(cli.build_parser())
    run = _help(commands["run"])
    assert "(default: auto)" in run  # --engine
    assert "(default: 9876)" in run  # --viewer-port
    assert "(default: default)" in run  # --scenario
    assert "(default: None)" not in run and "(default: False)" not in run
    assert "repeat it for more" in run
    assert "repeat it for more" in _help(commands["check"])
    tune = _help(commands["tune"])
    assert "(default: 1000)" in tune and "(default: cmaes)" in tune and "(default: 0)" in tune
    assert "(default: nominal robust)" in tune and "overwrite the shipped scenarios" in tune
    assert "(default: 5)" in _help(commands["bench"])


@pytest.mark.parametrize("where", ["before", pytest.param("after", marks=pytest.mark.slow)])
def test_debug_is_taken_before_or_after_the_command(tmp_path, where):
    bad = ["check", "--set", "plant.payload_mass=-1"]
    args = ["--debug", *bad] if where == "before" else [*bad, "--debug"]
    done = subprocess.run(CLI + args, capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode != 0 and "Traceback" in done.stderr
    plain = subprocess.run(CLI + bad, capture_output=True, text=True, cwd=tmp_path)
    assert plain.returncode == 2 and "Traceback" not in plain.stderr
    assert len(plain.stderr.strip().splitlines()) == 1
    assert cli.build_parser().parse_args(["run"]).debug is False


def _summary(**changes) -> dict:
    base = {
        "rms_error_window_s": [5.0, 20.0],
        "rms_error_rad": [0.001, 0.002],
        "diverged": False,
        "interrupted": False,
        "duration_s": 20.0,
    }
    return {**base, **changes}


def test_the_window_line_of_runs_that_did_not_reach_it():
    assert cli.window_line(_summary()) == ("RMS error [5, 20] s (rad)", "0.001  0.002")
    # diverged at 0.234 s, before a window from 5 s: the summary holds [5, 0.234]
    before = _summary(
        rms_error_window_s=[5.0, 0.234], rms_error_rad=[None, None], diverged=True, duration_s=0.234
    )
    assert cli.window_line(before) == (
        "RMS error from 5 s (rad)",
        "none: the run diverged at t = 0.234 s, before the window",
    )
    inside = _summary(rms_error_window_s=[5.0, 7.5], diverged=True, duration_s=7.5)
    assert cli.window_line(inside) == (
        "RMS error [5, 7.5] s (rad)",
        "0.001  0.002  (window cut: the run diverged at t = 7.5 s)",
    )
    stopped = _summary(rms_error_window_s=[5.0, 6.0], interrupted=True, duration_s=6.0)
    assert cli.window_line(stopped)[1].endswith("(window cut: the run was interrupted at t = 6 s)")


def test_a_diverged_runs_summary_says_where_it_diverged(tmp_path):
    """The paper's own gains diverge at step 234 (tests/test_kernel.py)."""
    done = subprocess.run(
        CLI + ["run", "--scenario", "paper", "--out", "o", "--no-rrd"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert done.returncode == 3, done.stderr
    assert "RMS error from 5 s (rad)" in done.stdout
    assert "none: the run diverged at t = 0.234 s, before the window" in done.stdout
    assert "[5, 0.234]" not in done.stdout
