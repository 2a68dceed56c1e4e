"""Injected faults of output folders and logs, and the clear outcome of each.

Folders: a re-run into a folder that holds a run, two writers at once, a second sweep into a
sweep's folder. Disks: full mid-run (a small tmpfs, when the tests run as root), a read-only
folder for a replay. Files: an MCAP torn after its second chunk, one digit changed in the
scenario metadata or in the attached model.xml, a damaged chunk, data section or summary. The
CRCs are checked against the public ``mcap`` reader and against the format's definitions,
computed here from the bytes.
"""

import contextlib
import csv
import json
import os
import re
import shutil
import subprocess
import sys
import threading
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.stream_reader import CRCValidationError, StreamReader

import ioc_mujoco
from ioc_mujoco.errors import LogError
from ioc_mujoco.logs import outdir, rerun_log, rerun_wait
from ioc_mujoco.logs.mcap_read import read_log

CLI = [sys.executable, "-m", "ioc_mujoco"]
RERUN = shutil.which("rerun") or os.path.join(os.path.dirname(sys.executable), "rerun")
ROOT = os.geteuid() == 0
MAGIC = b"\x89MCAP0\r\n"


def cli(*args, timeout=300):
    return subprocess.run(
        CLI + [str(a) for a in args], capture_output=True, text=True, timeout=timeout
    )


def one_line(done) -> str:
    """The last stderr line; the run's own lines are warnings and notes, never a traceback."""
    assert "Traceback" not in done.stderr, done.stderr
    lines = [x for x in done.stderr.strip().splitlines() if x.startswith("ioc-mujoco: ")]
    errors = [x for x in lines if "note:" not in x and "warning:" not in x]
    assert len(errors) == 1, done.stderr
    return errors[0]


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """A 3 s run's folder (MCAP only) and the run's Result."""
    out = tmp_path_factory.mktemp("clean")
    result = ioc_mujoco.simulate("default", duration=3.0, out=out, rrd=False)
    return out / "run.mcap", result


def copy_of(path: Path, tmp_path: Path, name="run.mcap") -> Path:
    target = tmp_path / name
    shutil.copyfile(path, target)
    return target


# ----------------------------------------------------------------------- output folders


def test_a_second_run_into_a_folder_is_refused_and_overwrite_leaves_no_old_file(tmp_path):
    out = tmp_path / "o"
    assert cli("run", "--duration", "1", "--out", out).returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.name != outdir.LOCK_NAME}
    assert {"run.mcap", "run.rrd", "summary.json"} <= set(before)
    again = cli("run", "--duration", "0.5", "--out", out)
    assert again.returncode == 2
    line = one_line(again)
    assert "holds a run already" in line and "--overwrite" in line
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.name in before} == before
    over = cli("run", "--duration", "0.5", "--out", out, "--overwrite", "--no-rrd")
    assert over.returncode == 0, over.stderr
    assert not (out / "run.rrd").exists()  # the old run's recording does not stay beside
    assert read_log(out / "run.mcap").summary["steps"] == 500
    assert not [p for p in out.iterdir() if p.name.endswith(outdir.PARTIAL)]


def test_the_api_refuses_too_and_overwrite_removes_the_old_files(tmp_path):
    ioc_mujoco.simulate("default", duration=0.5, out=tmp_path)
    with pytest.raises(outdir.OutputError, match="holds a run already"):
        ioc_mujoco.simulate("default", duration=0.5, out=tmp_path, rrd=False)
    assert (tmp_path / "run.rrd").exists()
    ioc_mujoco.simulate("default", duration=0.2, out=tmp_path, rrd=False, overwrite=True)
    assert not (tmp_path / "run.rrd").exists()
    assert read_log(tmp_path / "run.mcap").summary["steps"] == 200


SLOW_RUN = """
import sys, time
import ioc_mujoco
slow = lambda block: time.sleep(0.5)  # a slow observer: the run takes about 3 s
ioc_mujoco.simulate("default", duration=5.0, out=sys.argv[1], observers=(slow,))
"""


