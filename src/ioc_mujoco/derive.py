"""A scenario for any MuJoCo arm: ``ioc-mujoco run --model PATH.xml``.

From a base scenario (``default``, or ``--scenario``) and an MJCF file, per joint:
- the initial pose from the ``home`` keyframe, or qpos0; at rest; the identifier starting from
  it (its state, and the bias weight of each position neuron);
- sine references around that pose, scaled to each joint's range, blended in from rest;
- torque limits from the model (ctrlrange x gear, forcerange, actuatorfrcrange);
- the integrator, and the timestep when it divides the control period, as the file has them;
- gains designed from a short **identification experiment on the plant**: one control period
  from rest at the initial pose under a torque pulse of +d and of -d on each joint alone; the
  difference of the speeds it reaches is b_i = T [D(q0)^-1]_ii, the one-period gain from torque
  to speed, measured, not read from the model. (Gravity and the other drifts are the same in
  both pulses and cancel.)

The gains, for a common design bandwidth w (``BANDWIDTH``, or ``--bandwidth``), with
m_i = T / b_i the effective inertia the experiment found:
- PD and PID: kp = m w^2, kd = 2 m w (critically damped at w), PID ki = m w^3 / 10;
- computed torque: bandwidth w (it has the model, it needs no experiment);
- inverse optimal (eq. 38), without ``--bandwidth``: the design the searches of ``ioc-mujoco
  study`` found on every arm (``SEARCHED``; docs/results/study_arms.md): w'2_i = 2 b_i (a factor of
  margin: where the true gain along the path exceeds w'2 the deadbeat loop below diverges, as
  on iiwa14 with w'2 = b), a law that corrects the whole predicted speed error each period
  (x = w'2^2 Pbar22 = 2 phi / (2 gain - phi) with phi = min(1, gain): x = 2), Pbar's ratio
  c = b12/b22 = w/2, and a fast EKF (P(0), Q, R, eta below). Its tracking error is then its
  identification error (0.02 to 0.16 mrad on eight arms, against 0.5 to 142 mrad for the
  bandwidth design);
- inverse optimal with ``--bandwidth w`` (the bandwidth design): w'2_i = b_i, Pbar's ratio
  w/2 and x such that the law corrects phi = 2wT of the predicted speed error per period; the
  identifier's values are the base's first joint's. Under a slow load such as gravity this
  design is the PD's error times 1 - 2wT ("a PD in disguise": a property of this design,
  not of the method).
So every controller starts from the same measured number; the controllers never read the
model (the model-based baselines get the nominal one, as always).

Everything else comes from the base scenario (the identifier's hyperparameters, the law, the
controller kind, the duration, perturbations...); its per-joint values that do not have one
entry per joint of the model are broadcast from its first joint. ``--set`` overrides win over
both the base and the derivation.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import mujoco
import numpy as np

from .arms.mjcf import (
    actuator_kind,
    choose_joints,
    home_qpos,
    joint_name,
    joint_ranges,
    layout,
    to_torque,
)
from .arms.reach import check_references
from .errors import ScenarioError
from .paper.inverse_optimal import LAW_GAINS
from .plants.mujoco_arm import _INTEGRATORS, MujocoArm, exclude_contacts, load_spec, model_file
from .scenario import build, set_path
from .scenario.schema import validate_strings

BANDWIDTH = 20.0  # rad/s: the closed-loop bandwidth every derived design aims at
# The neural controller's starting design found by the searches (docs/results/study_arms.md): eq. 9,
# w'2 = MARGIN b, a deadbeat correction (x = 2), and these EKF values for every joint.
SEARCHED = {"margin": 2.0, "P0": 1e5, "Q": 0.08, "R": 0.03, "eta": [1.0, 1.0]}
PULSE = 0.01  # the identification pulse, as a fraction of the torque limit
PULSE_UNLIMITED = 1.0  # N m, when the joint has no torque limit
SINE_FRACTION = 0.25  # reference amplitude: this fraction of the joint's half-range
SINE_UNLIMITED = {"hinge": 0.5, "slide": 0.05}  # rad or m, for a joint without a range
SINE_MAX = {"hinge": 0.8, "slide": 0.1}
BLEND_S = 1.0  # the references are blended in from rest over this long

_PER_JOINT = {  # section -> fields with a leading joint dimension
    "plant": (
        "initial_q",
        "initial_dq",
        "torque_limit",
        "mass_scale",
        "inertia_scale",
        "damping_scale",
        "coulomb_friction",
    ),
    "identifier": ("beta", "w_fixed", "eta", "initial_state", "initial_weights", "P0", "Q", "R"),
    "control": ("P", "K", "kp", "kd", "ki", "ct_bandwidth", "sl_lambda", "sl_kd"),
    "disturbance": ("torque",),
}


def derive(
    base: dict, model: str | Path, overrides=(), bandwidth: float | None = None
) -> tuple[dict, list[str]]:
    """The plain data of a scenario for the arm in ``model`` (see the module's docstring), and
    one-line notes on what was derived. ``overrides`` ((path, value) pairs) are applied before
    the identification experiment, so that it runs on the plant the run will drive;
    ``bandwidth`` (rad/s) is the design's w (None: ``BANDWIDTH``, and the neural controller
    starts from the searched design)."""
    data = copy.deepcopy(base)
    period = float(data.get("control", {}).get("period", 0.001))
    searched = bandwidth is None
    bandwidth = BANDWIDTH if searched else bandwidth
    if not 0 < bandwidth < 1.0 / (2.0 * period):  # before any work on the model
        raise ScenarioError(
            f"--bandwidth: must be in (0, {1.0 / (2.0 * period):g}) rad/s "
            "(the velocity correction per period, 2 w T, below 1)"
        )
    path = model_file(str(model))
    spec = load_spec(path, "--model")
    plant = data.setdefault("plant", {})
    plant["model"] = str(path)
    data["name"] = f"{data.get('name', 'scenario')}-{path.stem}"
    data["description"] = (
        f"{data.get('name')}: derived for {path.name} by ioc-mujoco run --model (derive.py)"
    )
    notes = []
    given = _given(data, overrides)
    exclude_contacts(spec, given["plant.exclude_contacts"])
    m = spec.compile()
    kinds = {
        actuator_kind(m, a)
        for a in range(m.nu)
        if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
    }
    servos = bool(kinds & {"position", "velocity"})
    if servos and "motor" not in kinds and plant.get("actuation", "motor") == "motor":
        plant["actuation"] = "torque"
        notes.append(
            f"{path.name}: driven by servos; plant.actuation = torque (servos become torque motors)"
        )
    if plant.get("actuation") == "torque":  # the servos of the joints to control only
        chosen, _ = choose_joints(m, given["plant.joints"], servos=True)
        to_torque(spec, {joint_name(m, j) for j in chosen})
        m = spec.compile()
    lay = layout(m, f"--model {path.name}", given["plant.joints"])
    n = lay.n_joints
    home, where = home_qpos(m)
    q0 = [home[a] for a in lay.qpos_adr]
    _timing(data, spec, period)
    _broadcast(data, n)
    plant["initial_q"] = q0
    plant["initial_dq"] = [0.0] * n
    plant["torque_limit"] = list(lay.model_limit)
    notes.append(f"{path.name}: {n} joints driven ({', '.join(lay.joint_names)}), start at {where}")
    # The identifier starts predicting the start pose (its bias weight and state), so that the
    # first step does not see an error of the whole pose: with zero weights the seven-joint
    # arm's first torques hit 56 N m, with these 1.5, for the same tracking afterwards.
    idf = data.setdefault("identifier", {})
    idf["initial_state"] = [[float(q), 0.0] for q in q0]
    idf["initial_weights"] = [[[0.0, float(q)], [0.0, 0.0]] for q in q0]
    data["reference"] = _references(m, lay, q0)
    data["reference_blend"] = max(float(data.get("reference_blend", 0.0)), BLEND_S)
    reach = check_references(
        m,
        lay,
        q0,
        [r["amplitude"] for r in data["reference"]],
        [r["omega"] for r in data["reference"]],
        given["duration"],
        data["reference_blend"],
        f"{path.name}: ",
    )
    for r, amplitude in zip(data["reference"], reach.amplitudes, strict=True):
        r["amplitude"] = amplitude
    notes += reach.notes
    for p, v in overrides:
        set_path(data, p, v, f"--model {path.name}")
    b = identify(data)
    notes.append(
        f"{path.name}: identification experiment: b = T D^-1_ii = "
        + ", ".join(f"{x:.3g}" for x in b)
    )
    _design(data, b, period, bandwidth, searched)
    for p, v in overrides:  # the user's values win over the design
        set_path(data, p, v, f"--model {path.name}")
    return data, notes


def _given(data: dict, overrides) -> dict:
    """The fields the derivation needs before the overrides are applied: which joints, which
    contacts to leave out, and the duration the references are checked over."""
    probe = {"plant": dict(data.get("plant", {})), "duration": data.get("duration", 20.0)}
    for p, v in overrides:
        if p in ("plant.joints", "plant.exclude_contacts", "duration"):
            set_path(probe, p, v, "--set")
    plant = probe["plant"]
    out = {"duration": probe["duration"]}
    for key in ("joints", "exclude_contacts"):  # validated as the schema will
        raw = plant.get(key, [])
        out[f"plant.{key}"] = validate_strings(
            raw, 1 if key == "joints" else 2, f"plant.{key}", _fail
        )
    if (
        isinstance(out["duration"], bool)
        or not isinstance(out["duration"], int | float)
        or (not out["duration"] > 0)
    ):
        _fail("duration", f"must be a positive number, got {out['duration']!r}")
    return out


def _fail(path: str, msg: str) -> None:
    raise ScenarioError(f"--model: {path}: {msg}")


def _timing(data: dict, spec: mujoco.MjSpec, period: float) -> None:
    """The file's integrator, its timestep where it divides the period, and the MuJoCo plant."""
    plant = data["plant"]
    names = {v: k for k, v in _INTEGRATORS.items()}
    if spec.option.integrator in names:
        plant["integrator"] = names[spec.option.integrator]
    ratio = period / spec.option.timestep
    if abs(ratio - round(ratio)) < 1e-9 * ratio and round(ratio) >= 1:
        plant["timestep"] = float(spec.option.timestep)  # else the scenario's (the plant notes it)
    plant["kind"] = "mujoco"


