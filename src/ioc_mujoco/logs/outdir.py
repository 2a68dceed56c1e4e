"""Output folders that are never mixed: one writer at a time, no silent replacement, and files
that appear under their names only once written.

A folder is locked (``fcntl.flock`` on ``DIR/.lock``, which holds the writer's pid) for as long
as a run, sweep, study or tune writes it; a second writer is refused at once. A folder that
already holds results is refused unless the caller overwrites or resumes. Files are written as
``NAME.partial`` and renamed to ``NAME`` when closed: a ``.partial`` file is what a killed
writer left.

An overwrite never deletes the old results first: the new ones are built in a sibling folder,
``DIR.new-<pid>``, which is swapped in when the command completes (``renameat2`` with
``RENAME_EXCHANGE``: one atomic step; where the file system lacks it, two renames through
``DIR.old-<pid>``). Killed at any moment, DIR holds the whole old results or the whole new
ones; what a killed swap left beside DIR is finished or removed by the next command into DIR
(``recover``), which says so in one line.

Each folder also records the command that owns it (``DIR/.owner``: run, env, sweep, tune or
study). A command refuses a folder that holds another command's results unless it overwrites
them (they are removed too), and never writes over one of its own inputs (``guard``); replay
and plot check their single output file the same way (``guard_file``).
"""

from __future__ import annotations

import ctypes
import fcntl
import fnmatch
import json
import os
import re
import shutil
import sys
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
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
    "sweep": (
        "results.csv",
        "partial.jsonl",
        "timings.csv",
        "results.png",
        "runs",
        "inputs.json",
        "manifest.json",
    ),
    "tune": ("journal.log", "journal.log.lock*", "tuned*.toml", "inputs.json", "manifest.json"),
    "study": (
        "journal.log",
        "journal.log.lock*",
        "scenarios",
        "results.csv",
        "test_set.png",
        "report.md",
        "timings.json",
        "inputs.json",
        "manifest.json",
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
    recover(folder)  # what a killed overwrite left beside the folder, before it is read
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


@dataclass
class Claim:
    """A claimed output folder: ``folder`` is DIR, ``work`` where the command writes (DIR, or
    ``DIR.new-<pid>`` while an overwrite builds its results beside the old ones)."""

    folder: Path
    work: Path
    present: list[str] = field(default_factory=list)  # results DIR held, kept for a resume
    replacing: bool = False
    abandoned: bool = False

    def abandon(self) -> None:
        """Keep the old results: the new build is removed instead of swapped in."""
        self.abandoned = True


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
) -> Iterator[Claim]:
    """Lock ``folder`` for writing results named ``names``; yields the ``Claim``.

    Held results are refused (``flags`` says how to go on) unless ``resume`` (they are kept for
    the caller, ``Claim.present``) or ``overwrite``: then the caller writes into
    ``Claim.work``, a new sibling folder swapped in for DIR when the body ends (its other,
    non-result files carried over); an exception or ``abandon()`` removes the build and leaves
    DIR as it was. ``command`` (the folder's owner, ``FILES``) and ``inputs`` (the files it
    reads) are checked by ``guard`` first; the folder is marked as the command's, and an
    overwrite replaces another command's results there too.
    """
    names = tuple(names)
    folder = Path(folder)
    with locked(folder):
        theirs = guard(folder, command, overwrite, inputs, names) if command else []
        present = held(folder, names)
        if present and not (overwrite or resume):
            raise OutputError(
                f"{folder}: holds {what} already ({', '.join(present)}); {flags}, "
                "or choose another folder"
            )
        if not ((present or theirs) and overwrite):
            if command:
                mark(folder, command)
            yield Claim(folder, folder, present)
            return
        build = sibling(folder, NEW)
        _rmtree(build)  # a folder of this pid's name can only be a dead process's
        with locked(build):
            if command:
                mark(build, command)
            c = Claim(folder, build, [], True)
            try:
                yield c
            except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM: the CLI prints the message
                _rmtree(build)
                raise interrupted(exc, folder) from None
            except BaseException:
                _rmtree(build)
                raise
            if c.abandoned:
                _rmtree(build)
                return
            try:
                _carry(folder, build, (*names, *theirs))
            except BaseException:
                _rmtree(build)
                raise
            swap(folder, build)  # interrupted part-way, it is finished by the next recover()


