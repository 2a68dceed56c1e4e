"""The scenario layer: the schema of a run (``schema``) and reference trajectories
(``reference``). Plain data in, validated frozen dataclasses out; no file formats."""

from .schema import *  # noqa: F403
from .schema import Scenario, build, merge, set_path, with_changes

__all__ = ["Scenario", "build", "merge", "set_path", "with_changes"]