def test_two_runs_into_one_folder_the_second_is_refused_the_first_intact(tmp_path, capsys):
    from ioc_mujoco.cli import main

    out = tmp_path / "o"
    first = subprocess.Popen(
        [sys.executable, "-c", SLOW_RUN, str(out)], stderr=subprocess.PIPE, text=True
    )
    deadline = time.monotonic() + 60
    while not outdir.partial(out / "run.mcap").exists():  # the first run is writing
        assert time.monotonic() < deadline and first.poll() is None
        time.sleep(0.02)
    assert not (out / "run.mcap").exists()  # the name appears only once the file is whole
    code = main(["run", "--duration", "1", "--out", str(out), "--overwrite"])
    err = capsys.readouterr().err.strip().splitlines()
    assert first.poll() is None, "the first run ended before the second was tried"
    assert code == 2 and f"pid {first.pid}" in err[-1] and "another ioc-mujoco process" in err[-1]
    assert first.wait(timeout=60) == 0, first.stderr.read()
    log = read_log(out / "run.mcap")
    assert not log.recovered and log.summary["steps"] == 5000 and len(log.steps) == 5001
    with open(out / "run.mcap", "rb") as f:  # the public reader, chunk CRCs checked
        reader = make_reader(f, validate_crcs=True)
        messages = sum(1 for _ in reader.iter_messages())
        assert messages == reader.get_summary().statistics.message_count
    assert messages == sum(log.counts.values())
    assert subprocess.run([RERUN, "rrd", "verify", str(out / "run.rrd")]).returncode == 0


SPEC = """
name = "{name}"
duration = 0.3
seeds = [0]
[controllers]
pd = {{ scenario = "tuned_pd" }}
[grid]
"plant.payload_mass" = {values}
"""


def _spec(tmp_path, name, values) -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(SPEC.format(name=name, values=values))
    return path


def _rows(out: Path) -> list[str]:
    return (out / "results.csv").read_text().splitlines()[1:]


@pytest.mark.slow  # seven CLI sweeps; the fast sibling below calls sweep() in this process
def test_a_second_sweep_into_a_sweep_folder_is_refused_and_resume_goes_on(tmp_path):
    big = _spec(tmp_path, "big", "[0.0, 0.5, 1.0]")
    small = _spec(tmp_path, "small", "[2.0]")
    out = tmp_path / "o"
    assert cli("sweep", big, "--out", out, "--workers", "1").returncode == 0
    first = (out / "results.csv").read_text()
    assert len(_rows(out)) == 3
    for spec in (big, small):  # the same spec or another: refused, the results unchanged
        done = cli("sweep", spec, "--out", out, "--workers", "1")
        assert done.returncode == 2 and "holds a sweep already" in one_line(done)
        assert (out / "results.csv").read_text() == first
    other = cli("sweep", small, "--out", out, "--workers", "1", "--resume")
    assert other.returncode == 2 and "another spec" in one_line(other)
    resumed = cli("sweep", big, "--out", out, "--workers", "1", "--resume")
    assert resumed.returncode == 0 and "3 already done" in resumed.stderr
    assert (out / "results.csv").read_text() == first
    replaced = cli("sweep", small, "--out", out, "--workers", "1", "--overwrite")
    assert replaced.returncode == 0 and len(_rows(out)) == 1


def test_a_sweep_into_a_folder_that_holds_one_is_refused_in_process(tmp_path):
    """The slow test's refusal, through sweep() in this process and before any run."""
    from ioc_mujoco.tools.sweep import sweep

    out = tmp_path / "o"
    out.mkdir()
    (out / "results.csv").write_text("kept\n")
    with pytest.raises(outdir.OutputError, match="holds a sweep already"):
        sweep(_spec(tmp_path, "big", "[0.0]"), out, workers=1, progress=False)
    assert (out / "results.csv").read_text() == "kept\n"


