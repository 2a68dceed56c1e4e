"""Scenario files: TOML scenarios (with ``base`` chains), a run's MCAP log, overrides, and the
user's controller modules a scenario names.

The front end of the scenario schema: it reads files and ``PATH=VALUE`` override strings and
hands plain data to ``scenario.build``, which validates it.
"""

from __future__ import annotations

import copy
import hashlib
import importlib
import importlib.util
import sys
import tomllib
from pathlib import Path
from typing import Any

from .errors import ScenarioError
from .resources import scenarios_dir, shipped_scenarios
from .scenario import Scenario, build, merge, set_path


def load(
    source: str | Path | dict = "default",
    overrides: list[str] | dict[str, Any] | None = None,
) -> Scenario:
    """Load a scenario: a shipped name, a TOML path, a run's MCAP log, or a dict; then apply
    dotted overrides.

    ``overrides`` is a list of ``"path=value"`` strings (value in TOML syntax, bare words taken
    as strings) or a dict of path -> value.
    """
    if isinstance(source, dict):
        data, label = copy.deepcopy(source), "<dict>"
        data = _resolve_base(data, label, depth=0)
    else:
        data, label = read(source)
    for path, value in parse_overrides(overrides, label):
        set_path(data, path, value, label)
    return build(data, label)


def read(source: str | Path, depth: int = 0) -> tuple[dict, str]:
    """The plain data of a scenario file (its base chain merged in) and its label."""
    path = _locate(source)
    label = path.name if path.parent == scenarios_dir() else str(path)
    log = _is_log(path)
    if path.suffix == ".partial":  # what a killed writer left: not a scenario to run
        what = "a torn log" if log else "a torn file"
        raise ScenarioError(
            f"scenario '{label}': {what}, the .partial file a killed writer left; "
            + ("replay and plot recover its steps" if log else "not a scenario")
        )
    if log:  # a run's log (by its magic bytes): its resolved scenario and its simulated MJCF
        from .logs.mcap_read import scenario_from_log

        return scenario_from_log(path), label
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ScenarioError(f"scenario '{label}': file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"scenario '{label}': cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario '{label}': not valid TOML: {exc}") from None
    return _resolve_base(data, label, depth), label


MCAP_MAGIC = b"\x89MCAP"


def _is_log(path: Path) -> bool:
    """Whether ``path`` is an MCAP file: by its name, or by its first bytes whatever its name."""
    if path.suffix == ".mcap":
        return True
    try:
        with open(path, "rb") as f:
            return f.read(len(MCAP_MAGIC)) == MCAP_MAGIC
    except OSError:  # no such file, a folder: said when it is read
        return False


def _locate(source: str | Path) -> Path:
    text = str(source)
    if text in shipped_scenarios():
        return scenarios_dir() / f"{text}.toml"
    path = Path(text)
    if path.suffix == "" and not path.exists():
        raise ScenarioError(
            f"scenario '{text}': no such shipped scenario (shipped: "
            f"{', '.join(shipped_scenarios())}) and no such file"
        )
    return path


def _resolve_base(data: dict, label: str, depth: int) -> dict:
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ScenarioError(f"scenario {label}: base: must be a scenario name or path")
    if depth > 8:
        raise ScenarioError(f"scenario {label}: base: chain of bases too deep (a cycle?)")
    base_data, _ = read(base, depth + 1)
    return merge(base_data, data)


def parse_overrides(overrides, label: str) -> list[tuple[str, Any]]:
    if not overrides:
        return []
    if isinstance(overrides, dict):
        return list(overrides.items())
    parsed = []
    for item in overrides:
        if item.startswith("controller."):  # the name users reach for; the table is [control]
            item = "control." + item[len("controller.") :]
        path, sep, text = item.partition("=")
        if not sep or not path.strip():
            raise ScenarioError(f"override '{item}': expected PATH=VALUE")
        try:  # bytes that are not UTF-8 on the command line arrive as lone surrogates
            item.encode()
        except UnicodeEncodeError:
            shown = item.encode(errors="backslashreplace").decode()
            raise ScenarioError(f"override '{shown}': not UTF-8 text") from None
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()  # a bare word: a string such as an integrator name
        parsed.append((path.strip(), value))
    return parsed


def load_class(kind: str) -> type:
    """The class of ``"package.module:Class"`` or ``"path/to/file.py:Class"``."""
    where, _, name = kind.rpartition(":")
    if where.endswith(".py"):
        path = Path(where).expanduser()
        if not path.is_file():
            raise ScenarioError(f"control.kind: no such file {where}")
        digest = hashlib.sha1(str(path.resolve()).encode()).hexdigest()[:12]
        module_name = f"ioc_mujoco_user_{digest}"
        module = sys.modules.get(module_name)
        if module is None:
            spec = importlib.util.spec_from_file_location(module_name, path)
            module = importlib.util.module_from_spec(spec)
            sys.modules[module_name] = module  # dataclasses and pickling look it up there
            try:
                spec.loader.exec_module(module)
            except Exception as exc:
                del sys.modules[module_name]
                raise ScenarioError(
                    f"control.kind: {where} fails to import: {type(exc).__name__}: {exc}"
                ) from None
    else:
        if "" not in sys.path and str(Path.cwd()) not in sys.path:
            sys.path.insert(0, str(Path.cwd()))  # as `python -m` would: the user's own modules
        try:
            module = importlib.import_module(where)
        except ImportError as exc:
            raise ScenarioError(f"control.kind: cannot import {where}: {exc}") from None
        except Exception as exc:
            raise ScenarioError(
                f"control.kind: {where} fails to import: {type(exc).__name__}: {exc}"
            ) from None
    cls = getattr(module, name, None)
    if cls is None:
        raise ScenarioError(f"control.kind: {where} has no {name}")
    return cls
