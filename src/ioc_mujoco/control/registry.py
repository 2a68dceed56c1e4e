"""The controller a scenario names: a built-in kind, or a user's object.

``control.kind`` is one of the built-in kinds, or a user's class (``"package.module:Class"`` or
``"path/to/file.py:Class"``), which the front end imports (``scenario_files.load_class``) and
builds with ``control.params`` (``instantiate``). A user's object must follow the protocol of
``control.protocol``; it runs in the engine through ``protocol.Adapter``.
"""

from __future__ import annotations

from ..errors import ScenarioError
from ..scenario import Scenario
from ..scenario.kinds import NAMES
from .baselines import KINDS
from .neural import InverseOptimalNeural
from .protocol import Adapter, Arm, Controller, ControllerError, OneOfBatch, is_batched


def arm_of(scenario: Scenario, joint_names: tuple[str, ...], torque_limit) -> Arm:
    """The ``Arm`` a controller is handed at reset: names, period, limits, the reference."""
    return Arm(
        n_joints=scenario.n_joints,
        joint_names=tuple(joint_names),
        period=scenario.control.period,
        torque_limit=tuple(torque_limit),
        reference=scenario.reference_at,
    )


def is_builtin(kind: str) -> bool:
    return kind in NAMES


def needs_nominal(kind: str) -> bool:
    return kind in KINDS and KINDS[kind].needs_nominal


def make_controller(
    scenario: Scenario,
    torque_limit: tuple[float, ...],
    nominal=None,
    joint_names: tuple[str, ...] | None = None,
    controller=None,
):
    """The controller ``control.kind`` names (or ``controller``, a protocol object), ready
    for the engine; ``nominal`` is the model-based baselines' model."""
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
    raise ScenarioError(
        f"control.kind: {kind} is a user's class: the front end loads it "
        "(scenario_files.load_class) and passes the object as controller="
    )


def instantiate(cls: type, scenario: Scenario):
    """A user's controller class built with ``control.params``; a constructor that refuses
    them or raises is one line (``ControllerError``)."""
    params = check_params(cls, scenario)
    try:
        return cls(**params)
    except Exception as exc:
        raise ControllerError(
            f"controller {getattr(cls, '__name__', cls)}: its constructor "
            f"raised {type(exc).__name__}: {exc}"
        ) from exc


def check_params(cls: type, scenario: Scenario) -> dict:
    """``control.params``, if the class's constructor takes them (else one line)."""
    import inspect

    params = scenario.control.params
    try:
        inspect.signature(cls).bind(**params)
    except TypeError as exc:
        raise ScenarioError(
            f"control.params: {scenario.control.kind} does not take them: {exc}"
        ) from None
    except ValueError:  # no signature to read (a builtin type): the call itself will say
        pass
    return params


def wrap(controller, arm: Arm) -> Adapter:
    if is_batched(controller):  # a batched controller on one arm: arrays of one row
        controller = OneOfBatch(controller)
    if not callable(controller) or not callable(getattr(controller, "reset", None)):
        raise ScenarioError(
            f"controller: {type(controller).__name__} does not follow the protocol "
            "(reset(arm), __call__(t, q, dq, q_ref, dq_ref))"
        )
    return Adapter(controller, arm)


__all__ = ["Arm", "Controller", "arm_of", "instantiate", "is_builtin", "make_controller", "wrap"]