def _broadcast(data: dict, n: int) -> None:
    """Per-joint fields that do not fit n joints: the first joint's value for every joint."""
    for section, keys in _PER_JOINT.items():
        table = data.get(section)
        if not isinstance(table, dict):
            continue
        for key in keys:
            value = table.get(key)
            if isinstance(value, list) and value and len(value) != n:
                table[key] = [copy.deepcopy(value[0]) for _ in range(n)]


def _references(m: mujoco.MjModel, lay, q0: list[float]) -> list[dict]:
    out = []
    for i, (rng, kind) in enumerate(zip(joint_ranges(m, lay), lay.joint_kinds, strict=True)):
        if rng is None:
            amp = SINE_UNLIMITED[kind]
        else:  # room on both sides of the start, within the range
            room = min(q0[i] - rng[0], rng[1] - q0[i])
            amp = min(SINE_FRACTION * (rng[1] - rng[0]) / 2, 0.9 * max(room, 0.0))
        amp = min(amp, SINE_MAX[kind])
        omega = 0.5 + 0.1 * i  # distinct frequencies: the joints do not move in lockstep
        out.append(
            {
                "kind": "sine",
                "amplitude": float(amp),
                "omega": omega,
                "phase": 0.0,
                "offset": float(q0[i]),
            }
        )
    return out


