"""ioc-mujoco: a MuJoCo testbed for discrete-time inverse optimal neural control.

``simulate(scenario="default", duration=None, seed=None, out=None) -> Result``
``simulate_batch(scenarios, threads=None) -> list[Result]``
"""

from importlib.metadata import PackageNotFoundError, version

from .api import simulate
from .batch import simulate_batch
from .result import Result
from .scenario import Scenario, load

try:
    __version__ = version("ioc-mujoco")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0.0.0+src"

__all__ = ["Result", "Scenario", "load", "simulate", "simulate_batch", "__version__"]
