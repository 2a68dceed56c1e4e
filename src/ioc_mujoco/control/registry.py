"""The controller a scenario names: a built-in kind, or a user's class.

``control.kind`` is one of the built-in kinds, or ``"package.module:Class"`` (imported; the
working directory is on the path, as for ``python -m``) or ``"path/to/file.py:Class"``. A user's
class is constructed with ``control.params`` as keyword arguments and must follow the protocol
of ``control.protocol``; it runs in the loop through ``protocol.Adapter``.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path

from ..errors import ScenarioError
from ..scenario import Scenario
from .baselines import KINDS
from .neural import InverseOptimalNeural
from .protocol import Adapter, Arm, Controller


def arm_of(scenario: Scenario, joint_names: tuple[str, ...], torque_limit) -> Arm:
    """The ``Arm`` a controller is handed at reset: names, period, limits, the reference."""
    return Arm(n_joints=scenario.n_joints, joint_names=tuple(joint_names),
               period=scenario.control.period, torque_limit=tuple(torque_limit),
               reference=scenario.reference_at)  # fmt: skip


def is_builtin(kind: str) -> bool:
    return kind == "inverse_optimal" or kind in KINDS


def needs_nominal(kind: str) -> bool:
    return kind in KINDS and KINDS[kind].needs_nominal


def make_controller(scenario: Scenario, torque_limit: tuple[float, ...], nominal=None,
                    joint_names: tuple[str, ...] | None = None, controller=None):  # fmt: skip
    """The controller ``control.kind`` names (or ``controller``, a protocol object), ready
    for the loop; ``nominal`` is the model-based baselines' model."""
    kind = scenario.control.kind
    names = tuple(joint_names or (f"joint{i + 1}" for i in range(scenario.n_joints)))
    if controller is not None:
        return wrap(controller, arm_of(scenario, names, torque_limit))
    if kind == "inverse_optimal":
        return InverseOptimalNeural(scenario, torque_limit)
    if kind in KINDS:
        cls = KINDS[kind]
        if cls.needs_nominal:
            if nominal is None:
                raise ScenarioError(f"control.kind: {kind} needs a nominal model")
            return cls(scenario, torque_limit, nominal)
        return cls(scenario, torque_limit)
    cls = load_class(kind)
    try:
        obj = cls(**scenario.control.params)
    except TypeError as exc:
        raise ScenarioError(f"control.params: {kind} does not take them: {exc}") from None
    return wrap(obj, arm_of(scenario, names, torque_limit))


def wrap(controller, arm: Arm) -> Adapter:
    if not callable(controller) or not callable(getattr(controller, "reset", None)):
        raise ScenarioError(
            f"controller: {type(controller).__name__} does not follow the protocol "
            "(reset(arm), __call__(t, q, dq, q_ref, dq_ref))"
        )
    return Adapter(controller, arm)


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
                raise ScenarioError(f"control.kind: {where} fails to import: "
                                    f"{type(exc).__name__}: {exc}") from None  # fmt: skip
    else:
        if "" not in sys.path and str(Path.cwd()) not in sys.path:
            sys.path.insert(0, str(Path.cwd()))  # as `python -m` would: the user's own modules
        try:
            module = importlib.import_module(where)
        except ImportError as exc:
            raise ScenarioError(f"control.kind: cannot import {where}: {exc}") from None
        except Exception as exc:
            raise ScenarioError(f"control.kind: {where} fails to import: "
                                f"{type(exc).__name__}: {exc}") from None  # fmt: skip
    cls = getattr(module, name, None)
    if cls is None:
        raise ScenarioError(f"control.kind: {where} has no {name}")
    return cls


__all__ = ["Arm", "Controller", "arm_of", "is_builtin", "load_class", "make_controller", "wrap"]
