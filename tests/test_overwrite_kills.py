"""``--overwrite`` is atomic: the new results are built beside the old ones and swapped in
whole, so a command killed at any moment leaves its folder holding the complete old results or
the complete new ones, never a mix; what a killed swap left beside it is finished or removed by
the next command (``outdir.recover``)."""

import contextlib
import hashlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ioc_mujoco import api, cli
from ioc_mujoco.logs import outdir

ROOT = Path(__file__).resolve().parents[1]
VERTICAL = str(ROOT / "tests" / "data" / "arms" / "vertical.xml")
MCAP_MAGIC = b"\x89MCAP0\r\n"
PNG_END = b"IEND\xaeB`\x82"


def files(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` but the lock and the swap's marker: path -> sha256."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file() and p.name not in (outdir.LOCK_NAME, outdir.DONE):
            out[str(p.relative_to(folder))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def siblings(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.parent.iterdir() if p.name.startswith(folder.name + "."))


# ------------------------------------------------------------- the swap and its recovery


def _old(folder: Path) -> dict[str, str]:
    folder.mkdir()
    (folder / "results.csv").write_text("old\n")
    (folder / "runs").mkdir()
    (folder / "runs" / "a.txt").write_text("old a\n")
    return files(folder)


def _claim(folder: Path, **kw):
    return outdir.claim(folder, ("results.csv", "runs", "report.md"), "a sweep", **kw)


def test_an_overwrite_builds_beside_and_swaps_in_whole(tmp_path):
    out = tmp_path / "o"
    _old(out)
    (out / "notes.md").write_text("mine\n")  # not a result: it stays
    with _claim(out, overwrite=True) as c:
        assert c.replacing and c.work == tmp_path / f"o.new-{os.getpid()}"
        (c.work / "results.csv").write_text("new\n")
        (c.work / "report.md").write_text("new report\n")
        assert (out / "results.csv").read_text() == "old\n"  # untouched until the end
    assert files(out) == files_of(
        {"results.csv": "new\n", "report.md": "new report\n", "notes.md": "mine\n"}
    )
    assert siblings(out) == [] and not (out / outdir.DONE).exists()


def files_of(texts: dict[str, str]) -> dict[str, str]:
    return {k: hashlib.sha256(v.encode()).hexdigest() for k, v in sorted(texts.items())}


def test_an_interrupted_overwrite_keeps_the_old_results(tmp_path):
    out = tmp_path / "o"
    before = _old(out)
    with (
        pytest.raises(KeyboardInterrupt, match="keeps its old results"),
        _claim(out, overwrite=True) as c,
    ):
        (c.work / "results.csv").write_text("new\n")
        raise KeyboardInterrupt
    assert files(out) == before and siblings(out) == []
    with pytest.raises(ValueError), _claim(out, overwrite=True) as c:  # an error: the same
        (c.work / "results.csv").write_text("new\n")
        raise ValueError("boom")
    assert files(out) == before and siblings(out) == []


def test_a_stopped_run_overwrite_keeps_the_old_run(tmp_path):
    """A run stopped (Ctrl-C, SIGTERM: its StopFlag) while it replaces a run: the old one
    stays, and the interruption says so."""
    from ioc_mujoco.run.engine import StopFlag

    out = tmp_path / "r"
    api.simulate("default", duration=0.1, out=out)
    before = files(out)
    flag = StopFlag()
    flag.set = True  # stopped at once: the overwrite is abandoned
    with pytest.raises(KeyboardInterrupt, match=f"{out} keeps its old results"):
        api.simulate("default", duration=0.2, seed=3, out=out, overwrite=True, stop=flag)
    assert files(out) == before and siblings(out) == []


def _interrupting(*args, **kw):
    raise KeyboardInterrupt


def test_ctrl_c_during_a_sweep_overwrite_keeps_the_old_sweep(tmp_path, monkeypatch, capsys):
    from ioc_mujoco.tools.sweep import executors

    spec = tmp_path / "s.toml"
    spec.write_text(SWEEP.format(values="[0.0]"))
    out = tmp_path / "o"
    assert cli.main(["sweep", str(spec), "--out", str(out), "--workers", "1"]) == 0
    before = files(out)
    spec.write_text(SWEEP.format(values="[0.5]"))
    monkeypatch.setattr(executors, "run_one", _interrupting)  # Ctrl-C in its first run
    capsys.readouterr()
    argv = ["sweep", str(spec), "--out", str(out), "--workers", "1", "--overwrite"]
    assert cli.main(argv) == 130
    err = capsys.readouterr().err.strip().splitlines()
    said = f"ioc-mujoco: interrupted; {out} keeps its old results (the unfinished new ones were"
    assert err[-1] == said + " removed)"
    assert files(out) == before and siblings(out) == []


def _dead_sibling(out: Path, kind: str, pid: int = 999_999_999) -> Path:
    p = outdir.sibling(out, kind, pid)
    p.mkdir()
    (p / outdir.LOCK_NAME).write_text(f"{pid}\n")
    return p


def test_a_resume_after_a_killed_overwrite_goes_on_with_the_old_sweep(tmp_path, capsys):
    """The next command into DIR removes the unfinished build, says so, and resumes the old
    sweep to the same bytes."""
    spec = tmp_path / "s.toml"
    spec.write_text(SWEEP.format(values="[0.0]"))
    out = tmp_path / "o"
    assert cli.main(["sweep", str(spec), "--out", str(out), "--workers", "1"]) == 0
    before = files(out)
    build = _dead_sibling(out, outdir.NEW)
    (build / "partial.jsonl").write_text('{"run_id": "half')  # what a SIGKILL left
    capsys.readouterr()
    assert cli.main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--resume"]) == 0
    notes = [x for x in capsys.readouterr().err.splitlines() if "keeps its old results" in x]
    assert len(notes) == 1 and build.name in notes[0]
    assert files(out) == before and siblings(out) == []


def test_recover_removes_an_unfinished_build(tmp_path, capsys):
    out = tmp_path / "o"
    before = _old(out)
    build = _dead_sibling(out, outdir.NEW)
    (build / "results.csv").write_text("half")
    notes = outdir.recover(out)
    assert len(notes) == 1 and "keeps its old results" in notes[0]
    assert capsys.readouterr().err.count("\n") == 1
    assert files(out) == before and siblings(out) == []


def test_recover_finishes_a_swap_killed_before_it_began(tmp_path):
    out = tmp_path / "o"
    _old(out)
    build = _dead_sibling(out, outdir.NEW)
    (build / "results.csv").write_text("new\n")
    (build / outdir.DONE).touch()  # whole: the swap may put it in place
    assert "finished the replacement" in outdir.recover(out)[0]
    assert files(out) == files_of({"results.csv": "new\n"}) and siblings(out) == []
    assert not (out / outdir.DONE).exists()


def test_recover_finishes_a_swap_killed_between_its_two_renames(tmp_path):
    out = tmp_path / "o"
    _old(out)
    aside = outdir.sibling(out, outdir.OLD, 999_999_999)
    out.rename(aside)  # the first rename of a swap without RENAME_EXCHANGE
    build = _dead_sibling(out, outdir.NEW)
    (build / "results.csv").write_text("new\n")
    (build / outdir.DONE).touch()
    assert "finished the replacement" in outdir.recover(out)[0]
    assert files(out) == files_of({"results.csv": "new\n"}) and siblings(out) == []


def test_recover_puts_back_old_results_set_aside(tmp_path):
    out = tmp_path / "o"
    before = _old(out)
    out.rename(outdir.sibling(out, outdir.OLD, 999_999_999))
    assert "put back the old results" in outdir.recover(out)[0]
    assert files(out) == before and siblings(out) == []


def test_recover_finishes_a_swap_killed_after_it(tmp_path):
    """Killed after the exchange: DIR holds the marked new build, the old results beside."""
    out = tmp_path / "o"
    old = _dead_sibling(out, outdir.NEW)
    (old / "results.csv").write_text("old\n")
    out.mkdir()
    (out / "results.csv").write_text("new\n")
    (out / outdir.DONE).touch()
    assert "finished the replacement" in outdir.recover(out)[0]
    assert files(out) == files_of({"results.csv": "new\n"}) and siblings(out) == []
    assert not (out / outdir.DONE).exists()


def test_a_swap_without_rename_exchange_goes_through_two_renames(tmp_path, monkeypatch):
    monkeypatch.setattr(outdir, "_exchange", lambda a, b: False)
    out = tmp_path / "o"
    _old(out)
    with _claim(out, overwrite=True) as c:
        (c.work / "results.csv").write_text("new\n")
    assert files(out) == files_of({"results.csv": "new\n"}) and siblings(out) == []


def test_a_live_overwrite_beside_the_folder_is_not_touched(tmp_path):
    out = tmp_path / "o"
    before = _old(out)
    with _claim(out, overwrite=True) as c:
        (c.work / "results.csv").write_text("new\n")
        with pytest.raises(outdir.OutputError, match="is replacing this folder"), _claim(out):
            pass
        out.rename(outdir.sibling(out, outdir.OLD))  # between the two renames of a swap
        with pytest.raises(outdir.OutputError, match=r"pid \d+\) is replacing this folder"):
            outdir.recover(out)
        outdir.sibling(out, outdir.OLD).rename(out)
        assert files(out) == before
    assert files(out) == files_of({"results.csv": "new\n"})


# -------------------------------------------------------------- killed at random moments

SWEEP = """
name = "kills"
duration = 0.2
seeds = [0]
[controllers]
pd = {{ scenario = "tuned_pd" }}
[grid]
"plant.payload_mass" = {values}
"""

# Runs every command forked from one process that has imported the package, so that a
# moment is spent in the command rather than in Python's start-up.
ZYGOTE = r"""
import json, os, sys
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot, optuna, rerun
from ioc_mujoco import cli, api
from ioc_mujoco.run import kernel
from ioc_mujoco.tools import study, sweep, tuning
kernel.load()
study.protocol.MARGINS = False  # the study's margins table: a second of runs, no file of its own
print("ready", flush=True)
for line in sys.stdin:
    argv = json.loads(line)
    t0 = os.times().elapsed
    pid = os.fork()
    if pid == 0:
        os.setpgid(0, 0)
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 1)
        os.dup2(null, 2)
        code = 1
        try:
            code = cli.main(argv)
        finally:
            os._exit(code)
    print(pid, flush=True)
    _, status = os.waitpid(pid, 0)
    print(json.dumps([status, os.times().elapsed - t0]), flush=True)
"""


class Zygote:
    def __init__(self, cwd: Path):
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MPLBACKEND="Agg")
        self.p = subprocess.Popen(
            [sys.executable, "-c", ZYGOTE],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            cwd=cwd,
            env=env,
        )
        assert self.p.stdout.readline().strip() == "ready"

    def run(self, argv: list[str], kill_after: float | None = None) -> tuple[int, float]:
        """Run a command; SIGKILL it (and its workers) ``kill_after`` s after it began.
        Returns its wait status and its wall time."""
        self.p.stdin.write(json.dumps([str(a) for a in argv]) + "\n")
        self.p.stdin.flush()
        pid = int(self.p.stdout.readline())
        if kill_after is not None:
            time.sleep(kill_after)
            with contextlib.suppress(ProcessLookupError, PermissionError):  # it had ended
                os.killpg(pid, signal.SIGKILL)
        status, wall = json.loads(self.p.stdout.readline())
        return status, wall

    def close(self):
        self.p.stdin.close()
        self.p.wait(timeout=30)


def _check_rrd(path: Path) -> bool:
    from ioc_mujoco.logs.rerun_stream import rrd_problem

    return rrd_problem(path) is None


def _check_jsonl(path: Path) -> bool:
    return all(json.loads(line) for line in path.read_text().splitlines())


# What may differ from one run of a command to the next (wall times, dates), and how such a
# file is seen to be whole; every other file must equal the reference's byte for byte.
def _check_manifest(path: Path) -> bool:
    """A whole manifest: every file it names is in the folder with the digest it records (it
    holds the digests of files with wall times, so its own bytes vary from run to run)."""
    import hashlib

    files = json.loads(path.read_text())["files"]
    return bool(files) and all(
        hashlib.sha256((path.parent / rel).read_bytes()).hexdigest() == rec["sha256"]
        for rel, rec in files.items()
    )


WHOLE = {
    "manifest.json": _check_manifest,
    "run.mcap": lambda p: p.read_bytes()[:8] == p.read_bytes()[-8:] == MCAP_MAGIC,
    "run.rrd": _check_rrd,
    "summary.json": lambda p: "wall_time_s" in json.loads(p.read_text()),
    "timings.csv": lambda p: len(p.read_text().splitlines()) > 1,
    "timings.json": lambda p: "total" in json.loads(p.read_text()),
    "results.png": lambda p: p.read_bytes().endswith(PNG_END),
    "journal.log": _check_jsonl,
}


def _commands(tmp_path: Path) -> dict[str, tuple[list[str], list[str]]]:
    """Each command's old results (argv) and the overwrite that replaces them."""
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text(SWEEP.format(values="[0.0, 0.5]"))
    b.write_text(SWEEP.format(values="[1.0, 1.5, 2.0]"))
    arm = ["--model", VERTICAL, "--set", "duration=1.0", "--workers", "1"]
    tune = [*arm, "--kind", "pd", "--tunings", "nominal", "--trials", "3", "--batch", "3"]
    return {
        "run": (
            ["run", "--set", "duration=0.2"],
            ["run", "--set", "duration=0.2", "--seed", "3", "--overwrite"],
        ),
        "sweep": (["sweep", a, "--workers", "1"], ["sweep", b, "--workers", "1", "--overwrite"]),
        "study": (
            ["study", *arm, "--budget", "tiny", "--kinds", "pd"],
            ["study", *arm, "--budget", "tiny", "--kinds", "pd", "--seed", "1", "--overwrite"],
        ),
        "tune": (["tune", *tune], ["tune", *tune, "--seed", "1", "--overwrite"]),
    }


MOMENTS = 20  # per command


def _exchanges(tmp_path: Path) -> bool:
    """Whether this file system swaps two folders in one step (then DIR is whole even before
    the next command recovers what a kill left)."""
    a, b = tmp_path / "xa", tmp_path / "xb"
    a.mkdir()
    b.mkdir()
    try:
        return outdir._exchange(a, b)
    finally:
        a.rmdir()
        b.rmdir()


@pytest.mark.slow  # about 80 s: 80 kills
def test_an_overwrite_killed_at_any_moment_leaves_the_old_results_or_the_new(tmp_path):
    stages = ("killed", "recovered") if _exchanges(tmp_path) else ("recovered",)
    zygote = Zygote(tmp_path)
    rng = random.Random(25)
    seen: dict[str, dict[str, int]] = {}
    try:
        for name, (old_argv, new_argv) in _commands(tmp_path).items():
            old = tmp_path / f"{name}-old"
            t_setup = time.perf_counter()
            status, _ = zygote.run([*old_argv, "--out", old])
            assert status == 0, name
            old_files = files(old)
            ref = tmp_path / f"{name}-new"
            shutil.copytree(old, ref)
            status, life = zygote.run([*new_argv, "--out", ref])
            assert status == 0, name
            ref_files = files(ref)
            assert set(ref_files) != set(old_files) or ref_files != old_files
            counts = seen.setdefault(name, {"old": 0, "new": 0, "life": round(life, 2)})
            counts["setup"] = round(time.perf_counter() - t_setup, 1)
            t_cmd = time.perf_counter()
            for k in range(MOMENTS):  # one moment in each twentieth of the command's life
                out = tmp_path / f"{name}-{k}"
                shutil.copytree(old, out)
                delay = life * (k + rng.random()) / MOMENTS
                zygote.run([*new_argv, "--out", out], kill_after=delay)
                for stage in stages:
                    if stage == "recovered":
                        outdir.recover(out)
                        assert siblings(out) == [], (name, k)
                        assert not (out / outdir.DONE).exists()
                    now = files(out)
                    if now == old_files:
                        state = "old"
                    else:
                        assert set(now) == set(ref_files), (name, k, stage, sorted(now))
                        for f, digest in now.items():
                            base = Path(f).name
                            if base in WHOLE:
                                assert WHOLE[base](out / f), (name, k, f)
                            else:
                                assert digest == ref_files[f], (name, k, f)
                        state = "new"
                counts[state] += 1
                shutil.rmtree(out)
            counts["wall"] = round(time.perf_counter() - t_cmd, 1)
    finally:
        zygote.close()
    print("moments that left the old results or the new:", seen)
    for name, counts in seen.items():
        assert counts["old"] + counts["new"] == MOMENTS
        assert counts["old"] > 0, name  # the moments span the command's life
