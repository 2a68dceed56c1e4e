"""Where the shipped models and scenarios are, in a wheel and in a source checkout."""

from __future__ import annotations

import functools
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _dist_version
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def models_dir() -> Path:
    """The MJCF folder: inside the package in a wheel, the repo's top-level models/ otherwise."""
    inside = _PACKAGE / "models"
    return inside if inside.is_dir() else _PACKAGE.parents[1] / "models"


def studies_dir() -> Path:
    """The study specs (``test_set.toml``): inside the package in a wheel, the repo's studies/."""
    inside = _PACKAGE / "studies"
    return inside if inside.is_dir() else _PACKAGE.parents[1] / "studies"


def scenarios_dir() -> Path:
    return _PACKAGE / "scenarios"


def shipped_scenarios() -> list[str]:
    return sorted(p.stem for p in scenarios_dir().glob("*.toml"))


def chains_dir() -> Path:
    return _PACKAGE / "chains"


def shipped_chains() -> list[str]:
    return sorted(p.stem for p in chains_dir().glob("*.toml"))


def chain_table(source: str) -> dict | None:
    """A chain's table: a shipped chain's name or a chain file's path; None if neither
    (ValueError: a file that is not TOML)."""
    import tomllib

    path = chains_dir() / f"{source}.toml" if source in shipped_chains() else Path(source)
    if not path.is_file():
        return None
    try:
        table = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"cannot read {path}: {exc}") from None
    table.setdefault("name", path.stem)
    return table


def shipped_models() -> list[str]:
    return sorted(p.stem for p in models_dir().glob("*.xml"))


@functools.cache  # the metadata lookup scans site-packages: 2 ms, once per run's logs
def version() -> str:
    """The installed package's version ("0.0.0+src" in a source tree that is not installed)."""
    try:
        return _dist_version("ioc-mujoco")
    except PackageNotFoundError:
        return "0.0.0+src"
