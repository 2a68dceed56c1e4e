"""``ioc-mujoco verify DIR``: a run, sweep, study or tune folder checked file by file.

Each file is checked against the digest its folder records (``logs.digests``: summary.json
of a run, manifest.json of a sweep, study or tune), each MCAP file by its own CRCs
(``mcap_read.check_log``) and each .rrd by ``rerun rrd verify`` where the ``rerun`` command
is installed. A run folder inside the folder (a sweep's ``runs/<id>/``) is checked too.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import UserError
from ..logs import digests, outdir
from ..logs.mcap_read import check_log

EXIT_OK, EXIT_WRONG = 0, 1
# what marks a folder as one ioc-mujoco writes, and which kind (the first that matches)
KINDS = (
    ("run", (digests.SUMMARY, "run.mcap", "run.rrd", "run.mcap.partial", "run.rrd.partial")),
    ("study", ("report.md",)),
    ("sweep", ("results.csv", "partial.jsonl", "timings.csv")),
    ("tune", ("journal.log",)),
    ("sweep, study or tune", (digests.MANIFEST,)),
)
RRD_TIMEOUT_S = 60.0  # and one more second per 20 MB: the reader's pace, with room
ANSI = re.compile(r"\x1b\[[0-9;]*m")


@dataclass
class Checked:
    """One file's outcome: what is wrong with it (empty: nothing) and what was checked."""

    path: Path
    wrong: list[str] = field(default_factory=list)
    done: list[str] = field(default_factory=list)
    absent: str | None = None  # why no digest was compared

    def line(self) -> str:
        if self.wrong:
            return f"{self.path}: WRONG: {'; '.join(self.wrong)}"
        how = list(self.done) + ([f"no digest: {self.absent}"] if self.absent else [])
        return f"{self.path}: ok ({', '.join(how)})"


def kind_of(folder: Path) -> str | None:
    """ "run", "sweep", "study", "tune", or None for a folder no ioc-mujoco command wrote."""
    for kind, markers in KINDS:
        if any((folder / m).exists() for m in markers):
            return kind
    return None


def rerun_command() -> str | None:
    """The ``rerun`` command of this environment (beside its Python first), or None."""
    here = Path(sys.executable).parent / "rerun"
    return str(here) if here.is_file() else shutil.which("rerun")


def rrd_problem(path: Path, rerun: str) -> str | None:
    """What ``rerun rrd verify`` finds wrong with a recording, or None."""
    timeout = RRD_TIMEOUT_S + path.stat().st_size / 20e6
    try:
        done = subprocess.run(
            [rerun, "rrd", "verify", str(path)],
            capture_output=True,
            text=True,
            errors="replace",
            timeout=timeout,
            stdin=subprocess.DEVNULL,
        )
    except subprocess.TimeoutExpired:
        return f"rerun rrd verify did not finish in {timeout:.0f} s"
    except OSError as exc:
        return f"rerun rrd verify could not start: {exc.strerror or exc}"
    if done.returncode == 0:
        return None
    said = [ANSI.sub("", ln).strip() for ln in (done.stderr + "\n" + done.stdout).splitlines()]
    said = [ln for ln in said if ln and not ln.startswith("Error: Verification failed")]
    if not said:
        return f"rerun rrd verify: exit code {done.returncode}"
    why = said[0].removeprefix("Error: ").replace(f'"{path}"', "").replace(" -- skipping", "")
    kept: list[str] = []  # Rerun repeats a cause at each level of its chain: once each here
    for part in why.split(": "):
        if part.strip() and part.strip() not in kept:
            kept.append(part.strip())
    return "rerun rrd verify: " + ": ".join(kept)


def run_folders(folder: Path) -> list[Path]:
    """The run folders below ``folder`` (those holding a summary.json), not below each other."""
    found = []
    for p in sorted(folder.iterdir()):
        if p.is_dir() and not p.is_symlink():
            found += [p] if (p / digests.SUMMARY).is_file() else run_folders(p)
    return found