def interrupted(exc: KeyboardInterrupt, folder: Path) -> KeyboardInterrupt:
    """The interruption of an overwrite, of the same class (SIGTERM's exit code is kept), with
    the line that says what DIR holds."""
    note = f"{folder} keeps its old results (the unfinished new ones were removed)"
    try:
        return type(exc)(note)
    except Exception:  # a subclass that takes other arguments
        return KeyboardInterrupt(note)


NEW, OLD = ".new-", ".old-"  # DIR.new-<pid>: an overwrite's build; DIR.old-<pid>: set aside
DONE = ".complete"  # in a build: it is whole, and the swap may put it in DIR's place
_SIBLING = re.compile(r"\.(new|old)-(\d+)$")


def sibling(folder: Path, kind: str, pid: int | None = None) -> Path:
    """``DIR.new-<pid>`` or ``DIR.old-<pid>`` (this process's by default)."""
    return folder.with_name(f"{folder.name}{kind}{os.getpid() if pid is None else pid}")


def swap(folder: Path, build: Path) -> None:
    """Put the whole ``build`` in ``folder``'s place and remove the old results.

    ``build`` is marked whole first (``DONE``): a swap killed part-way is then finished by
    ``recover``. The marker goes last, once the old results are gone.
    """
    _mark(build)
    if not _exchange(build, folder):  # two renames; recover() finishes them if killed between
        aside = sibling(folder, OLD)
        os.rename(folder, aside)
        os.rename(build, folder)
        build = aside
    _rmtree(build)  # now the old results
    (folder / DONE).unlink(missing_ok=True)


def recover(folder: Path) -> list[str]:
    """Finish or undo what a killed overwrite left beside ``folder``; returns the notes it
    printed (one line each).

    A whole build (marked ``DONE``) is swapped in; an unfinished one is removed (DIR keeps its
    old results); old results set aside by a two-rename swap are removed once DIR holds the
    new ones, or put back if the swap stopped between its renames. A sibling whose writer is
    alive (its lock held) is another process's overwrite: refused.
    """
    folder = Path(folder)
    parent = folder.parent
    if not parent.is_dir():
        return []
    stale: list[tuple[Path, int]] = []
    notes: list[str] = []
    try:
        prefix = folder.name + "."
        with os.scandir(parent) as entries:  # scandir: a sweep's runs/ may hold thousands
            found = [
                Path(e.path)
                for e in entries
                if e.name.startswith(prefix)
                and _SIBLING.fullmatch(e.name[len(folder.name) :])
                and e.is_dir(follow_symlinks=False)
            ]
        for p in found:
            stale.append((p, _grab(p, folder)))
        if not stale and not (folder / DONE).exists():
            return notes
        builds = sorted(p for p, _ in stale if NEW in p.name[len(folder.name) :])
        asides = sorted(p for p, _ in stale if OLD in p.name[len(folder.name) :])
        marked = [b for b in builds if (b / DONE).exists()]
        if (folder / DONE).exists():  # DIR holds the new results; beside it are old ones
            for p in builds + asides:
                _rmtree(p)
            (folder / DONE).unlink(missing_ok=True)
            notes.append(f"{folder}: finished the replacement that a killed --overwrite began")
        elif marked:  # a whole build the swap had not put in place yet
            new = marked[-1]
            if folder.exists():
                swap(folder, new)
            else:
                os.rename(new, folder)
                (folder / DONE).unlink(missing_ok=True)
            for p in builds + asides:
                _rmtree(p)
            notes.append(
                f"{folder}: finished the replacement that a killed --overwrite began "
                "(its new results were complete)"
            )
        elif asides and not folder.exists():  # killed between the two renames, build unmarked
            os.rename(asides[-1], folder)
            for p in builds + asides[:-1]:
                _rmtree(p)
            notes.append(f"{folder}: put back the old results that a killed --overwrite set aside")
        else:
            for p in builds + asides:
                _rmtree(p)
            names = ", ".join(p.name for p in builds + asides)
            notes.append(
                f"{folder}: removed {names}, the unfinished results of an --overwrite that was "
                f"stopped; {folder.name} keeps its old results"
            )
    finally:
        for fd in {fd for _, fd in stale}:
            os.close(fd)
    for note in notes:
        print(f"ioc-mujoco: note: {note}", file=sys.stderr)
    return notes


