"""Output folders that are never mixed: one writer at a time, no silent replacement, and files
that appear under their names only once written.

A folder is locked (``fcntl.flock`` on ``DIR/.lock``, which holds the writer's pid) for as long
as a run, sweep or tune writes it; a second writer is refused at once. A folder that already
holds results is refused unless the caller overwrites (its old files are removed first, so none
of them is left beside the new ones) or resumes. Files are written as ``NAME.partial`` and
renamed to ``NAME`` when closed: a ``.partial`` file is what a killed writer left.

Each folder also records the command that owns it (``DIR/.owner``: run, env, sweep, tune or
study). A command refuses a folder that holds another command's results unless it overwrites
them (they are removed too), and never writes over one of its own inputs (``guard``); replay
and plot check their single output file the same way (``guard_file``).
"""

from __future__ import annotations

import fcntl
import fnmatch
import os
import shutil
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from ..errors import UserError

LOCK_NAME = ".lock"
PARTIAL = ".partial"
RUN_FILES = ("run.mcap", "run.rrd", "summary.json", "run-replay.rrd", "run.png")
OWNER_NAME = ".owner"
# What each command writes into its folder (names or glob patterns): what makes a folder that
# command's, and what --overwrite removes when another command takes the folder over.
FILES: dict[str, tuple[str, ...]] = {
    "run": RUN_FILES,
    "env": (*RUN_FILES, "episode-*", "env-*"),
    "sweep": ("results.csv", "partial.jsonl", "timings.csv", "results.png", "runs"),
    "tune": ("journal.log", "journal.log.lock*", "tuned*.toml"),
    "study": (
        "journal.log",
        "journal.log.lock*",
        "scenarios",
        "results.csv",
        "test_set.png",
        "report.md",
        "timings.json",
    ),
}
# Files a replay or a plot derives from a run's log, beside it in the run's folder.
DERIVED = ("run-replay.rrd", "run.png")


class OutputError(UserError):
    """An output folder that another process writes, or that holds results already."""


class LogWriteError(UserError):
    """A log that could not be written (a full disk, a failing sink); names the file."""


def partial(path: Path) -> Path:
    """The temporary name a file is written under until it is complete."""
    return path.with_name(path.name + PARTIAL)


def commit(path: Path) -> Path:
    """Give the finished ``partial(path)`` its final name (atomic on one file system)."""
    os.replace(partial(path), path)
    return path


def write_text(path: Path, text: str) -> Path:
    """Write a whole text file under its temporary name, then rename it."""
    tmp = partial(path)
    try:
        tmp.write_text(text)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise LogWriteError(f"cannot write {path}: {exc.strerror or exc}") from None
    return commit(path)


def fresh(base: Path) -> Path:
    """A new, empty folder named ``base``, or ``base-2``, ``base-3``...: the first free name
    (created at once, so two processes never get the same one)."""
    base = Path(base)
    base.parent.mkdir(parents=True, exist_ok=True)
    for k in range(1, 10_000):
        folder = base if k == 1 else base.with_name(f"{base.name}-{k}")
        try:
            folder.mkdir()
            return folder
        except FileExistsError:
            continue
    raise OutputError(f"{base}: no free folder name left beside it")


