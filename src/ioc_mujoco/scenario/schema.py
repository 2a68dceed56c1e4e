"""Scenario schema: frozen dataclasses, overrides and validation, from plain data.

It knows no file formats: the front ends (``scenario_files``) read TOML files and logs and hand
plain dicts to ``build``. A scenario may name a ``base`` and give only what differs; tables
merge recursively (``merge``). Every field is validated, and every error names the source
and the dotted field path, e.g. ``scenario default.toml: control.K[1]: must be positive definite``.

Per-joint arrays have a leading dimension N, the number of joints, taken from
``plant.initial_q``; the plant checks N against its model when it is built.
"""

from __future__ import annotations

import copy
import math
from dataclasses import MISSING, dataclass, field, fields
from typing import Any

import numpy as np

from ..errors import ScenarioError
from . import kinds
from . import reference as ref

PLANTS = ("mujoco", "euler")
ACTUATIONS = ("motor", "torque")
INTEGRATORS = ("Euler", "implicit", "implicitfast", "RK4")
CONTROLLERS = kinds.NAMES
DISTURBANCES = ("none", "step")
EVENTS = ("payload",)
MAX_STEPS = 2.0**53
OPTIONAL_SECTIONS = ("sensor", "disturbance", "chain")
VELOCITY_SOURCES = ("true", "difference", "filtered")
LAWS = ("eq9", "hamiltonian_min")


def _meta(**kw: Any) -> dict:
    return {"metadata": kw}


def _joints(default: Any, unit: str, doc: str, **checks: bool) -> Any:
    """A per-joint field that one number fills for every joint (``default`` MISSING: the
    scenario must give it)."""
    given = {} if default is MISSING else {"default": default}
    return field(**given, **_meta(shape=("N",), broadcast=True, unit=unit, doc=doc, **checks))


@dataclass(frozen=True)
class PlantSpec:
    kind: str = field(
        **_meta(
            choices=PLANTS, unit="", doc="the plant: MuJoCo, or the paper's Euler model (eq. 36)"
        )
    )
    model: str = field(
        **_meta(
            unit="",
            doc="the arm: a shipped name (two_link_planar, seven_joint_arm) or an MJCF path",
        )
    )
    integrator: str = field(**_meta(choices=INTEGRATORS, unit="", doc="MuJoCo's integrator"))
    timestep: float = field(
        **_meta(
            positive=True, unit="s", doc="the physics step; the control period holds a whole number"
        )
    )
    initial_q: tuple = field(
        **_meta(shape=("N",), unit="rad", doc="the start pose, one per joint (m for a slide joint)")
    )
    initial_dq: tuple = field(
        **_meta(shape=("N",), unit="rad/s", doc="the start speeds (m/s for a slide joint)")
    )
    torque_limit: tuple = field(
        **_meta(
            shape=("N",),
            positive=True,
            allow_inf=True,
            unit="N m",
            doc="each joint's torque bound, inf for none (N for a slide joint)",
        )
    )
    max_speed: float = field(
        **_meta(positive=True, unit="rad/s", doc="a joint speed beyond it ends the run as diverged")
    )
    actuation: str = field(
        default="motor",
        **_meta(
            choices=ACTUATIONS,
            unit="",
            doc="motor: the file's motors drive the arm; torque: its position and velocity "
            "servos become motors on the same joints first (arms.mjcf.to_torque)",
        ),
    )
    # Perturbations of the "unknown" plant, applied to the MJCF that MuJoCo compiles; the
    # controllers never see them.
    payload_mass: float = field(
        default=0.0, **_meta(nonnegative=True, unit="kg", doc="a payload at the tip site")
    )
    mass_scale: tuple = field(
        default=1.0,
        **_meta(
            shape=("N",),
            positive=True,
            broadcast=True,
            unit="1",
            doc="each link's mass, times this",
        ),
    )
    inertia_scale: tuple = field(
        default=1.0,
        **_meta(
            shape=("N",),
            positive=True,
            broadcast=True,
            unit="1",
            doc="each link's rotational inertia, times this",
        ),
    )
    damping_scale: tuple = field(
        default=1.0,
        **_meta(
            shape=("N",),
            nonnegative=True,
            broadcast=True,
            unit="1",
            doc="each joint's viscous damping, times this",
        ),
    )
    coulomb_friction: tuple = field(
        default=0.0,
        **_meta(
            shape=("N",),
            nonnegative=True,
            broadcast=True,
            unit="N m",
            doc="each joint's Coulomb friction torque",
        ),
    )
    joints: tuple = field(
        default=(),
        **_meta(
            strings=1,
            unit="",
            doc='the joints to control: names, shell-style globs ("joint[1-7]") or '
            '"re:REGEX"; empty: every joint with a motor but for those coupled to another',
        ),
    )
    exclude_contacts: tuple = field(
        default=(),
        **_meta(
            strings=2,
            unit="",
            doc="[[body, body], ...]: pairs of bodies whose contacts are left out",
        ),
    )


