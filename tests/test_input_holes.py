"""Inputs and outputs that must not lose a file: each injected fault ends with exit code 2 and
one line on stderr, no traceback, and every file that existed before is byte for byte the same
after (issue 25: outputs over inputs or over another command's files, small input holes, a
batched controller's non-finite torque).

The commands run in this process (``cli.main``), which costs a few milliseconds where a fresh
interpreter costs a second of imports; a fault that escaped as an exception would fail the
test all the same."""

from __future__ import annotations

import hashlib
import math
import shutil
import signal
import sys
from pathlib import Path

import numpy as np
import pytest

import ioc_mujoco
from ioc_mujoco import api, cli
from ioc_mujoco.control.protocol import ControllerError
from ioc_mujoco.errors import UserError
from ioc_mujoco.logs import outdir

SHORT = ["--set", "duration=0.05"]
SPEC = 'name = "s"\nduration = 0.05\nseeds = [0]\n'


def snapshot(root: Path) -> dict[str, str]:
    """SHA-256 of every file under root but the lock (which holds the last writer's pid)."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(Path(root).rglob("*"))
        if p.is_file() and p.name != outdir.LOCK_NAME
    }


def run_cli(capsys, *argv) -> tuple[int, list[str], str]:
    """``ioc-mujoco ARGV`` in this process: its exit code, its stderr's lines (notes and
    warnings left out) and its stdout. The signal handlers and switch interval it sets are
    put back."""
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    interval = sys.getswitchinterval()
    capsys.readouterr()
    try:
        code = cli.main([str(a) for a in argv])
    except SystemExit as exc:  # the parser's errors
        code = exc.code
    finally:
        for s, h in handlers.items():
            signal.signal(s, h)
        sys.setswitchinterval(interval)
    said = capsys.readouterr()
    assert "Traceback" not in said.err, said.err
    lines = [
        x for x in said.err.splitlines() if x.strip() and "note:" not in x and "warning:" not in x
    ]
    return code, lines, said.out


def refused(capsys, root: Path, *argv, says: str) -> str:
    """Run ARGV in ``root``'s world; assert exit 2, one line containing ``says``, and every file
    under ``root`` unchanged (and none added)."""
    before = snapshot(root)
    code, lines, _ = run_cli(capsys, *argv)
    assert code == 2, lines
    assert len(lines) == 1, lines
    assert says in lines[0], lines[0]
    assert snapshot(root) == before
    return lines[0]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """Two short runs' folders and a one-run sweep's folder, made once, copied by each test."""
    base = tmp_path_factory.mktemp("made")
    api.simulate("default", duration=0.05, out=base / "r1")
    api.simulate("default", duration=0.05, seed=3, out=base / "r2")
    spec = base / "spec.toml"
    spec.write_text(SPEC + '[[case]]\nname = "a"\n')
    from ioc_mujoco.tools.sweep import sweep

    sweep(spec, base / "sw", workers=1, progress=False)
    return base


@pytest.fixture
def world(made, tmp_path, monkeypatch):
    """A copy of the made folders in tmp_path, the working directory."""
    for name in ("r1", "r2", "sw"):
        shutil.copytree(made / name, tmp_path / name)
    shutil.copy(made / "spec.toml", tmp_path / "spec.toml")
    monkeypatch.chdir(tmp_path)
    return tmp_path


# ---------------------------------------------------------------- outputs over inputs (item 5)


def test_folders_record_their_owner(world):
    assert (world / "r1" / outdir.OWNER_NAME).read_text() == "run\n"
    assert (world / "sw" / outdir.OWNER_NAME).read_text() == "sweep\n"
    assert outdir.owner(world / "r1") == "run" and outdir.owner(world / "sw") == "sweep"
    assert outdir.owner(world) is None


@pytest.mark.parametrize("overwrite", [(), ("--overwrite",)], ids=["plain", "overwrite"])
def test_replay_never_writes_over_its_own_log(capsys, world, overwrite):
    refused(
        capsys,
        world,
        "replay",
        "r1/run.mcap",
        "--rrd",
        "r1/run.mcap",
        *overwrite,
        says="r1/run.mcap: is this command's input",
    )


@pytest.mark.parametrize("target", ["r2/run.rrd", "r2/summary.json", "r2/new.rrd"])
def test_replay_into_another_runs_folder_is_refused(capsys, world, target):
    refused(
        capsys,
        world,
        "replay",
        "r1/run.mcap",
        "--rrd",
        target,
        says="r2 holds a run's results, not this log's; --overwrite",
    )


def test_replay_over_its_own_runs_recording_is_refused(capsys, world):
    refused(
        capsys,
        world,
        "replay",
        "r1/run.mcap",
        "--rrd",
        "r1/run.rrd",
        says="r1/run.rrd: is the run's own run.rrd; --overwrite replaces it",
    )


def test_replay_with_overwrite_writes_where_it_is_told(capsys, world):
    before = snapshot(world / "r2")
    code, lines, out = run_cli(
        capsys, "replay", "r1/run.mcap", "--rrd", "r2/run.rrd", "--overwrite"
    )
    assert code == 0, lines
    after = snapshot(world / "r2")
    assert after["run.rrd"] != before["run.rrd"]  # asked for: replaced
    assert {k: v for k, v in after.items() if k != "run.rrd"} == {
        k: v for k, v in before.items() if k != "run.rrd"
    }


def test_replay_beside_its_log_is_allowed(capsys, world):
    code, lines, _ = run_cli(capsys, "replay", "r1/run.mcap")
    assert code == 0, lines
    assert (world / "r1" / "run-replay.rrd").stat().st_size > 1000
    code, lines, _ = run_cli(capsys, "replay", "r1/run.mcap")  # a second replay replaces it
    assert code == 0, lines


def test_plot_never_writes_over_its_own_log(capsys, world):
    refused(
        capsys,
        world,
        "plot",
        "r1/run.mcap",
        "-o",
        "r1/run.mcap",
        "--overwrite",
        says="r1/run.mcap: is this command's input",
    )


def test_plot_to_a_name_that_is_no_figure_is_one_line(capsys, world):
    refused(capsys, world, "plot", "r1/run.mcap", "-o", "fig.mcap", says="not a figure's name")


def test_plot_into_another_runs_folder_is_refused(capsys, world):
    refused(
        capsys, world, "plot", "r1/run.mcap", "-o", "r2/run.png", says="r2 holds a run's results"
    )


def test_plot_writes_its_figure_whole_beside_its_log(capsys, world):
    code, lines, _ = run_cli(capsys, "plot", "r1/run.mcap")
    assert code == 0, lines
    assert (world / "r1" / "run.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (world / "r1" / "run.png.partial").exists()


@pytest.mark.parametrize(
    ("figure", "says"),
    [
        ("sw/results.csv", "sw/results.csv: is this command's input"),
        ("sw/results.png", "is the sweep's own results.png; --overwrite replaces it"),
        ("r1/fig.png", "r1 holds a run's results"),
        ("fig.mcap", "fig.mcap: not a figure's name"),
    ],
    ids=["over_results", "over_its_figure", "into_a_run", "not_a_figure"],
)
def test_a_tables_figure_is_checked_as_plots_is(capsys, world, figure, says):
    refused(capsys, world, "table", "sw/results.csv", "--figure", figure, says=says)


def test_a_tables_figure_beside_the_results_is_drawn(capsys, world):
    code, lines, out = run_cli(capsys, "table", "sw/results.csv", "--figure", "sw/fig.png")
    assert code == 0, lines
    assert "wrote sw/fig.png" in out and (world / "sw" / "fig.png").stat().st_size > 1000


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (("study", "--budget", "tiny", *SHORT, "--out", "sw"), "holds a sweep's results"),
        (("tune", "--trials", "1", *SHORT, "--out", "sw"), "holds a sweep's results"),
        (("run", *SHORT, "--out", "sw"), "holds a sweep's results"),
        (("sweep", "spec.toml", "--out", "r1"), "holds a run's results"),
        (("study", "--budget", "tiny", *SHORT, "--out", "r1"), "holds a run's results"),
    ],
    ids=["study_into_sweep", "tune_into_sweep", "run_into_sweep", "sweep_into_run", "study_run"],
)
def test_a_command_into_another_commands_folder_is_refused(capsys, world, argv, says):
    line = refused(capsys, world, *argv, says=says)
    assert "--overwrite" in line


def test_a_folder_of_figures_is_no_ones(capsys, world):
    # docs/results holds a test_set.png among its figures: not a study's folder
    figures = world / "figures"
    figures.mkdir()
    (figures / "test_set.png").write_bytes(b"png")
    shutil.copy(world / "sw" / "results.csv", figures / "results.csv")
    assert outdir.owner(figures) is None
    code, lines, _ = run_cli(capsys, "plot", "r1/run.mcap", "-o", "figures/fig1.png")
    assert code == 0, lines


def test_a_folder_without_a_marker_is_known_by_its_files(capsys, world):
    (world / "sw" / outdir.OWNER_NAME).unlink()
    refused(capsys, world, "run", *SHORT, "--out", "sw", says="holds a sweep's results")


def test_overwrite_replaces_another_commands_results_whole(capsys, world):
    code, lines, _ = run_cli(capsys, "run", *SHORT, "--out", "sw", "--overwrite")
    assert code == 0, lines
    names = {p.name for p in (world / "sw").iterdir()}
    assert names == {".lock", ".owner", "run.mcap", "run.rrd", "summary.json"}  # no sweep left
    assert outdir.owner(world / "sw") == "run"


def test_a_run_never_overwrites_the_log_it_runs(capsys, world):
    refused(
        capsys,
        world,
        "run",
        "--scenario",
        "r1/run.mcap",
        "--out",
        "r1",
        "--overwrite",
        says="the run would write over its own input r1/run.mcap",
    )


def test_a_sweep_never_overwrites_its_spec(capsys, world):
    shutil.copy(world / "spec.toml", world / "sw" / "results.csv")  # a spec under a result's name
    refused(
        capsys,
        world,
        "sweep",
        "sw/results.csv",
        "--out",
        "sw",
        "--overwrite",
        says="the sweep would write over its own input sw/results.csv",
    )


def test_the_api_refuses_the_same(world):
    before = snapshot(world)
    with pytest.raises(outdir.OutputError, match="holds a sweep's results"):
        api.simulate("default", duration=0.05, out=world / "sw")
    with pytest.raises(outdir.OutputError, match="would write over its own input"):
        api.simulate(str(world / "r1" / "run.mcap"), out=world / "r1", overwrite=True)
    assert snapshot(world) == before


# ---------------------------------------------------------------- small holes (item 7)


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (("sweep", "spec.toml", "--out", "o", "--workers", "-1"), "argument --workers"),
        (("sweep", "spec.toml", "--out", "o", "--workers", "0"), "argument --workers"),
        (("study", "--budget", "tiny", "--out", "o", "--workers", "-1"), "argument --workers"),
        (("tune", "--out", "o", "--workers", "0"), "argument --workers"),
        (("tune", "--out", "o", "--trials", "0"), "argument --trials"),
        (("tune", "--out", "o", "--robust-trials", "0"), "argument --robust-trials"),
        (("tune", "--out", "o", "--batch", "-2"), "argument --batch"),
        (("tune", "--out", "o", "--seed", "-1"), "argument --seed"),
        (("study", "--out", "o", "--seed", "-1"), "argument --seed"),
        (("study", "--out", "o", "--seed", str(2**32)), "argument --seed"),
        (("run", "--out", "o", "--viewer-port", "70000"), "argument --viewer-port"),
        (("tune", "--out", "o", "--kinds", "pd", "pid", "pd"), "--kinds: 'pd' is given twice"),
        (("study", "--out", "o", "--kinds", "pd", "pd"), "--kinds: 'pd' is given twice"),
        (("tune", "--out", "o", "--tunings", "robust", "robust"), "each tuning once"),
    ],
    ids=[
        "sweep_workers_-1",
        "sweep_workers_0",
        "study_workers_-1",
        "tune_workers_0",
        "tune_trials_0",
        "tune_robust_trials_0",
        "tune_batch_-2",
        "tune_seed_-1",
        "study_seed_-1",
        "study_seed_2^32",
        "run_viewer_port",
        "tune_kind_twice",
        "study_kind_twice",
        "tune_tuning_twice",
    ],
)
def test_a_count_out_of_range_is_one_line(capsys, world, argv, says):
    refused(capsys, world, *argv, says=says)
    assert not (world / "o").exists()


def test_the_library_refuses_non_positive_counts(world):
    from ioc_mujoco.tools.sweep import sweep
    from ioc_mujoco.tools.tuning import Evaluator

    with pytest.raises(UserError, match="workers must be a whole number >= 1"):
        sweep(world / "spec.toml", world / "o", workers=-1)
    with pytest.raises(UserError, match="workers must be a whole number >= 1"):
        Evaluator("local", 0)
    with pytest.raises(UserError, match="threads: must be a whole number >= 1"):
        ioc_mujoco.simulate_batch(["default"], threads=-1)
    assert not (world / "o").exists()


def test_a_tune_seed_beyond_4294_runs_past_its_first_batch(capsys, world):
    # the sampler is re-seeded from seed * 1_000_003 + trials done, once past 2**32
    argv = ("tune", "--kinds", "pd", "--tunings", "nominal", "--trials", "2", "--batch", "1")
    code, lines, out = run_cli(capsys, *argv, "--seed", "5000", *SHORT, "--out", "t")
    assert code == 0, lines
    assert "tuned_pd: objective" in out and (world / "t" / "tuned_pd.toml").exists()


NOT_UTF8 = b'name = "\xff\xfe"\n'


def test_a_sweep_spec_not_in_utf8_is_one_line(capsys, world):
    (world / "bad.toml").write_bytes(NOT_UTF8)
    refused(capsys, world, "sweep", "bad.toml", "--out", "o", says="not a text file in UTF-8")


def test_a_sweep_spec_that_is_a_folder_is_one_line(capsys, world):
    (world / "adir").mkdir()
    refused(capsys, world, "sweep", "adir", "--out", "o", says="cannot read it: Is a directory")


@pytest.mark.parametrize(
    ("design", "says"),
    [
        (
            '[[case]]\nname = "a"\n[[case]]\nname = "a"\nset = ["seed=2"]\n',
            "name 'a' is given to two",
        ),
        ("[grid]\nseed = [1, 2, 1]\n", "grid.seed: the value 1 appears twice"),
    ],
    ids=["case_names", "grid_values"],
)
def test_a_sweep_that_would_make_a_run_twice_is_one_line(capsys, world, design, says):
    (world / "twice.toml").write_text(SPEC + design)
    refused(capsys, world, "sweep", "twice.toml", "--out", "o", says=says)
    assert not (world / "o").exists()


def test_a_sweep_with_a_seed_twice_is_one_line(capsys, world):
    (world / "twice.toml").write_text(SPEC.replace("[0]", "[0, 1, 0]"))
    refused(capsys, world, "sweep", "twice.toml", "--out", "o", says="seeds: 0 appears twice")


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (("run", "--scenario", "bad.toml", "--out", "o"), "scenario 'bad.toml': cannot read"),
        (("run", "--scenario", "based.toml", "--out", "o"), "scenario 'bad.toml': cannot read"),
        (("run", "--chain", "bad.toml", *SHORT, "--out", "o"), "chain: cannot read bad.toml"),
        (("check", "bad.toml"), "scenario 'bad.toml': cannot read"),
    ],
    ids=["scenario", "base", "chain", "check"],
)
def test_a_toml_file_not_in_utf8_is_one_line(capsys, world, argv, says):
    (world / "bad.toml").write_bytes(NOT_UTF8)
    (world / "based.toml").write_text('base = "bad.toml"\n')
    refused(capsys, world, *argv, says=says)


def test_an_override_not_in_utf8_is_one_line(capsys, world):
    # a byte that is not UTF-8 on the command line arrives as a lone surrogate
    refused(
        capsys,
        world,
        "run",
        *SHORT,
        "--set",
        "name=\udcff",
        "--out",
        "o",
        says="override 'name=\\udcff': not UTF-8 text",
    )
    assert not (world / "o").exists()


def test_a_torn_log_as_a_scenario_is_said_as_such(capsys, world):
    log = world / "r1" / "run.mcap"
    torn = world / "r1" / "run.mcap.partial"  # what a killed run leaves
    torn.write_bytes(log.read_bytes()[: log.stat().st_size // 2])
    refused(
        capsys,
        world,
        "run",
        "--scenario",
        torn,
        "--out",
        "o",
        says="a torn log, the .partial file a killed writer left",
    )


def test_a_log_under_another_name_is_read_as_a_log(capsys, world):
    shutil.copy(world / "r1" / "run.mcap", world / "log.bin")
    code, lines, out = run_cli(capsys, "run", "--scenario", "log.bin", "--out", "o")
    assert code == 0, lines
    assert "output" in out and (world / "o" / "run.mcap").exists()


GARBAGE = bytes(range(256)) * 12


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (("replay", "junk.mcap"), "not an MCAP file"),
        (("plot", "junk.mcap"), "not an MCAP file"),
        (("run", "--scenario", "junk.mcap", "--out", "o"), "not an MCAP file"),
        (("run", "--model", "junk.xml", "--out", "o"), "--model: cannot parse junk.xml"),
        (("table", "junk.csv"), "table: junk.csv: cannot read it"),
        (("sweep", "junk.toml", "--out", "o"), "not a text file in UTF-8"),
        (("tune", "--scenario", "junk.toml", "--out", "o"), "scenario 'junk.toml': cannot read"),
        (("study", "--model", "junk.xml", "--out", "o"), "--model: cannot parse junk.xml"),
        (("margins", "--scenario", "junk.toml"), "scenario 'junk.toml': cannot read"),
        (("check", "junk.mcap"), "not an MCAP file"),
    ],
    ids=[
        "replay",
        "plot",
        "run_log",
        "run_model",
        "table",
        "sweep",
        "tune",
        "study",
        "margins",
        "check",
    ],
)
def test_a_garbage_input_is_one_line(capsys, world, argv, says):
    for name in ("junk.mcap", "junk.xml", "junk.csv", "junk.toml"):
        (world / name).write_bytes(GARBAGE)
    refused(capsys, world, *argv, says=says)
    assert not (world / "o").exists() or not any((world / "o").iterdir())


# ---------------------------------------------------------------- batched controllers (item 8)


class BatchPD:
    """A batched PD that answers NaN for arm ``bad`` from step ``at`` on."""

    batched = True

    def __init__(self, bad=None, at=0):
        self.bad, self.at, self.k = bad, at, 0

    def reset(self, arms):
        self.k = 0

    def __call__(self, t, q, dq, q_ref, dq_ref):
        u = 400.0 * (q_ref - q) + 40.0 * (dq_ref - dq)
        if self.bad is not None and self.k >= self.at:
            u[self.bad] = [math.nan, 0.0]
        self.k += 1
        return u


def test_a_batched_controllers_nan_is_a_controller_error():
    ss = [api.resolve("default", duration=0.05, seed=i) for i in range(3)]
    with pytest.raises(ControllerError) as info:
        ioc_mujoco.simulate_batch(ss, controller=BatchPD(bad=1, at=20))
    assert str(info.value) == (
        "controller BatchPD: returned non-finite torques [nan, 0.0] for arm 1 at step 20 "
        "(t = 0.02 s)"
    )
    assert isinstance(info.value, UserError)  # the CLI's one line and exit 2


def test_a_nan_for_an_arm_that_ended_is_no_error():
    # arm 1 leaves its speed bound at once; the NaN the controller answers for it afterwards
    # is ignored, as its torques are, and the other arms run to their end
    ss = [api.resolve("default", duration=0.05, seed=i) for i in range(3)]
    ss[1] = api.resolve(ss[1], overrides=["plant.max_speed=1e-9"])
    pd = BatchPD(bad=1, at=10)
    runs = ioc_mujoco.simulate_batch(ss, controller=pd)
    assert runs[1].diverged_at is not None and runs[1].diverged_at < 10
    assert [r.diverged_at for r in (runs[0], runs[2])] == [None, None]
    assert runs[0].steps == ss[0].steps


BATCHED = """
import math
import numpy as np