def identify(data: dict) -> np.ndarray:
    """b_i = (dq_i(+d) - dq_i(-d)) / 2d after one control period from rest at the initial
    pose, joint i pulsed alone: an experiment on the plant, through its step interface."""
    probe = copy.deepcopy(data)
    n = len(probe["plant"]["initial_q"])
    probe["plant"]["initial_dq"] = [0.0] * n
    probe.setdefault("identifier", {})["w_fixed"] = [[0.001, 1.0]] * n  # placeholders
    probe["event"] = []
    probe["duration"] = max(float(probe.get("duration", 1.0)), 1.0)
    arm = MujocoArm(build(probe, "identification experiment"))
    limits = arm.torque_limit
    b = np.empty(n)
    for i in range(n):
        d = PULSE * limits[i] if math.isfinite(limits[i]) else PULSE_UNLIMITED
        speeds = []
        for sign in (1.0, -1.0):
            arm.reset()
            u = [0.0] * n
            u[i] = sign * d
            arm.step(u)
            speeds.append(arm.state()[1][i])
        b[i] = (speeds[0] - speeds[1]) / (2 * d)
    if not np.all(np.isfinite(b)) or np.any(b <= 0):
        bad = int(np.flatnonzero(~(np.isfinite(b) & (b > 0)))[0])
        raise ScenarioError(
            f"--model: the identification experiment found no positive torque "
            f"-> speed gain on joint {arm.joint_names[bad]} "
            f"(b = {b[bad]:g})"
        )
    return b


def _design(data: dict, b: np.ndarray, period: float, w: float, searched: bool = False) -> None:
    n = len(b)
    mass = period / b
    ctl = data.setdefault("control", {})
    idf = data.setdefault("identifier", {})
    gain = LAW_GAINS[ctl.get("law", "eq9")]
    if searched:  # deadbeat: the whole predicted speed error each period (x = 2)
        phi = min(1.0, gain)
        w2 = SEARCHED["margin"] * b
        idf.update({k: [SEARCHED[k]] * n for k in ("P0", "Q", "R")})
        idf["eta"] = [list(SEARCHED["eta"]) for _ in range(n)]
    else:
        phi = 2.0 * w * period
        w2 = b
    x = 2.0 * phi / (2.0 * gain - phi)
    c = w / 2.0
    w1 = idf.get("w_fixed", [[period, 1.0]])[0][0]
    idf["w_fixed"] = [[w1, float(wi)] for wi in w2]
    # Pbar = K' P K with K = diag(k11, 1) and P = p [[1, r], [r, 1]]: b22 = p, b12 = k11 p r
    r = 0.5
    p = [x / (wi * wi) for wi in w2]
    ctl["P"] = [[[pi, r * pi], [r * pi, pi]] for pi in p]
    ctl["K"] = [[[c / r, 0.0], [0.0, 1.0]] for _ in range(n)]
    ctl["kp"] = [float(mi * w * w) for mi in mass]
    ctl["kd"] = [float(2.0 * mi * w) for mi in mass]
    ctl["ki"] = [float(mi * w**3 / 10.0) for mi in mass]
    ctl["ct_bandwidth"] = [w] * n