@dataclass(frozen=True)
class IdentifierSpec:
    # The sigmoid S(x) = alpha / (1 + exp(-beta x)) - gamma of the neurons (eq. 37)
    alpha: float = field(**_meta(positive=True, unit="1", doc="the sigmoid's alpha"))
    beta: tuple = _joints(
        MISSING, "1", "the sigmoid's slope beta, on the state in SI units", positive=True
    )
    gamma: float = field(**_meta(unit="1", doc="the sigmoid's offset gamma"))
    w_fixed: tuple = field(
        **_meta(
            shape=("N", 2),
            unit="s, rad/(s N m)",
            doc="the fixed weights [w'1, w'2] per joint: w'1 on the speed, w'2 on the torque",
        )
    )
    eta: tuple = field(
        **_meta(
            shape=("N", 2),
            unit_interval=True,
            unit="1",
            doc="the EKF learning rates [eta1, eta2] of each joint's two neurons",
        )
    )
    initial_state: tuple = field(
        **_meta(shape=("N", 2), unit="rad, rad/s", doc="the identifier's state x(0) per joint")
    )
    initial_weights: tuple = field(
        **_meta(
            shape=("N", 2, 2),
            unit="rad, rad/s",
            doc="the adapted weights [[w1_1, w1_2], [w2_1, w2_2]] per joint at the start; "
            "neuron 1's in rad, neuron 2's in rad/s",
        )
    )
    # P0, Q and R: one number for every joint, or one per joint
    P0: tuple = _joints(
        MISSING,
        "rad², (rad/s)²",
        "the EKF covariance at the start, P(0) = P0 I (neuron 1, neuron 2)",
        positive=True,
    )
    Q: tuple = _joints(MISSING, "rad², (rad/s)²", "the EKF's process noise, Q I", nonnegative=True)
    R: tuple = _joints(MISSING, "rad², (rad/s)²", "the EKF's measurement noise", positive=True)
    trace_max: float = field(
        **_meta(
            positive=True,
            allow_inf=True,
            unit="rad², (rad/s)²",
            doc="P is reset to P(0) when its trace passes this (keeps P bounded)",
        )
    )


