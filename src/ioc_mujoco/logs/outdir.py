"""Output folders that are never mixed: one writer at a time, no silent replacement, and files
that appear under their names only once written.

A folder is locked (``fcntl.flock`` on ``DIR/.lock``, which holds the writer's pid) for as long
as a run, sweep or tune writes it; a second writer is refused at once. A folder that already
holds results is refused unless the caller overwrites (its old files are removed first, so none
of them is left beside the new ones) or resumes. Files are written as ``NAME.partial`` and
renamed to ``NAME`` when closed: a ``.partial`` file is what a killed writer left.
"""

from __future__ import annotations

import fcntl
import os
import shutil
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from ..errors import UserError

LOCK_NAME = ".lock"
PARTIAL = ".partial"
RUN_FILES = ("run.mcap", "run.rrd", "summary.json", "run-replay.rrd", "run.png")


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


@contextmanager
def claim(
    folder: Path,
    names: Iterable[str],
    what: str,
    overwrite: bool = False,
    resume: bool = False,
    flags: str = "--overwrite",
) -> Iterator[list[str]]:
    """Lock ``folder`` for writing results named ``names``; yields the ones it already held.

    Held results are refused (``flags`` says how to go on) unless ``overwrite`` (they are
    removed before anything is written) or ``resume`` (they are kept for the caller).
    """
    names = tuple(names)
    with locked(folder):
        present = held(folder, names)
        if present and not (overwrite or resume):
            raise OutputError(
                f"{folder}: holds {what} already ({', '.join(present)}); {flags}, "
                "or choose another folder"
            )
        if present and overwrite:
            remove(folder, present)
            present = []
        yield present
