"""The MJCF conventions that make a MuJoCo file a controllable arm.

- The controlled joints are the hinge and slide joints driven by ``motor`` actuators (gain
  fixed, no bias, no dynamics), in the MJCF's joint order. The torque (force, for a slide) on a
  joint is gear x ctrl.
- Its limit is the smallest of ctrlrange x gear, the actuator's forcerange and the joint's
  actuatorfrcrange, those that are limited; none limited: no limit.
- Every other joint and actuator is left to the physics: passive joints, ctrl 0.
- Position and velocity servos (Menagerie's norm) become motors on the same joints under
  ``plant.actuation = "torque"``, keeping their force limits (``to_torque``).
- Anything else is refused with one line naming the element: a floating base, an actuator on
  a tendon, a site or a body, two motors on one joint, no motor at all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco

from ..errors import ScenarioError

_JOINT_KIND = {
    int(mujoco.mjtJoint.mjJNT_HINGE): "hinge",
    int(mujoco.mjtJoint.mjJNT_SLIDE): "slide",
    int(mujoco.mjtJoint.mjJNT_BALL): "ball",
    int(mujoco.mjtJoint.mjJNT_FREE): "free",
}
_GAIN_FIXED = mujoco.mjtGain.mjGAIN_FIXED
_BIAS_NONE, _BIAS_AFFINE = mujoco.mjtBias.mjBIAS_NONE, mujoco.mjtBias.mjBIAS_AFFINE
_DYN_NONE = mujoco.mjtDyn.mjDYN_NONE


def _name(m: mujoco.MjModel, obj, i: int, fallback: str) -> str:
    return mujoco.mj_id2name(m, obj, i) or f"{fallback}{i}"


def servo_kind(gaintype, biastype, gainprm, biasprm, dyntype) -> str:
    """'motor', 'position', 'velocity' or 'other' for an actuator's parameters."""
    if gaintype != _GAIN_FIXED:
        return "other"
    if biastype == _BIAS_NONE and dyntype == _DYN_NONE:
        return "motor"
    if biastype == _BIAS_AFFINE and biasprm[0] == 0:
        if biasprm[1] == -gainprm[0] and gainprm[0] != 0:
            return "position"
        if biasprm[1] == 0 and biasprm[2] == -gainprm[0] and gainprm[0] != 0:
            return "velocity"
    return "other"


def actuator_kind(m: mujoco.MjModel, a: int) -> str:
    """``servo_kind`` of actuator a of a compiled model."""
    return servo_kind(m.actuator_gaintype[a], m.actuator_biastype[a], m.actuator_gainprm[a],
                      m.actuator_biasprm[a], m.actuator_dyntype[a])  # fmt: skip


def to_torque(spec: mujoco.MjSpec) -> list[str]:
    """Turn the position and velocity servos on joints into motors on the same joints.

    The servo's gear and force limits stay; its ctrlrange (a position or a speed) goes, since
    ctrl becomes a torque. Returns the names of the actuators changed.
    """
    changed = []
    for act in spec.actuators:
        kind = servo_kind(act.gaintype, act.biastype, act.gainprm, act.biasprm, act.dyntype)
        if act.trntype != mujoco.mjtTrn.mjTRN_JOINT or kind not in ("position", "velocity"):
            continue
        act.gaintype, act.biastype, act.dyntype = _GAIN_FIXED, _BIAS_NONE, _DYN_NONE
        act.gainprm = [1.0] + [0.0] * (len(act.gainprm) - 1)
        act.biasprm = [0.0] * len(act.biasprm)
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        changed.append(act.name or f"actuator{len(changed)}")
    return changed


@dataclass(frozen=True)
class ArmLayout:
    """Which joints of a compiled model are controlled, where their state is, and how."""

    joint_names: tuple[str, ...]  # controlled joints, MJCF order
    joint_kinds: tuple[str, ...]  # hinge or slide
    qpos_adr: tuple[int, ...]
    dof_adr: tuple[int, ...]
    actuators: tuple[int, ...]  # the motor of each controlled joint
    gear: tuple[float, ...]
    model_limit: tuple[float, ...]  # from the model's ranges (inf: none)
    passive_joints: tuple[str, ...]
    passive_actuators: tuple[str, ...]  # left at ctrl 0
    simple: bool  # qpos = qvel = ctrl = the controlled joints, gear 1 (the C kernel's case)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)