@dataclass(frozen=True)
class ControlSpec:
    kind: str = field(
        **_meta(
            choices=CONTROLLERS,
            or_class=True,
            unit="",
            doc='a built-in kind, or a user\'s controller class as "package.module:Class" or '
            '"file.py:Class"',
        )
    )
    period: float = field(**_meta(positive=True, unit="s", doc="the control period T"))
    law: str = field(
        **_meta(
            choices=LAWS,
            unit="",
            doc="eq9: u = -(1 + J)^-1 h as printed; hamiltonian_min: its Hamiltonian's minimizer",
        )
    )
    P: tuple = field(
        **_meta(
            shape=("N", 2, 2),
            pd=True,
            unit="",
            doc="the inverse optimal law's P per joint (Pbar = K'PK, eq. 38)",
        )
    )
    K: tuple = field(
        **_meta(
            shape=("N", 2, 2),
            nonsingular=True,
            unit="",
            doc="the inverse optimal law's K per joint (Pbar = K'PK, eq. 38)",
        )
    )
    # Baselines; the inverse optimal law ignores them.
    kp: tuple = field(
        default=100.0,
        **_meta(
            shape=("N",),
            nonnegative=True,
            broadcast=True,
            unit="N m/rad",
            doc="pd, pid: the position gain",
        ),
    )
    kd: tuple = field(
        default=10.0,
        **_meta(
            shape=("N",),
            nonnegative=True,
            broadcast=True,
            unit="N m s/rad",
            doc="pd, pid: the speed gain",
        ),
    )
    ki: tuple = field(
        default=0.0,
        **_meta(
            shape=("N",),
            nonnegative=True,
            broadcast=True,
            unit="N m/(rad s)",
            doc="pid: the integral gain",
        ),
    )
    ct_bandwidth: tuple = field(
        default=30.0,
        **_meta(
            shape=("N",),
            positive=True,
            broadcast=True,
            unit="rad/s",
            doc="computed_torque: the bandwidth w of e'' + 2 w e' + w² e = 0",
        ),
    )
    sl_lambda: tuple = field(
        default=20.0,
        **_meta(
            shape=("N",),
            positive=True,
            broadcast=True,
            unit="1/s",
            doc="slotine_li: the sliding surface's slope",
        ),
    )
    sl_kd: tuple = field(
        default=50.0,
        **_meta(
            shape=("N",),
            nonnegative=True,
            broadcast=True,
            unit="N m s/rad",
            doc="slotine_li: the gain on the sliding variable s",
        ),
    )
    sl_gain: tuple = field(
        default=0.0,
        **_meta(
            shape=(7,),
            nonnegative=True,
            broadcast=True,
            unit="",
            doc="slotine_li: the adaptation gains of its 7 parameters",
        ),
    )
    sl_fc_width: float = field(
        default=0.02,
        **_meta(
            positive=True,
            unit="rad/s",
            doc="slotine_li: the width of the tanh that stands for sign(dq) in Coulomb terms",
        ),
    )
    params: dict = field(
        default_factory=dict,
        **_meta(unit="", doc="keyword arguments of a user's controller class"),
    )


@dataclass(frozen=True)
class SensorSpec:
    """What the controller measures: the true state plus seeded Gaussian noise."""

    noise_std: tuple = field(
        default=(0.0, 0.0),
        **_meta(
            shape=(2,),
            nonnegative=True,
            unit="rad, rad/s",
            doc="the noise's standard deviation on every position and on every speed",
        ),
    )