class NanPD:
    batched = True
    def __init__(self, at=0):
        self.at = at
    def reset(self, arms):
        self.k = 0
    def __call__(self, t, q, dq, q_ref, dq_ref):
        u = 400.0 * (q_ref - q) + 40.0 * (dq_ref - dq)
        if self.k >= self.at:
            u[:, 0] = math.nan
        self.k += 1
        return u
"""


def test_a_batched_controllers_nan_in_a_run_is_exit_2(capsys, world):
    (world / "nanpd.py").write_text(BATCHED)
    kind = ["--set", 'control.kind="nanpd.py:NanPD"', "--set", "control.params={at = 5}"]
    code, lines, _ = run_cli(capsys, "run", *SHORT, *kind, "--out", "o", "--no-rrd")
    assert code == 2 and len(lines) == 1, lines
    assert lines[0].startswith("ioc-mujoco: controller NanPD: returned non-finite torques [nan,")
    assert "diverged" not in lines[0]


def test_a_batched_controllers_nan_in_a_sweep_is_an_error_row(capsys, world):
    (world / "nanpd.py").write_text(BATCHED)
    sets = '["control.kind=\\"nanpd.py:NanPD\\"", "control.params={at = 5}"]'
    spec = SPEC.replace("[0]", "[0, 1]") + f"[controllers.nan]\nset = {sets}\n"
    (world / "nan.toml").write_text(spec)
    # two workers: the runs of one batched class go in lockstep under one object
    code, lines, _ = run_cli(capsys, "sweep", "nan.toml", "--out", "o", "--workers", "2")
    assert code == 0, lines
    import csv

    with open(world / "o" / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["status"] for r in rows] == ["error", "error"]  # not "diverged"
    assert all("non-finite torques" in r["error"] for r in rows)


def test_the_vector_env_and_envs_refuse_bad_counts():
    from ioc_mujoco.env import TrackingVectorEnv

    with pytest.raises(UserError, match="threads must be a positive integer"):
        TrackingVectorEnv(2, overrides=["duration=0.01"], threads=0)
    with pytest.raises(UserError, match="autoreset_mode must be one of next_step"):
        TrackingVectorEnv(2, overrides=["duration=0.01"], autoreset_mode="sometimes")
    np.testing.assert_equal(
        TrackingVectorEnv(2, overrides=["duration=0.01"], autoreset_mode="same_step")
        .metadata["autoreset_mode"]
        .name,
        "SAME_STEP",
    )
