"""ioc-mujoco: a MuJoCo testbed for discrete-time inverse optimal neural control.

``simulate(scenario="default", duration=None, seed=None, out=None) -> Result``
``simulate_batch(scenarios, threads=None) -> list[Result]``
``load(source, overrides) -> Scenario``

The names are resolved on first use (PEP 562), so that importing one layer (say
``ioc_mujoco.paper``) does not load the API, MuJoCo and Rerun with it.
"""

from importlib import import_module

from .resources import version

__version__ = version()

_EXPORTS = {
    "simulate": "api",
    "simulate_batch": "batch",
    "Result": "run.result",
    "Scenario": "scenario",
    "load": "scenario_files",
}

__all__ = [*_EXPORTS, "__version__"]


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