def check_file(c: Checked, rerun: str | None) -> None:
    """The file's own checks: an MCAP file's CRCs, a recording's ``rerun rrd verify``."""
    if c.path.suffix == ".mcap":
        problem = check_log(c.path)
        if problem:
            c.wrong.append(f"MCAP: {problem}")
        else:
            c.done.append("MCAP CRCs")
    elif c.path.suffix == ".rrd":
        problem = rrd_problem(c.path, rerun) if rerun else None
        if problem:
            c.wrong.append(problem)
        else:
            c.done.append("rerun rrd verify" if rerun else "rerun rrd verify skipped: no rerun")


def check_record(c: Checked, rec: digests.Record) -> None:
    """The record itself (summary.json, manifest.json): readable, its seal intact."""
    if rec.unreadable:
        c.wrong.append(f"{rec.unreadable}: no digest below can be trusted")
    elif rec.intact is False:
        c.wrong.append("its entries fail its seal (sha256): edited or damaged after it was written")
    elif rec.intact:
        c.done.append("its seal")
    elif c.absent is None and not c.done:
        c.absent = "no seal (written before digests existed)"


def check_folder(folder: Path, rerun: str | None, out: dict[Path, Checked]) -> None:
    """Add the outcome of every file of ``folder`` (and of the run folders below it) to
    ``out``; a run's summary.json that a sweep's manifest records is one entry, both checks."""
    rec = digests.recorded(folder)
    if rec.name:
        check_record(out.setdefault(folder / rec.name, Checked(folder / rec.name)), rec)
    if rec.files is None:
        absent = (
            f"{rec.name} records none (written before digests existed)"
            if rec.name and not rec.unreadable
            else f"{rec.name} is unreadable"
            if rec.name
            else "the folder has no summary.json or manifest.json (its command did not finish)"
        )
    files = rec.files or {}
    names = set(digests.folder_files(folder, rec.name or digests.MANIFEST)) | set(files)
    for name in sorted(names):
        c = out.setdefault(folder / name, Checked(folder / name))
        if not c.path.is_file():
            c.wrong.append(f"missing (its digest is in {rec.name})")
            continue
        entry = files.get(name)
        if rec.files is None:
            c.absent = absent
        elif not isinstance(entry, dict):
            c.absent = f"not in {rec.name}: not written by its command"
        else:
            problem = digests.compare(c.path, entry, rec.name)
            if problem:
                c.wrong.append(problem)
            else:
                c.done.append("SHA-256")
        check_file(c, rerun)
    for p in sorted(folder.iterdir()):
        if p.name.endswith(outdir.PARTIAL):
            out[p] = Checked(p, wrong=["unfinished: its writer was stopped before closing it"])
    for sub in run_folders(folder):
        check_folder(sub, rerun, out)


def verify(folder: str | Path) -> tuple[str, list[Checked]]:
    """The folder's kind and the outcome of each of its files; UserError for a folder that
    does not exist or that no ioc-mujoco command wrote."""
    folder = Path(folder)
    if not folder.exists():
        raise UserError(f"verify: {folder}: no such folder")
    if not folder.is_dir():
        raise UserError(f"verify: {folder}: not a folder (give the run, sweep or study folder)")
    kind = kind_of(folder)
    if kind is None:
        raise UserError(
            f"verify: {folder}: not a run, sweep, study or tune folder (no summary.json, "
            "manifest.json, run.mcap, results.csv or journal.log)"
        )
    out: dict[Path, Checked] = {}
    check_folder(folder, rerun_command(), out)
    return kind, list(out.values())


def main_verify(args) -> int:
    """Print one line per file and a summary line; 0 when all is well, 1 otherwise."""
    folder = Path(args.dir)
    kind, checked = verify(folder)
    for c in checked:
        print(c.line())
    wrong = sum(bool(c.wrong) for c in checked)
    absent = sum(c.absent is not None and not c.wrong for c in checked)
    verdict = f"{wrong} wrong" if wrong else "all ok"
    note = f"; {absent} without a recorded digest" if absent else ""
    files = f"{len(checked)} file{'s' if len(checked) != 1 else ''}"
    print(f"verify {folder} ({kind}): {files}, {verdict}{note}")
    return EXIT_WRONG if wrong else EXIT_OK
