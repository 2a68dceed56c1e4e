"""SHA-256 digests of the files a command wrote, recorded where the command ends.

A run records the digests of the files it wrote in ``summary.json`` under ``files``; a sweep,
a study and a tune record theirs in ``manifest.json`` (same key), written last. Each entry is
``{"sha256": HEX, "bytes": N}``, keyed by the file's path relative to the folder. Files are
read in pieces of ``PIECE`` bytes, so a log of any size is digested in constant memory.

The record seals itself: its last entry, ``sha256``, is the SHA-256 of the file as it would
be without that entry (``json.dumps(..., indent=2)`` and a newline), so a changed figure in
summary.json is found too. A run folder inside a sweep (``runs/<id>/``) is covered by its own
``summary.json``; the sweep's manifest records that summary, not the run's logs again.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from . import outdir

KEY = "files"
SEAL = "sha256"
SUMMARY = "summary.json"
MANIFEST = "manifest.json"
PIECE = 1 << 20
# the files of a run folder that a run writes (a blueprint beside its recording included)
RUN_LOGS = ("run.mcap", "run.rrd", "run.rbl")


def sha256(path: Path) -> tuple[str, int]:
    """The file's SHA-256 (hex) and its size in bytes, read piece by piece."""
    h, size = hashlib.sha256(), 0
    with open(path, "rb") as f:
        buf = bytearray(PIECE)
        view = memoryview(buf)
        while n := f.readinto(buf):
            h.update(view[:n])
            size += n
    return h.hexdigest(), size


def digests(folder: Path, names: Iterable[str]) -> dict[str, dict]:
    """``{name: {"sha256": ..., "bytes": ...}}`` of the named files under ``folder``."""
    out = {}
    for name in sorted(names):
        hexdigest, size = sha256(Path(folder) / name)
        out[name] = {"sha256": hexdigest, "bytes": size}
    return out


def run_files(folder: Path, before: Iterable[str] | None = None) -> list[str]:
    """The finished files a run wrote into its folder: its logs (``RUN_LOGS``, a blueprint
    ``*.rbl``) and, given ``before`` (the names the folder held when the run began), every
    other file that is new since; never summary.json, the lock or a ``.partial`` file."""
    folder = Path(folder)
    names = {n for n in RUN_LOGS if (folder / n).is_file()}
    names |= {p.name for p in folder.glob("*.rbl") if p.is_file()}
    if before is not None:
        old = set(before)
        names |= {p.name for p in folder.iterdir() if p.is_file() and p.name not in old}
    return sorted(n for n in names if n != SUMMARY and not skipped(n))


def skipped(name: str) -> bool:
    """Names no digest covers: the folder's bookkeeping (its lock, a search journal's lock, its
    owner's marker, an overwrite's completion mark) and unfinished files."""
    # optuna's journal lock is journal.log.lock, renamed journal.log.lock<uuid>... to free it
    marks = (outdir.LOCK_NAME, outdir.OWNER_NAME, outdir.DONE)
    return name in marks or name.endswith(outdir.PARTIAL) or ".lock" in name


def folder_files(folder: Path, record: str = MANIFEST) -> list[str]:
    """Every file below ``folder`` (relative POSIX paths) but ``record`` and ``skipped`` ones;
    of a run folder below it (one holding summary.json), its summary.json only."""
    folder = Path(folder)
    out: list[str] = []

    def walk(d: Path) -> None:
        for p in sorted(d.iterdir()):
            rel = p.relative_to(folder).as_posix()
            if p.is_dir() and not p.is_symlink():
                if (p / SUMMARY).is_file():
                    out.append(f"{rel}/{SUMMARY}")
                else:
                    walk(p)
            elif p.is_file() and rel != record and not skipped(p.name):
                out.append(rel)

    walk(folder)
    return out


def sealed(data: dict) -> str:
    """The JSON text of ``data`` with its seal: the SHA-256 of the text without it, last."""
    body = {k: v for k, v in data.items() if k != SEAL}
    seal = hashlib.sha256((json.dumps(body, indent=2) + "\n").encode()).hexdigest()
    return json.dumps({**body, SEAL: seal}, indent=2) + "\n"


def seal_holds(data: dict) -> bool | None:
    """Whether a record's entries match its seal; None for a record without one."""
    if SEAL not in data:
        return None
    return sealed(data) == json.dumps(data, indent=2) + "\n"


def write_manifest(folder: Path) -> Path:
    """``folder/manifest.json``: the digests of every file below it (``folder_files``)."""
    folder = Path(folder)
    return outdir.write_text(
        folder / MANIFEST, sealed({KEY: digests(folder, folder_files(folder))})
    )


def drop_manifest(folder: Path) -> None:
    """Remove a manifest that the command about to write the folder would make stale: a
    folder without one is a folder whose command has not finished."""
    (Path(folder) / MANIFEST).unlink(missing_ok=True)


@dataclass
class Record:
    """A folder's record of digests: its file name ("" if none), its ``files`` map (None if
    it has none), whether its seal holds (None: no seal), and why it cannot be read."""

    name: str = ""
    files: dict | None = None
    intact: bool | None = None
    unreadable: str | None = None


def recorded(folder: Path) -> Record:
    """The record of digests of ``folder``: its summary.json, else its manifest.json."""
    folder = Path(folder)
    for name in (SUMMARY, MANIFEST):
        path = folder / name
        if not path.is_file():
            continue
        try:
            data = json.loads(path.read_bytes().decode())
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            return Record(name, unreadable=f"not readable JSON ({str(exc).splitlines()[0]})")
        if not isinstance(data, dict):
            return Record(name, unreadable="not a JSON object")
        files = data.get(KEY)
        return Record(name, files if isinstance(files, dict) else None, seal_holds(data))
    return Record()


def mismatch(path: Path) -> str | None:
    """What is wrong with ``path`` by the digest recorded beside it (its folder's summary.json
    or manifest.json), or None: it matches, or no digest of it is recorded."""
    path = Path(path)
    rec = recorded(path.parent)
    entry = (rec.files or {}).get(path.name)
    if not isinstance(entry, dict):
        return None
    return compare(path, entry, rec.name)


def compare(path: Path, entry: dict, record: str) -> str | None:
    """What differs between a file and its recorded digest ``entry``, or None."""
    hexdigest, size = sha256(path)
    if size != entry.get("bytes"):
        return f"{size} bytes, {entry.get('bytes')} in {record}"
    if hexdigest != entry.get("sha256"):
        return f"its SHA-256 differs from the one in {record}"
    return None
