"""What a sweep's, a study's or a tune's results depend on, kept in ``DIR/inputs.json``: the
SHA-256 of every file (the spec, the scenario files and their bases, the chain files, the
MJCF models, a user's controller files), the settings (``--set``, seed, budget...), and the
digest of every resolved scenario. ``--resume`` with any of them changed is refused in one
line that names it; a folder begun without the record resumes, with a note, and gets one.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import sys
from pathlib import Path

from ..errors import UserError
from ..logs import outdir

NAME = "inputs.json"
VERSION = 1


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class Inputs:
    """The inputs of one command, gathered as it resolves them."""

    def __init__(self) -> None:
        self.files: dict[str, dict] = {}  # absolute path -> {"what", "sha256"}
        self.settings: dict[str, object] = {}
        self._scenarios = hashlib.sha256()
        self._seen: set = set()

    def file(self, what: str, path: str | Path) -> None:
        """A file whose bytes determine the results (``what``: "scenario file", ...)."""
        path = Path(path).expanduser().resolve()
        if str(path) not in self.files and path.is_file():
            self.files[str(path)] = {"what": what, "sha256": sha256(path)}

    def model(self, path: str | Path) -> None:
        """An MJCF file and the files it names (``<include>``, meshes, textures, height
        fields): all of them shape the arm."""
        self.file("model file", path)
        for part in model_parts(Path(path)):
            self.file("model file", part)

    def setting(self, name: str, value) -> None:
        self.settings[name] = value

    def scenario(self, source, overrides=(), s=None) -> None:
        """A scenario's files (``source``: a name or a path, its ``base`` chain, its chain
        file), and, given the resolved scenario ``s``, its model, controller file and its
        digest (which also covers what the package's defaults give it)."""
        from .. import scenario_files
        from ..resources import chains_dir, shipped_chains

        data = None
        key = (str(source), tuple(overrides))
        if key in self._seen:  # a sweep's many runs of one scenario: its files read once
            source = None
        self._seen.add(key)
        if isinstance(source, str | Path):
            for path in _chain_of(source):
                self.file("scenario file", path)
            try:
                data, _ = scenario_files.read(source)
                for key, value in scenario_files.parse_overrides(list(overrides), "inputs"):
                    scenario_files.set_path(data, key, value, "inputs")
            except Exception:  # resolving it already said what is wrong; the digests are kept
                data = None
        chain = (data or {}).get("chain")
        chain = chain.get("base") if isinstance(chain, dict) else chain
        if isinstance(chain, str):
            file = chains_dir() / f"{chain}.toml" if chain in shipped_chains() else Path(chain)
            self.file("chain file", file)
        if s is not None:
            from ..plants.mujoco_arm import model_file

            if s.plant.kind == "mujoco":
                with contextlib.suppress(UserError):  # a bad model: resolving it said so
                    self.model(model_file(s.plant.model))
            where = s.control.kind.rpartition(":")[0]
            if where.endswith(".py"):
                self.file("controller file", where)
            text = json.dumps(s.to_dict(), sort_keys=True, default=str)
            self._scenarios.update(text.encode())

    def record(self) -> dict:
        return {
            "version": VERSION,
            "files": dict(sorted(self.files.items())),
            "settings": self.settings,
            "scenarios": self._scenarios.hexdigest(),
        }

    def check(self, work: Path, folder: Path, command: str, resumed: bool) -> None:
        """Write the record into ``work``; on a resume, compare it with the one the folder
        holds first and refuse a change (one line naming it)."""
        path = Path(work) / NAME
        new = self.record()
        if path.exists():
            try:
                old = json.loads(path.read_text())
                if not isinstance(old, dict) or old.get("version") != VERSION:
                    raise ValueError
            except (ValueError, UnicodeDecodeError):
                raise outdir.OutputError(
                    f"{path}: not a record of a {command}'s inputs (damaged?); it is left as it "
                    "is (--overwrite starts anew)"
                ) from None
            change = difference(old, new, command)
            if change:
                raise UserError(f"{command} --resume: {change}; start anew with --overwrite")
            return
        if resumed:
            print(
                f"ioc-mujoco: note: {folder} holds no record of its {command}'s inputs (begun "
                "before it was kept): resumed without checking them, recorded from now on",
                file=sys.stderr,
            )
        outdir.write_text(path, json.dumps(new, indent=1) + "\n")


def difference(old: dict, new: dict, command: str) -> str | None:
    """The first difference between two records, as a sentence; None if there is none."""
    changes = []
    since = f"since the {command} began"
    specs = [
        [_shown(p) for p, v in record["files"].items() if v["what"] == "spec file"]
        for record in (old, new)
    ]
    if specs[0] != specs[1]:  # a resume names its spec: another one is another sweep
        began, given = (", ".join(s) or "none" for s in specs)
        changes.append(
            f"the folder holds a sweep of another spec (it began with {began}, not {given})"
        )
    for path in sorted(set(old["files"]) | set(new["files"])):
        a, b = old["files"].get(path), new["files"].get(path)
        shown = _shown(path)
        if a is None:
            changes.append(f"the {b['what']} {shown} was not among its inputs")
        elif b is None:
            changes.append(f"the {a['what']} {shown} is no longer among its inputs")
        elif a["sha256"] != b["sha256"]:
            changes.append(
                f"the {a['what']} {shown} changed {since} "
                f"(sha256 {a['sha256'][:12]}... -> {b['sha256'][:12]}...)"
            )
    for key in sorted(set(old["settings"]) | set(new["settings"])):
        a, b = old["settings"].get(key), new["settings"].get(key)
        if a != b:
            changes.append(f"{key} changed {since} ({_value(a)} -> {_value(b)})")
    if not changes and old.get("scenarios") != new.get("scenarios"):
        changes.append(f"the scenarios its runs resolve to changed {since} (the package's?)")
    if not changes:
        return None
    more = f" (and {len(changes) - 1} more)" if len(changes) > 1 else ""
    return changes[0] + more


def _shown(path: str) -> str:
    """A path as a person gave it: relative to the working folder when inside it, the
    package's own files by their folder and name."""
    from ..resources import _PACKAGE

    p = Path(path)
    for root in (Path.cwd(), _PACKAGE):
        try:
            return str(p.relative_to(root.resolve()))
        except ValueError:
            continue
    return path


def _value(v) -> str:
    if v is None:
        return "none"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(map(str, v)) + "]"
    return str(v)


def model_parts(path: Path, depth: int = 0) -> list[Path]:
    """The files an MJCF names: its ``<include>`` files (next to it, and theirs in turn) and
    its assets (under the compiler's ``meshdir``, ``texturedir`` or ``assetdir``); files
    that are missing or unreadable are left to MuJoCo to report."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError):
        return []
    here = path.parent
    dirs = {"mesh": "", "texture": "", "hfield": "", "skin": ""}
    for compiler in root.iter("compiler"):
        asset = compiler.get("assetdir", "")
        dirs = {
            "mesh": compiler.get("meshdir", asset),
            "texture": compiler.get("texturedir", asset),
            "hfield": asset,
            "skin": compiler.get("meshdir", asset),
        }
    parts: list[Path] = []
    for el in root.iter():
        name = el.get("file")
        if not name:
            continue
        if el.tag == "include":
            part = here / name
            parts.append(part)
            if depth < 8:
                parts += model_parts(part, depth + 1)
        else:
            parts.append(here / dirs.get(el.tag, "") / name)
    return parts


def _chain_of(source) -> list[Path]:
    """A scenario file and the files of its ``base`` chain (a log or a bad file: itself)."""
    import tomllib

    from .. import scenario_files

    paths: list[Path] = []
    for _ in range(10):
        try:
            path = scenario_files._locate(source)
        except UserError:
            break
        paths.append(path)
        if path.suffix != ".toml":
            break
        try:
            base = tomllib.loads(path.read_text()).get("base")
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
            break
        if not isinstance(base, str):
            break
        source = base
    return paths