@pytest.mark.slow  # tests/test_studies.py::test_sweep_records_failures_and_resumes is fast
def test_resume_finishes_a_sweep_cut_short(tmp_path):
    big = _spec(tmp_path, "big", "[0.0, 0.5, 1.0]")
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    assert cli("sweep", big, "--out", whole, "--workers", "1").returncode == 0
    assert cli("sweep", big, "--out", cut, "--workers", "1").returncode == 0
    # the journal of a sweep killed after its first run: one row, no results.csv yet
    rows = (cut / "results.csv").read_text().splitlines()
    (cut / "results.csv").unlink()
    with open(whole / "results.csv", newline="") as f:
        first = next(csv.DictReader(f))
    (cut / "partial.jsonl").write_text(json.dumps(first) + "\n")
    done = cli("sweep", big, "--out", cut, "--workers", "1", "--resume")
    assert done.returncode == 0 and "1 already done" in done.stderr
    assert len((cut / "results.csv").read_text().splitlines()) == len(rows) == 4


# ---------------------------------------------------------------------------- full disks


@contextlib.contextmanager
def tmpfs(path: Path, size: str, options: str = ""):
    """A small tmpfs at ``path`` (root only), unmounted at the end whatever happens."""
    if not ROOT or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root")
    path.mkdir(parents=True, exist_ok=True)
    opts = f"size={size}" + (f",{options}" if options else "")
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(path)], capture_output=True, text=True
    )
    if mounted.returncode:
        pytest.skip(f"cannot mount a tmpfs: {mounted.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def _fill(folder: Path) -> None:
    """Write zeros into folder/filler until the file system is full."""
    with contextlib.suppress(OSError), open(folder / "filler", "wb", buffering=0) as f:
        while True:
            f.write(b"\0" * (1 << 16))


@pytest.mark.parametrize("which", ["both", "rrd only"])
def test_a_disk_that_fills_mid_run_ends_it_with_one_line_and_a_readable_mcap(tmp_path, which):
    with tmpfs(tmp_path / "disk", "64m") as disk:
        out = disk / "o"
        args = ["run", "--duration", "60", "--out", str(out)]
        args += ["--no-mcap"] if which == "rrd only" else []
        proc = subprocess.Popen(
            CLI + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        watched = outdir.partial(out / ("run.rrd" if which == "rrd only" else "run.mcap"))
        deadline = time.monotonic() + 60
        while not watched.exists() or watched.stat().st_size < 200_000:
            assert time.monotonic() < deadline and proc.poll() is None, proc.communicate()
            time.sleep(0.01)
        _fill(disk)  # the disk is full from now on
        _, err = proc.communicate(timeout=120)
        done = subprocess.CompletedProcess(args, proc.returncode, "", err)
        assert done.returncode == 2, err
        line = one_line(done)
        # with both logs on, whichever file meets the full disk first is the one named: the
        # MCAP as a rule, the .rrd when Rerun opens its stream (and writes its blueprint) late
        names = ("run.rrd",) if which == "rrd only" else ("run.mcap", "run.rrd")
        assert any(line.startswith(f"ioc-mujoco: cannot write {out / n}:") for n in names), line
        assert not (out / "summary.json").exists()
        (disk / "filler").unlink()  # room again for the replay below
        if which == "rrd only":
            assert "truncated" in line
            verify = subprocess.run(
                [RERUN, "rrd", "verify", str(out / "run.rrd")], capture_output=True
            )
            assert verify.returncode != 0  # what was found is what Rerun's own check finds
            return
        log = read_log(out / "run.mcap")  # readable up to the point where the disk filled
        assert 1000 <= len(log.steps) < 60_001
        assert np.array_equal(log.steps, np.arange(len(log.steps)))
        ref = ioc_mujoco.simulate(
            "default", duration=len(log.steps) / 1000, overrides=["evaluation.window=[0.0, inf]"]
        )
        np.testing.assert_array_equal(log.arrays["q"], ref.q[: len(log.steps)])
        assert cli("replay", out / "run.mcap", "--rrd", tmp_path / "r.rrd").returncode == 0


def test_a_rerun_writer_that_stops_answering_ends_the_run_in_one_line(tmp_path, monkeypatch):
    """Rerun 0.41's file sink can wait forever on a writer thread that a full disk stopped
    (seen as a hung run under load): every call that waits on it is given a time limit."""

    class Stalled:  # a stream whose flush waits on a writer that will never answer
        disconnected = False

        def flush(self):
            threading.Event().wait()

        def disconnect(self):
            self.disconnected = True

    monkeypatch.setattr(rerun_wait, "RERUN_WAIT_S", 0.2)
    rrd = tmp_path / "run.rrd"
    outdir.partial(rrd).write_bytes(b"RRF2 part of a recording")
    start = time.monotonic()
    with pytest.raises(outdir.LogWriteError) as caught:
        rerun_log.finish(Stalled(), rrd)
    assert time.monotonic() - start < 5
    assert str(caught.value).startswith(f"cannot write {rrd}: Rerun's writer stopped answering")
    assert rrd.read_bytes() == b"RRF2 part of a recording"  # kept, under its name
    assert not outdir.partial(rrd).exists()
    assert rerun_wait.bounded(lambda: 7, rrd) == 7
    with pytest.raises(ZeroDivisionError):  # a call's own error is its own
        rerun_wait.bounded(lambda: 1 / 0, rrd)


def read_only(target: Path):
    """A folder no one may write: a read-only tmpfs for root (who writes through permission
    bits), a folder without write bits for anyone else."""
    if ROOT:
        return tmpfs(target, "1m", "ro")
    target.mkdir()
    target.chmod(0o555)
    return contextlib.nullcontext(target)


def test_replay_into_a_read_only_folder_is_one_line(clean, tmp_path):
    path, _ = clean
    with read_only(tmp_path / "ro") as target:
        done = cli("replay", path, "--rrd", target / "x.rrd")
        assert done.returncode == 2
        line = one_line(done)
        assert f"cannot write {target / 'x.rrd'}" in line
        assert "Read-only" in line or "Permission denied" in line
        assert not list(target.iterdir())


def test_a_run_into_a_read_only_folder_is_one_line(tmp_path):
    with read_only(tmp_path / "ro") as target:
        done = cli("run", "--duration", "0.5", "--out", target / "o")
        assert done.returncode == 2
        assert f"cannot write {target / 'o'}" in one_line(done)


# ------------------------------------------------------------------ torn and altered files


def _chunk_ends(path: Path) -> list[int]:
    """Where each chunk (with its message index) ends, from the public reader's index."""
    with open(path, "rb") as f:
        index = make_reader(f).get_summary().chunk_indexes
    return [c.chunk_start_offset + c.chunk_length + c.message_index_length for c in index]


def test_a_file_torn_after_its_second_chunk_is_recovered_alike_by_replay_and_plot(clean, tmp_path):
    path, result = clean
    torn = tmp_path / "torn.mcap"
    torn.write_bytes(path.read_bytes()[: _chunk_ends(path)[1]])
    rep = cli("replay", torn, "--rrd", tmp_path / "torn.rrd")
    plot = cli("plot", torn, "-o", tmp_path / "torn.png")
    assert rep.returncode == plot.returncode == 0, rep.stderr + plot.stderr
    warn = [x for x in rep.stderr.splitlines() if "warning" in x]
    assert warn and warn == [x for x in plot.stderr.splitlines() if "warning" in x]
    assert "truncated" in warn[0] and "recovered 1000 states, up to step 999" in warn[0]
    assert (tmp_path / "torn.png").stat().st_size > 10_000
    assert subprocess.run([RERUN, "rrd", "verify", str(tmp_path / "torn.rrd")]).returncode == 0
    log = read_log(torn)
    np.testing.assert_array_equal(log.arrays["q"], result.q[:1000])
    assert np.isnan(log.arrays["xhat"]).all()  # its topic's first chunk was cut away


def _flip_digit(data: bytes, after: bytes) -> bytes:
    """The file with the first digit after ``after`` changed (same length, still parses)."""
    start = data.index(after) + len(after)
    m = re.compile(rb"[0-9]").search(data, start)
    k = m.start()
    return data[:k] + bytes([ord("0") + (data[k] - ord("0") + 1) % 10]) + data[k + 1 :]


@pytest.mark.parametrize(
    "where, needle, expected",
    [
        ("scenario", b"amplitude = ", "metadata 'scenario' fails its CRC"),
        ("model", b'<joint name="joint1"', "attachment 'model.xml' fails its CRC"),
    ],
)
def test_a_changed_digit_is_found_by_replay_plot_and_rerun(
    clean, tmp_path, where, needle, expected
):
    path, _ = clean
    bad = tmp_path / "bad.mcap"
    data = path.read_bytes()
    assert needle in data, needle
    bad.write_bytes(_flip_digit(data, needle))
    with pytest.raises(LogError, match=expected):
        read_log(bad)
    for args in (
        ["replay", bad, "--rrd", tmp_path / "x.rrd"],
        ["plot", bad],
        ["run", "--scenario", bad, "--out", tmp_path / "again"],
    ):
        done = cli(*args)
        assert done.returncode == 2, (args, done.stderr)
        line = one_line(done)
        assert expected in line and "altered" in line
    assert not (tmp_path / "x.rrd").exists() and not (tmp_path / "again").exists()
    with open(bad, "rb") as f, pytest.raises(CRCValidationError):  # the public reader agrees
        for _ in StreamReader(f, validate_crcs=True).records:  # (DataEnd's CRC)
            pass


def test_an_altered_message_index_fails_the_data_section_crc(clean, tmp_path):
    path, _ = clean
    data = bytearray(path.read_bytes())
    k = _chunk_ends(path)[0] - 3  # inside the first message index: no other CRC covers it
    data[k] ^= 0x01
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogError, match="the data section fails its CRC"):
        read_log(bad)
    done = cli("replay", bad, "--rrd", tmp_path / "x.rrd")  # found at the end of the file
    assert done.returncode == 2 and "the data section fails its CRC" in one_line(done)
    assert not list(tmp_path.glob("x.rrd*"))  # the replay's recording is not left behind


def test_a_full_disk_before_the_run_is_refused_in_one_line(tmp_path):
    with tmpfs(tmp_path / "disk", "4m") as disk:
        _fill(disk)
        done = cli("run", "--duration", "1", "--out", disk / "o")
        assert done.returncode == 2 and "MB free" in one_line(done)


def test_runs_without_out_get_folders_of_their_own(tmp_path):
    first = outdir.fresh(tmp_path / "default-20260101-000000")
    second = outdir.fresh(tmp_path / "default-20260101-000000")
    assert first.name == "default-20260101-000000" and second.name.endswith("-000000-2")
    assert first.is_dir() and second.is_dir() and not list(second.iterdir())


def test_a_damaged_chunk_keeps_the_chunks_before_it(clean, tmp_path):
    path, result = clean
    ends = _chunk_ends(path)
    data = bytearray(path.read_bytes())
    with open(path, "rb") as f:
        third = make_reader(f).get_summary().chunk_indexes[8]  # the second block's first chunk
    data[third.chunk_start_offset + third.chunk_length - 10] ^= 0xFF  # its compressed records
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    log = read_log(bad)
    assert log.recovered and log.problem.startswith("damaged")
    assert len(log.steps) == 1000 and ends[7] < third.chunk_start_offset + 1
    np.testing.assert_array_equal(log.arrays["q"], result.q[:1000])
    done = cli("plot", bad, "-o", tmp_path / "x.png")
    assert done.returncode == 0 and "damaged" in done.stderr and "recovered 1000" in done.stderr


def test_a_damaged_summary_section_is_a_warning_the_data_whole(clean, tmp_path):
    path, result = clean
    data = bytearray(path.read_bytes())
    summary_start = int.from_bytes(data[-8 - 4 - 16 : -8 - 4 - 8], "little")
    data[summary_start + 40] ^= 0x01
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    log = read_log(bad)
    assert log.recovered and "summary section" in log.problem
    np.testing.assert_array_equal(log.arrays["q"], result.q)


# ---------------------------------------------------------------------------- the CRCs


def _records(data: bytes):
    """(opcode, start, content) of each record, walked from the format's framing alone."""
    k = len(MAGIC)
    while k < len(data) - len(MAGIC):
        opcode, length = data[k], int.from_bytes(data[k + 1 : k + 9], "little")
        yield opcode, k, data[k + 9 : k + 9 + length]
        k += 9 + length


def test_every_crc_of_the_format_is_filled_and_holds(clean):
    """Recomputed here from the MCAP specification: chunks, attachments, data section (DataEnd)
    and summary (footer); then the public reader, which checks chunks and the data section."""
    path, _ = clean
    data = path.read_bytes()
    kinds = {}
    for opcode, start, content in _records(data):
        kinds[opcode] = kinds.get(opcode, 0) + 1
        if opcode == 0x06:  # Chunk: CRC of the uncompressed records
            import zstandard

            size = int.from_bytes(content[16:24], "little")
            crc = int.from_bytes(content[24:28], "little")
            n = int.from_bytes(content[28:32], "little")
            assert content[32 : 32 + n] == b"zstd"
            records = zstandard.ZstdDecompressor().decompress(
                content[40 + n :], max_output_size=size
            )
            assert crc != 0 and crc == zlib.crc32(records)
        elif opcode == 0x09:  # Attachment: CRC of every field before it
            crc = int.from_bytes(content[-4:], "little")
            assert crc != 0 and crc == zlib.crc32(content[:-4])
        elif opcode == 0x0F:  # DataEnd: CRC of every byte before the record
            crc = int.from_bytes(content[:4], "little")
            assert crc != 0 and crc == zlib.crc32(data[:start])
        elif opcode == 0x02:  # Footer: CRC of the summary section and the footer up to it
            summary_start = int.from_bytes(content[:8], "little")
            crc = int.from_bytes(content[16:20], "little")
            assert crc != 0 and crc == zlib.crc32(data[summary_start : start + 9 + 16])
    assert kinds[0x06] > 10 and kinds[0x09] >= 1 and kinds[0x0F] == 1 and kinds[0x02] == 1
    with open(path, "rb") as f:
        assert sum(1 for _ in StreamReader(f, validate_crcs=True).records) > 10


def test_logs_without_crcs_still_read(clean, tmp_path):
    """A file whose optional CRCs are 0 (another writer's, or an older one's) is read."""
    path, result = clean
    data = bytearray(path.read_bytes())
    for opcode, start, _ in _records(bytes(data)):
        if opcode == 0x0F:
            data[start + 9 : start + 13] = bytes(4)
        elif opcode == 0x02:
            data[start + 9 + 16 : start + 9 + 20] = bytes(4)
    old = tmp_path / "old.mcap"
    old.write_bytes(bytes(data))
    log = read_log(old)
    assert not log.recovered
    np.testing.assert_array_equal(log.arrays["q"], result.q)


def test_the_lock_is_held_for_the_run_and_released_after(tmp_path):
    with outdir.locked(tmp_path), pytest.raises(outdir.OutputError, match=f"pid {os.getpid()}"):
        ioc_mujoco.simulate("default", duration=0.1, out=tmp_path)
    ioc_mujoco.simulate("default", duration=0.1, out=tmp_path)  # released: it runs
    assert (tmp_path / "run.mcap").exists()


def test_the_partial_name_helper_commits_atomically(tmp_path):
    path = outdir.write_text(tmp_path / "a.json", "{}\n")
    assert path.read_text() == "{}\n" and not outdir.partial(path).exists()


def test_a_recording_that_cannot_open_on_a_full_disk_is_a_write_error(tmp_path):
    """Rerun writes the blueprint when its stream opens: a disk already full fails there, and
    that is one line naming the file, as for any other write."""
    from ioc_mujoco.logs.outdir import LogWriteError
    from ioc_mujoco.logs.rerun_log import RerunSink

    def full():
        raise RuntimeError("Failed to encode LogMsg: Failed to write: No space left on device")

    rrd = tmp_path / "run.rrd"
    sink = RerunSink(full, None, ("j1",), 0.001, rrd=rrd)
    with pytest.raises(LogWriteError, match=f"cannot write {rrd}: Failed to encode"):
        sink(None)
    other = RerunSink(
        lambda: (_ for _ in ()).throw(RuntimeError("bad blueprint")), None, ("j1",), 0.001, rrd=rrd
    )
    with pytest.raises(RuntimeError, match="bad blueprint"):  # not a write: left as it is
        other(None)