@dataclass(frozen=True)
class ChainSpec:
    """A real arm's signal chain around the controller (docs/guide/chain.md), run by the
    engine: sense (encoder, velocity estimate, measurement delay) -> control -> actuate
    (command delay, torque rate, drive bandwidth, DC motor, the torque limit). Each default is
    the ideal stage, which the engine skips: a scenario without a chain runs as without one.

    In a scenario file: ``chain = "lab"`` (a shipped chain, or a chain file's path), or a
    ``[chain]`` table whose ``base`` names one and whose other keys change it."""

    name: str = field(default="ideal", **_meta(unit="", doc="the chain's name, in logs"))
    encoder_counts: tuple = _joints(
        float("inf"),
        "counts/rev",
        "the encoder's counts per revolution of its shaft (inf: exact positions)",
        positive=True,
        allow_inf=True,
    )
    encoder_gear: tuple = _joints(
        1.0,
        "1",
        "revolutions of the encoder's shaft per joint revolution (a motor-side "
        "encoder: the gear ratio)",
        positive=True,
    )
    backlash: tuple = _joints(
        0.0,
        "rad",
        "the play between motor and link that a motor-side encoder reads through: the motor "
        "angle follows the joint only once the joint has crossed the gap",
        nonnegative=True,
    )
    sensor_delay: int = field(
        default=0,
        **_meta(nonnegative=True, unit="periods", doc="what the controller reads is this old"),
    )
    velocity: str = field(
        default="true",
        **_meta(
            choices=VELOCITY_SOURCES,
            unit="",
            doc="the speed the controller reads: the true one (noise added), the backward "
            "difference of the measured positions, or that difference low-pass filtered",
        ),
    )
    velocity_cutoff: float = field(
        default=100.0,
        **_meta(positive=True, unit="Hz", doc="the filtered difference's first-order cutoff"),
    )
    torque_gain: tuple = _joints(
        1.0,
        "1",
        "the torque the drive makes per unit of command (a torque constant's error; "
        "the margins' gain scale)",
        positive=True,
    )
    command_delay: int = field(
        default=0,
        **_meta(
            nonnegative=True, unit="periods", doc="a torque command reaches the drive this late"
        ),
    )
    torque_rate: tuple = _joints(
        float("inf"),
        "N m/s",
        "the drive's largest rate of change of torque (inf: none)",
        positive=True,
        allow_inf=True,
    )
    drive_bandwidth: tuple = _joints(
        float("inf"),
        "Hz",
        "the first-order current (torque) loop's bandwidth (inf: the torque at once)",
        positive=True,
        allow_inf=True,
    )
    motor_constant: tuple = _joints(
        0.0,
        "N m/A",
        "the DC motor's torque constant seen at the joint, gear ratio times Kt "
        "(= back-EMF constant in V s/rad; 0: no motor model)",
        nonnegative=True,
    )
    motor_resistance: tuple = _joints(1.0, "ohm", "its winding's resistance", positive=True)
    motor_voltage: tuple = _joints(
        float("inf"), "V", "the drive's supply voltage", positive=True, allow_inf=True
    )
    motor_current: tuple = _joints(
        float("inf"), "A", "the drive's current limit", positive=True, allow_inf=True
    )

    def is_ideal(self) -> bool:
        """Every stage the identity (its name aside)."""
        return _plain(self) | {"name": "ideal"} == _plain(ideal_chain(len(self.encoder_counts)))


def ideal_chain(n: int) -> ChainSpec:
    """The ideal chain of an n-joint arm."""
    per_joint = {
        f.name: (f.default,) * n for f in fields(ChainSpec) if f.metadata.get("shape") == ("N",)
    }
    return ChainSpec(**per_joint)


@dataclass(frozen=True)
class DisturbanceSpec:
    """An external joint torque: ``torque`` N m over [t0, t0 + duration) for kind = step."""

    kind: str = field(
        default="none", **_meta(choices=DISTURBANCES, unit="", doc="none, or a step torque")
    )
    torque: tuple = field(
        default=0.0,
        **_meta(shape=("N",), broadcast=True, unit="N m", doc="the step's torque on each joint"),
    )
    t0: float = field(default=10.0, **_meta(nonnegative=True, unit="s", doc="when the step starts"))
    duration: float = field(
        default=float("inf"),
        **_meta(positive=True, allow_inf=True, unit="s", doc="how long the step lasts"),
    )


@dataclass(frozen=True)
class EventSpec:
    """A change of the running plant at time t; kind = payload: the tip payload becomes mass kg.

    The plant's MJCF carries the payload body from the start (at plant.payload_mass), and the
    event sets its mass while the loop runs; the controllers are not told.
    """

    kind: str = field(
        **_meta(choices=EVENTS, unit="", doc="payload: the tip payload's mass changes")
    )
    t: float = field(**_meta(nonnegative=True, unit="s", doc="when the event applies"))
    mass: float = field(**_meta(nonnegative=True, unit="kg", doc="the payload's new mass"))


@dataclass(frozen=True)
class EvaluationSpec:
    window: tuple = field(
        **_meta(
            shape=(2,),
            nonnegative=True,
            allow_inf=True,
            unit="s",
            doc="[start, end] of the RMS errors' window (inf: the run's end)",
        )
    )