def _grab(p: Path, folder: Path) -> int:
    """Lock a sibling's ``.lock``; a held one is a live process's overwrite: refused."""
    try:
        fd = os.open(p / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise OutputError(f"cannot write {p}: {exc.strerror or exc}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        pid = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
        os.close(fd)
        raise OutputError(
            f"{folder}: another ioc-mujoco process (pid {pid}) is replacing this folder; "
            "wait for it or choose another folder"
        ) from None
    return fd


def _mark(build: Path) -> None:
    fd = os.open(build / DONE, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.close(fd)


def _carry(folder: Path, build: Path, names: tuple[str, ...]) -> None:
    """Hard-link (or copy) the old folder's files that are not results into the build: an
    overwrite replaces results, not a person's notes beside them."""
    results = set(names) | {partial(Path(n)).name for n in names} | {LOCK_NAME, DONE}
    for p in folder.iterdir():
        dst = build / p.name
        if p.name in results or dst.exists() or dst.is_symlink():
            continue
        try:
            if p.is_dir() and not p.is_symlink():
                shutil.copytree(p, dst, symlinks=True, copy_function=_link)
            else:
                _link(p, dst)
        except OSError as exc:
            raise OutputError(f"cannot write {dst}: {exc.strerror or exc}") from None


def _link(src, dst) -> None:
    if os.path.islink(src):
        os.symlink(os.readlink(src), dst)
        return
    try:
        os.link(src, dst)
    except OSError:  # a file system without hard links
        shutil.copy2(src, dst)


AT_FDCWD, RENAME_EXCHANGE = -100, 2  # linux/fcntl.h, linux/fs.h
_libc = None


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one step (Linux ``renameat2(RENAME_EXCHANGE)``); False where the
    platform or the file system has no such call."""
    global _libc
    if not sys.platform.startswith("linux"):
        return False
    try:
        if _libc is None:
            _libc = ctypes.CDLL(None, use_errno=True)
        call = _libc.renameat2
    except (OSError, AttributeError):
        return False
    if call(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (22, 38, 95):  # EINVAL, ENOSYS, EOPNOTSUPP: not here
        return False
    raise OSError(err, os.strerror(err), str(b))


def _rmtree(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)


def complete_records(path: Path, what: str, check: Callable[[object], bool]) -> list:
    """The JSON records, one a line, of a journal that is appended to (a sweep's
    ``partial.jsonl``, a search's ``journal.log``).

    A torn last line (no newline: a kill or a full disk cut it) is dropped with one note, and
    the file is cut back to its last complete record, so that what is appended next starts a
    line of its own; a last line whose record is whole but lacks its newline gets it. A file
    that is not such a journal (not UTF-8, a line that is not a JSON record ``check`` accepts)
    is refused (OutputError) and left as it is.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return []
    except OSError as exc:
        raise OutputError(f"cannot read {path}: {exc.strerror or exc}") from None
    end = data.rfind(b"\n") + 1
    records = []
    for k, line in enumerate(data[:end].split(b"\n")[:-1], start=1):
        record = _record(line, check)
        if record is None:
            raise OutputError(
                f"{path}: line {k} is not {what}: the file is damaged or not a journal; it is "
                "left as it is (--overwrite starts anew)"
            )
        records.append(record)
    torn = data[end:]
    if torn:
        record = _record(torn, check)
        if record is None and not (torn.startswith(b"{") and torn.isascii()):
            raise OutputError(
                f"{path}: its last line is not {what}: the file is damaged or not a journal; it "
                "is left as it is (--overwrite starts anew)"
            )
        with open(path, "r+b") as f:
            if record is not None:  # whole but for its newline
                f.seek(len(data))
                f.write(b"\n")
                records.append(record)
            else:
                f.truncate(end)
                print(
                    f"ioc-mujoco: note: {path}: dropped its torn last line ({len(torn)} bytes, "
                    f"cut by a kill or a full disk); going on from its {len(records)} complete "
                    "records",
                    file=sys.stderr,
                )
    return records


def _record(line: bytes, check: Callable[[object], bool]):
    try:
        record = json.loads(line.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        return None
    return record if check(record) else None