@contextmanager
def locked(folder: Path) -> Iterator[Path]:
    """Hold the folder's lock while the body writes into it; refuse if another process does."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(folder / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:  # a read-only or full file system, a file in the way
        raise OutputError(f"cannot write {folder}: {exc.strerror or exc}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            raise OutputError(
                f"{folder}: another ioc-mujoco process (pid {pid}) is writing this folder; "
                "wait for it or choose another folder"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield folder
    finally:
        os.close(fd)  # closing the descriptor releases the lock


def held(folder: Path, names: Iterable[str]) -> list[str]:
    """The result files (finished or partial) of ``names`` that the folder holds."""
    folder = Path(folder)
    return [n for n in names if (folder / n).exists() or partial(folder / n).exists()]


def remove(folder: Path, names: Iterable[str]) -> None:
    """Delete the named results (and their partial files, and folders of that name)."""
    folder = Path(folder)
    for name in names:
        for p in (folder / name, partial(folder / name)):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink(missing_ok=True)


def owner(folder: Path) -> str | None:
    """The command that owns ``folder``: its ``.owner`` marker, else what its files say (a
    folder written without one); None for a folder no command claimed."""
    folder = Path(folder)
    try:
        said = (folder / OWNER_NAME).read_text().strip()
    except (OSError, UnicodeDecodeError):
        said = ""
    if said in FILES:
        return said
    # Names only these commands write together: a folder of figures or notes that happens to
    # hold a test_set.png or a results.csv is no one's.
    if held(folder, ("summary.json", "run.mcap", "run.rrd")):
        return "run"
    if held(folder, ("journal.log",)) and held(folder, ("report.md", "results.csv")):
        return "study"
    if held(folder, ("partial.jsonl",)) or len(held(folder, ("results.csv", "timings.csv"))) == 2:
        return "sweep"
    return None  # a bare journal may be a tune's or a study's


def files_of(folder: Path, command: str) -> list[str]:
    """The entries of ``folder`` that ``command`` writes (finished or partial), sorted."""
    folder = Path(folder)
    try:
        entries = [p.name for p in folder.iterdir()]
    except OSError:  # no folder yet, or not one
        return []
    pats = FILES[command]
    return sorted(
        e for e in entries if any(fnmatch.fnmatchcase(e.removesuffix(PARTIAL), pat) for pat in pats)
    )


def _inside(path: Path, folder: Path) -> str | None:
    """The top entry of ``folder`` that ``path`` is or lies under (None: outside it)."""
    try:
        rel = Path(os.path.realpath(path)).relative_to(os.path.realpath(folder))
    except ValueError:
        return None
    return rel.parts[0] if rel.parts else None


def _a(word: str) -> str:
    return f"an {word}" if word[0] in "aeiou" else f"a {word}"


def guard(
    folder: Path,
    command: str,
    overwrite: bool,
    inputs: Iterable = (),
    writes: Iterable[str] = (),
) -> list[str]:
    """Check that ``command`` may write its results into ``folder``; returns the files of
    another command there that an overwrite removes.

    Refused: an input of the command that lies in the folder under a name the command writes
    or removes (always: --overwrite never writes over an input), and a folder that holds
    another command's results (unless ``overwrite``).
    """
    folder = Path(folder)
    other = owner(folder)
    theirs = files_of(folder, other) if other not in (None, command) else []
    if theirs and not overwrite:
        raise OutputError(
            f"{folder}: holds {_a(other)}'s results ({', '.join(theirs)}), not {_a(command)}'s; "
            "--overwrite (overwrite=True) replaces them, or choose another folder"
        )
    mine = set(files_of(folder, command)) | set(writes) | set(theirs)
    for given in inputs:
        if given is None or not Path(given).exists():
            continue
        top = _inside(Path(given), folder)
        if top is not None and (top in mine or top.removesuffix(PARTIAL) in mine):
            raise OutputError(
                f"{folder}: the {command} would write over its own input {given}; "
                "choose another folder (--overwrite never replaces an input)"
            )
    return theirs


def mark(folder: Path, command: str) -> None:
    """Record ``command`` as the owner of ``folder`` (``DIR/.owner``)."""
    path = Path(folder) / OWNER_NAME
    try:
        if path.read_text().strip() == command:
            return
    except (OSError, UnicodeDecodeError):
        pass
    write_text(path, command + "\n")


def guard_file(target: Path, inputs: Iterable, overwrite: bool) -> None:
    """Check one output file of replay or plot: never one of its ``inputs``; not in a folder
    that another run or command owns, nor over a run's own log, recording or summary beside
    its input, unless ``overwrite``."""
    target = Path(target)
    inputs = [Path(p) for p in inputs]
    for given in inputs:
        if os.path.realpath(target) == os.path.realpath(given):
            raise OutputError(
                f"{target}: is this command's input; choose another name (--overwrite never "
                "replaces an input)"
            )
    if overwrite:
        return
    folder = target.parent
    other = owner(folder)
    if other is None or not files_of(folder, other):
        return
    own = any(os.path.realpath(folder) == os.path.realpath(p.parent) for p in inputs)
    if not own:
        raise OutputError(
            f"{target}: {folder} holds {_a(other)}'s results, not this log's; --overwrite "
            "writes into it all the same, or choose another folder"
        )
    if target.name not in DERIVED and target.name in files_of(folder, other):
        raise OutputError(
            f"{target}: is the {other}'s own {target.name}; --overwrite replaces it, or "
            "choose another name"
        )


@contextmanager
def claim(
    folder: Path,
    names: Iterable[str],
    what: str,
    overwrite: bool = False,
    resume: bool = False,
    flags: str = "--overwrite",
    command: str | None = None,
    inputs: Iterable = (),
) -> Iterator[list[str]]:
    """Lock ``folder`` for writing results named ``names``; yields the ones it already held.

    Held results are refused (``flags`` says how to go on) unless ``overwrite`` (they are
    removed before anything is written) or ``resume`` (they are kept for the caller).
    ``command`` (the folder's owner, ``FILES``) and ``inputs`` (the files it reads) are
    checked by ``guard`` first; the folder is marked as the command's.
    """
    names = tuple(names)
    with locked(folder):
        theirs = guard(folder, command, overwrite, inputs, names) if command else []
        present = held(folder, names)
        if present and not (overwrite or resume):
            raise OutputError(
                f"{folder}: holds {what} already ({', '.join(present)}); {flags}, "
                "or choose another folder"
            )
        if overwrite:
            remove(folder, [*theirs, *present])
            present = []
        if command:
            mark(folder, command)
        yield present