@dataclass(frozen=True)
class Scenario:
    name: str = field(**_meta(unit="", doc="the scenario's name, in logs and run folders"))
    description: str = field(**_meta(unit="", doc="one line on what the scenario is"))
    duration: float = field(**_meta(positive=True, unit="s", doc="the simulated time of a run"))
    seed: int = field(**_meta(nonnegative=True, unit="", doc="the sensor noise's seed"))
    plant: PlantSpec = field(**_meta(doc="the arm, its start, its limits and its perturbations"))
    identifier: IdentifierSpec = field(**_meta(doc="the RHONN identifier and its EKF (eq. 32-37)"))
    control: ControlSpec = field(**_meta(doc="the controller and its gains"))
    reference: tuple = field(**_meta(doc="one reference shape per joint ([[reference]])"))
    evaluation: EvaluationSpec = field(**_meta(doc="where the summary's errors are taken"))
    sensor: SensorSpec = field(default=SensorSpec(), **_meta(doc="what the controller measures"))
    disturbance: DisturbanceSpec = field(
        default=DisturbanceSpec(), **_meta(doc="an external torque on the joints")
    )
    chain: ChainSpec = field(
        default=None,
        **_meta(
            unit="",
            doc="the sensors and actuators between the plant and the controller ([chain]; "
            "ideal by default)",
        ),
    )
    reference_blend: float = field(
        default=0.0,
        **_meta(
            nonnegative=True,
            unit="s",
            doc="start at rest at plant.initial_q and blend into the references over this long "
            "(0: the references as given, from t = 0)",
        ),
    )
    event: tuple = field(
        default=(), **_meta(doc="changes of the running plant ([[event]], one table each)")
    )
    source: str = field(default="<dict>", compare=False)

    @property
    def n_joints(self) -> int:
        return len(self.plant.initial_q)

    @property
    def steps(self) -> int:
        """Number of control periods in the run."""
        return int(round(self.duration / self.control.period))

    def reference_at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q_ref, dq_ref, ddq_ref at times t, (len(t), n) each, blend included."""
        shapes = list(self.reference)
        q, dq = ref.sample(shapes, t)
        ddq = ref.sample_acceleration(shapes, t)
        return ref.blend_from(np.array(self.plant.initial_q), t, self.reference_blend, q, dq, ddq)

    def event_steps(self) -> list[tuple[int, EventSpec]]:
        """(control step at which it applies, event), in time order."""
        out = [(int(round(e.t / self.control.period)), e) for e in self.event]
        return sorted(out, key=lambda pair: pair[0])

    def to_dict(self) -> dict:
        """The resolved scenario as plain TOML-able data (``load`` accepts it back)."""
        out = _plain(self)
        out.pop("source")
        out["reference"] = [{"kind": _shape_kind(s), **_plain(s)} for s in self.reference]
        if not out["event"]:
            out.pop("event")  # TOML has no empty array of tables
        if self.chain is None or self.chain.is_ideal():
            out.pop("chain")  # the ideal chain: a scenario's dict as without one
        return out


def _shape_kind(shape: Any) -> str:
    return next(k for k, cls in ref.SHAPES.items() if isinstance(shape, cls))


def _plain(obj: Any) -> Any:
    if hasattr(obj, "__dataclass_fields__"):
        return {f.name: _plain(getattr(obj, f.name)) for f in fields(obj)}
    if isinstance(obj, tuple | list):
        return [_plain(v) for v in obj]
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    return obj


# ----------------------------------------------------------------------------- merging


def merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def set_path(data: dict, path: str, value: Any, label: str) -> None:
    """Set data[a][b][i]... from 'a.b.i'; integer parts index lists (reference.0.omega)."""
    parts = path.split(".")
    node: Any = data
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        where = ".".join(parts[: depth + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ScenarioError(f"override '{path}': {where}: no such list index")
            key: Any = int(part)
        elif isinstance(node, dict):
            key = part
            if not last and key not in node and depth == 0 and key in OPTIONAL_SECTIONS:
                node[key] = {}
            if not last and depth == 0 and key == "chain" and isinstance(node.get(key), str):
                node[key] = {"base": node[key]}  # a named chain, changed field by field
            if not last and key not in node:
                raise ScenarioError(f"override '{path}': {where}: no such table")
        else:
            raise ScenarioError(f"override '{path}': {where}: not a table")
        if last:
            node[key] = value
        else:
            node = node[key]


# -------------------------------------------------------------------------- validation


def build(data: dict, label: str) -> Scenario:
    def fail(path: str, msg: str) -> None:
        raise ScenarioError(f"scenario {label}: {path}: {msg}")

    if not isinstance(data, dict):
        fail("<top>", "must be a table")
    plant = data.get("plant")
    if not isinstance(plant, dict) or "initial_q" not in plant:
        fail("plant.initial_q", "missing (it sets the number of joints)")
    q0 = plant["initial_q"]
    if not isinstance(q0, list) or not q0:
        fail("plant.initial_q", "must be a non-empty array of numbers")
    n = len(q0)

    values: dict[str, Any] = {}
    for f in fields(Scenario):
        if f.name == "source":
            continue
        if f.name not in data:
            if f.type in ("SensorSpec", "DisturbanceSpec", "ChainSpec"):
                data[f.name] = {}  # optional sections
            elif f.default is not MISSING:
                data[f.name] = list(f.default) if isinstance(f.default, tuple) else f.default
            else:
                fail(f.name, "missing")
        raw = data[f.name]
        if f.name == "reference":
            values[f.name] = _references(raw, n, fail)
        elif f.name == "chain":
            values[f.name] = _chain(raw, n, fail)
        elif f.name == "event":
            if not isinstance(raw, list) or not all(isinstance(e, dict) for e in raw):
                fail("event", "must be an array of tables ([[event]])")
            values[f.name] = tuple(
                _section(EventSpec, e, f"event[{i}]", n, fail) for i, e in enumerate(raw)
            )
        elif f.type in (
            "PlantSpec",
            "IdentifierSpec",
            "ControlSpec",
            "EvaluationSpec",
            "SensorSpec",
            "DisturbanceSpec",
        ):
            cls = globals()[f.type]
            values[f.name] = _section(cls, raw, f.name, n, fail)
        else:
            values[f.name] = _value(raw, f, f.name, n, fail)
    unknown = sorted(set(data) - {f.name for f in fields(Scenario)})
    if unknown:
        fail(unknown[0], "unknown key")
    scenario = Scenario(**values, source=label)
    _check_consistency(scenario, fail)
    return scenario


def _section(cls, raw: Any, path: str, n: int, fail) -> Any:
    if not isinstance(raw, dict):
        fail(path, "must be a table")
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(raw) - names)
    if unknown:
        fail(f"{path}.{unknown[0]}", f"unknown key (allowed: {', '.join(sorted(names))})")
    out = {}
    for f in fields(cls):
        if f.name in raw:
            value = raw[f.name]
        elif f.default is not MISSING:  # an optional field: its default, validated alike
            value = list(f.default) if isinstance(f.default, tuple) else f.default
        elif f.default_factory is not MISSING:
            value = f.default_factory()
        else:
            fail(f"{path}.{f.name}", "missing")
        out[f.name] = _value(value, f, f"{path}.{f.name}", n, fail)
    return cls(**out)


def _chain(raw: Any, n: int, fail) -> ChainSpec:
    """A chain from its name or path, or a table that may name a ``base`` chain."""
    from ..resources import chain_table

    if isinstance(raw, str):
        raw = {"base": raw}
    if not isinstance(raw, dict):
        fail("chain", "must be a chain's name, a chain file's path or a table")
    raw = dict(raw)
    base = raw.pop("base", None)
    if base is not None:
        if not isinstance(base, str):
            fail("chain.base", f"must be a chain's name or path, got {base!r}")
        try:
            table = chain_table(base)
        except ValueError as exc:
            fail("chain", str(exc))
        if table is None:
            fail("chain", f"no shipped chain named {base!r} and no such file")
        raw = merge(table, raw)
    return _section(ChainSpec, raw, "chain", n, fail)


def _references(raw: Any, n: int, fail) -> tuple:
    if not isinstance(raw, list) or not all(isinstance(r, dict) for r in raw):
        fail("reference", "must be an array of tables ([[reference]]), one per joint")
    if len(raw) != n:
        fail("reference", f"must have {n} entries (one per joint), got {len(raw)}")
    shapes = []
    for i, item in enumerate(raw):
        path = f"reference[{i}]"
        kind = item.get("kind")
        if kind not in ref.SHAPES:
            fail(f"{path}.kind", f"must be one of {', '.join(ref.SHAPES)}, got {kind!r}")
        cls = ref.SHAPES[kind]
        allowed = {f.name for f in fields(cls)}
        params = {k: v for k, v in item.items() if k != "kind"}
        unknown = sorted(set(params) - allowed)
        if unknown:
            fail(f"{path}.{unknown[0]}", f"unknown key for {kind} (allowed: {sorted(allowed)})")
        for key, value in params.items():
            params[key] = _number(value, f"{path}.{key}", fail)
        if kind == "smooth_step" and params.get("duration", 1.0) <= 0:
            fail(f"{path}.duration", "must be > 0")
        shapes.append(cls(**params))
    return tuple(shapes)


def _number(value: Any, path: str, fail, allow_inf: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        fail(path, f"must be a number, got {type(value).__name__} {value!r}")
    value = float(value)
    if math.isnan(value) or (math.isinf(value) and not allow_inf):
        fail(path, f"must be finite, got {value}")
    return value


def _value(raw: Any, f, path: str, n: int, fail) -> Any:
    meta = f.metadata
    allow_inf = meta.get("allow_inf", False)
    if f.type == "dict":
        if not isinstance(raw, dict):
            fail(path, f"must be a table, got {type(raw).__name__}")
        return copy.deepcopy(raw)
    if f.type == "str":
        if not isinstance(raw, str):
            fail(path, f"must be a string, got {type(raw).__name__}")
        if meta.get("or_class") and ":" in raw:
            module, _, name = raw.rpartition(":")
            if not module or not name.isidentifier():
                fail(
                    path,
                    f"a controller class is 'package.module:Class' or 'file.py:Class', got {raw!r}",
                )
            return raw
        if "choices" in meta and raw not in meta["choices"]:
            extra = " or 'package.module:Class'" if meta.get("or_class") else ""
            fail(path, f"must be one of {', '.join(meta['choices'])}{extra}, got {raw!r}")
        return raw
    if f.type == "int":
        if isinstance(raw, bool) or not isinstance(raw, int):
            fail(path, f"must be an integer, got {type(raw).__name__} {raw!r}")
        if meta.get("nonnegative") and raw < 0:
            fail(path, "must be >= 0")
        return raw
    if f.type == "float":
        value = _number(raw, path, fail, allow_inf)
        _check_sign(np.array(value), meta, path, fail)
        return value
    if "strings" in meta:
        return validate_strings(raw, meta["strings"], path, fail)
    shape = tuple(n if d == "N" else d for d in meta["shape"])
    if meta.get("broadcast") and isinstance(raw, int | float) and not isinstance(raw, bool):
        raw = [raw] * shape[0]  # one number for every joint
    elif meta.get("broadcast") and isinstance(raw, list) and len(raw) != shape[0] and raw:
        fail(path, f"must be one number or an array of length {shape[0]}, got {len(raw)}")
    elif meta.get("broadcast") and not isinstance(raw, list):
        fail(path, f"must be one number or an array of length {shape[0]}, got {raw!r}")
    arr = _array(raw, shape, path, fail, allow_inf)
    _check_sign(arr, meta, path, fail)
    for i, mat in enumerate(arr if arr.ndim == 3 else []):
        if meta.get("pd"):
            if not np.allclose(mat, mat.T, rtol=1e-12, atol=0.0):
                fail(f"{path}[{i}]", "must be symmetric")
            if np.linalg.eigvalsh(mat).min() <= 0:
                fail(f"{path}[{i}]", "must be positive definite")
        if meta.get("nonsingular") and abs(np.linalg.det(mat)) <= 1e-300:
            fail(f"{path}[{i}]", "must be nonsingular (Pbar = K'PK must be positive definite)")
    return _tuple(arr)


def validate_strings(raw: Any, width: int, path: str, fail) -> tuple:
    """An array of strings (width 1), or of arrays of ``width`` strings each."""
    if not isinstance(raw, list):
        fail(path, f"must be an array, got {type(raw).__name__} {raw!r}")
    out = []
    for i, item in enumerate(raw):
        where = f"{path}[{i}]"
        items = [item] if width == 1 else item
        if width > 1 and (not isinstance(item, list) or len(item) != width):
            fail(where, f"must be an array of {width} strings, got {item!r}")
        for k, s in enumerate(items):
            if not isinstance(s, str) or not s:
                fail(
                    where if width == 1 else f"{where}[{k}]",
                    f"must be a non-empty string, got {s!r}",
                )
        out.append(item if width == 1 else tuple(item))
    return tuple(out)


def _array(raw: Any, shape: tuple, path: str, fail, allow_inf: bool) -> np.ndarray:
    def walk(node, dims, where):
        if not dims:
            return _number(node, where, fail, allow_inf)
        if not isinstance(node, list):
            fail(where, f"must be an array of length {dims[0]}, got {type(node).__name__}")
        if len(node) != dims[0]:
            fail(where, f"must have length {dims[0]}, got {len(node)}")
        return [walk(v, dims[1:], f"{where}[{i}]") for i, v in enumerate(node)]

    return np.array(walk(raw, shape, path), dtype=float)


def _check_sign(arr: np.ndarray, meta: dict, path: str, fail) -> None:
    if meta.get("positive") and not np.all(arr > 0):
        fail(path, "must be > 0")
    if meta.get("nonnegative") and not np.all(arr >= 0):
        fail(path, "must be >= 0")
    if meta.get("unit_interval") and not np.all((arr >= 0) & (arr <= 1)):
        fail(path, "must lie in [0, 1] (the paper's 0 <= eta <= 1)")


def _tuple(arr: np.ndarray) -> Any:
    return tuple(_tuple(a) for a in arr) if arr.ndim else float(arr)


def _check_consistency(s: Scenario, fail) -> None:
    ratio = s.control.period / s.plant.timestep
    if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
        fail(
            "control.period",
            f"{s.control.period} s is not an integer multiple of plant.timestep "
            f"{s.plant.timestep} s",
        )
    steps = s.duration / s.control.period
    if not steps <= MAX_STEPS:  # step k is k * T in float: exact only up to 2^53
        fail(
            "duration",
            f"{s.duration:g} s is more than the {MAX_STEPS:.3g} control periods a run can count",
        )
    if abs(steps - round(steps)) > 1e-6 * max(steps, 1.0):
        fail("duration", f"{s.duration} s is not a whole number of control periods")
    start, end = s.evaluation.window
    if not start < end:
        fail("evaluation.window", f"start {start} must be before end {end}")
    if s.plant.kind == "euler" and s.control.period != s.plant.timestep:
        fail("plant.timestep", "the Euler plant of eq. (36) steps once per control period")
    for i, e in enumerate(s.event):
        if e.t >= s.duration:
            fail(f"event[{i}].t", f"{e.t} s is not before the run ends ({s.duration} s)")
        if s.plant.kind != "mujoco":
            fail(f"event[{i}]", "events change the running MuJoCo model: needs plant.kind=mujoco")


def with_changes(s: Scenario, **changes: Any) -> Scenario:
    """A new validated scenario with dotted-path changes, e.g. duration=5.0."""
    data = s.to_dict()
    for path, value in changes.items():
        set_path(data, path.replace("__", "."), value, s.source)
    return build(data, s.source)
