"""ioc-mujoco: a MuJoCo testbed for discrete-time inverse optimal neural control.

``simulate(scenario="default", duration=None, seed=None, out=None) -> Result``
``simulate_batch(scenarios, threads=None) -> list[Result]``
``load(source, overrides) -> Scenario``

The names are resolved on first use (PEP 562), so that importing one layer (say
``ioc_mujoco.paper``) does not load the API, MuJoCo and Rerun with it.

Where gymnasium is installed, importing the package registers ``ioc_mujoco/ArmTracking-v0``
(``env``) without importing gymnasium itself: at once if gymnasium is already imported, else
as soon as it is (a one-shot import hook), so ``import ioc_mujoco`` then
``gymnasium.make("ioc_mujoco/ArmTracking-v0")`` works in either import order. Gymnasium 1.x
loads no plugin entry points; the registry it reads is filled on import, as the ecosystem's
packages do it. The entry points are strings: ``env`` (and MuJoCo) load on ``make``.
"""

import importlib.abc
import importlib.util
import sys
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


ENV_ID = "ioc_mujoco/ArmTracking-v0"


def register_gymnasium() -> None:
    """Register ``ENV_ID`` with gymnasium (imported by then), once."""
    from gymnasium.envs.registration import register, registry

    if ENV_ID not in registry:
        register(
            id=ENV_ID,
            entry_point="ioc_mujoco.env:TrackingEnv",
            vector_entry_point="ioc_mujoco.env:TrackingVectorEnv",
        )


class _RegisterAfterGymnasium(importlib.abc.MetaPathFinder):
    """Finds nothing itself: on the import of gymnasium it wraps gymnasium's loader so that
    the id is registered once gymnasium's own ``__init__`` has run, then leaves the path."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        loader = getattr(spec, "loader", None)
        if loader is None or not hasattr(loader, "exec_module"):
            return spec
        exec_module = loader.exec_module

        def exec_then_register(module):
            exec_module(module)
            register_gymnasium()

        loader.exec_module = exec_then_register
        return spec


def _gymnasium_installed() -> bool:
    try:
        return importlib.util.find_spec("gymnasium") is not None
    except (ImportError, ValueError):  # a broken or blocked installation: no registration
        return False


if sys.modules.get("gymnasium") is not None:
    register_gymnasium()
elif "gymnasium" not in sys.modules and _gymnasium_installed():
    sys.meta_path.insert(0, _RegisterAfterGymnasium())