def layout(m: mujoco.MjModel, where: str = "plant.model") -> ArmLayout:
    """The arm a compiled model is, by the conventions above; bad models get one line."""
    for j in range(m.njnt):
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            body = _name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.jnt_bodyid[j]), "body")
            raise ScenarioError(
                f"{where}: joint '{_name(m, mujoco.mjtObj.mjOBJ_JOINT, j, 'joint')}' of body "
                f"'{body}' is a free joint (a floating base); the testbed drives fixed-base arms"
            )
    driven: dict[int, int] = {}
    passive_acts = []
    for a in range(m.nu):
        name = _name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a, "actuator")
        trn = m.actuator_trntype[a]
        kind = actuator_kind(m, a)
        if trn != mujoco.mjtTrn.mjTRN_JOINT:
            what = {int(mujoco.mjtTrn.mjTRN_TENDON): "a tendon",
                    int(mujoco.mjtTrn.mjTRN_SITE): "a site",
                    int(mujoco.mjtTrn.mjTRN_BODY): "a body"}.get(int(trn), "no joint")  # fmt: skip
            raise ScenarioError(
                f"{where}: actuator '{name}' acts on {what}; only joint actuators are supported"
            )
        j = int(m.actuator_trnid[a, 0])
        jkind = _JOINT_KIND[int(m.jnt_type[j])]
        if kind != "motor":
            passive_acts.append(name)
            continue
        if jkind not in ("hinge", "slide"):
            raise ScenarioError(
                f"{where}: actuator '{name}' drives {jkind} joint "
                f"'{_name(m, mujoco.mjtObj.mjOBJ_JOINT, j, 'joint')}'; motors must drive hinge "
                "or slide joints"
            )
        if j in driven:
            raise ScenarioError(
                f"{where}: joint '{_name(m, mujoco.mjtObj.mjOBJ_JOINT, j, 'joint')}' has two "
                f"motors ('{_name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, driven[j], 'actuator')}' "
                f"and '{name}'); one per joint"
            )
        if m.actuator_gear[a, 0] == 0:
            raise ScenarioError(f"{where}: actuator '{name}' has gear 0")
        driven[j] = a
    if not driven:
        servos = f" ({len(passive_acts)} servos: set plant.actuation = \"torque\")" if (
            passive_acts) else ""  # fmt: skip
        raise ScenarioError(f"{where}: no joint is driven by a motor actuator{servos}")
    joints = sorted(driven)
    acts = [driven[j] for j in joints]
    gear = [float(m.actuator_gear[a, 0]) for a in acts]
    limits = [_limit(m, a, j) for a, j in zip(acts, joints, strict=True)]
    passive = [_name(m, mujoco.mjtObj.mjOBJ_JOINT, j, "joint") for j in range(m.njnt)
               if j not in driven]  # fmt: skip
    qadr = [int(m.jnt_qposadr[j]) for j in joints]
    dadr = [int(m.jnt_dofadr[j]) for j in joints]
    n = len(joints)
    simple = (m.nq == m.nv == m.nu == n and qadr == list(range(n)) and dadr == list(range(n))
              and acts == list(range(n)) and all(g == 1.0 for g in gear))  # fmt: skip
    return ArmLayout(
        joint_names=tuple(_name(m, mujoco.mjtObj.mjOBJ_JOINT, j, "joint") for j in joints),
        joint_kinds=tuple(_JOINT_KIND[int(m.jnt_type[j])] for j in joints),
        qpos_adr=tuple(qadr), dof_adr=tuple(dadr), actuators=tuple(acts), gear=tuple(gear),
        model_limit=tuple(limits), passive_joints=tuple(passive),
        passive_actuators=tuple(passive_acts), simple=simple,
    )  # fmt: skip


def _limit(m: mujoco.MjModel, a: int, j: int) -> float:
    """The largest torque magnitude the model lets actuator a put on joint j, both ways."""
    out = math.inf
    gear = abs(float(m.actuator_gear[a, 0]))
    if m.actuator_ctrllimited[a]:
        out = min(out, gear * min(abs(x) for x in m.actuator_ctrlrange[a]))
    if m.actuator_forcelimited[a]:
        out = min(out, min(abs(x) for x in m.actuator_forcerange[a]))
    if m.jnt_actfrclimited[j]:
        out = min(out, min(abs(x) for x in m.jnt_actfrcrange[j]))
    return float(out)


def home_qpos(m: mujoco.MjModel) -> tuple[list[float], str]:
    """The full qpos of the ``home`` keyframe, or qpos0; and which it was."""
    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
    if key >= 0:
        return [float(x) for x in m.key_qpos[key]], "keyframe 'home'"
    return [float(x) for x in m.qpos0], "qpos0"


def joint_ranges(m: mujoco.MjModel, lay: ArmLayout) -> list[tuple[float, float] | None]:
    """Each controlled joint's range, None where it is not limited."""
    out = []
    for name in lay.joint_names:
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        out.append(tuple(float(x) for x in m.jnt_range[j]) if m.jnt_limited[j] else None)
    return out
