"""The MJCF conventions that make a MuJoCo file a controllable arm.

- The controlled joints are the hinge and slide joints driven by ``motor`` actuators (gain
  fixed, no bias, no dynamics), in the MJCF's joint order, but for the joints coupled to
  another joint (``coupled_joints``: gripper fingers, closed linkages), which are left to the
  physics. ``plant.joints`` chooses them instead (``choose_joints``: names or patterns).
  The torque (force, for a slide) on a joint is gear x ctrl.
- Its limit is the smallest of ctrlrange x gear, the actuator's forcerange and the joint's
  actuatorfrcrange, those that are limited; none limited: no limit.
- Every other joint is passive, and every other actuator (on a tendon, a site, a body, a
  servo, a motor of a joint left out) holds a stated ctrl: the ``home`` keyframe's, else 0.
- Position and velocity servos (Menagerie's norm) become motors on the same joints under
  ``plant.actuation = "torque"``, keeping their force limits (``to_torque``); only the servos
  of the joints to be controlled change, so that a gripper's servo keeps holding its target.
- Refused, with one line naming the element: a floating base, two motors on one joint, a motor
  on a ball joint, and a model where no controllable joint remains.
"""

from __future__ import annotations

import fnmatch
import math
import re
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
_TRN_WHAT = {
    int(mujoco.mjtTrn.mjTRN_TENDON): "a tendon",
    int(mujoco.mjtTrn.mjTRN_SITE): "a site",
    int(mujoco.mjtTrn.mjTRN_BODY): "a body",
}
_OBJ = mujoco.mjtObj


def _name(m: mujoco.MjModel, obj, i: int, fallback: str) -> str:
    return mujoco.mj_id2name(m, obj, i) or f"{fallback}{i}"


def joint_name(m: mujoco.MjModel, j: int) -> str:
    return _name(m, _OBJ.mjOBJ_JOINT, j, "joint")


def body_name(m: mujoco.MjModel, b: int) -> str:
    return _name(m, _OBJ.mjOBJ_BODY, b, "body")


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
    return servo_kind(
        m.actuator_gaintype[a],
        m.actuator_biastype[a],
        m.actuator_gainprm[a],
        m.actuator_biasprm[a],
        m.actuator_dyntype[a],
    )


def to_torque(spec: mujoco.MjSpec, joints: set[str] | None = None) -> list[str]:
    """Turn the position and velocity servos on joints (those named in ``joints``, or all)
    into motors on the same joints.

    The servo's gear and force limits stay; its ctrlrange (a position or a speed) goes, since
    ctrl becomes a torque. Returns the names of the actuators changed.
    """
    changed = []
    for act in spec.actuators:
        kind = servo_kind(act.gaintype, act.biastype, act.gainprm, act.biasprm, act.dyntype)
        if act.trntype != mujoco.mjtTrn.mjTRN_JOINT or kind not in ("position", "velocity"):
            continue
        if joints is not None and act.target not in joints:
            continue
        act.gaintype, act.biastype, act.dyntype = _GAIN_FIXED, _BIAS_NONE, _DYN_NONE
        act.gainprm = [1.0] + [0.0] * (len(act.gainprm) - 1)
        act.biasprm = [0.0] * len(act.biasprm)
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        changed.append(act.name or f"actuator{len(changed)}")
    return changed


def _ancestors(m: mujoco.MjModel, b: int) -> list[int]:
    """Body b and its ancestors up to the world, nearest first."""
    out = [b]
    while b > 0:
        b = int(m.body_parentid[b])
        out.append(b)
    return out


def _body_joints(m: mujoco.MjModel, b: int) -> list[int]:
    return list(range(int(m.body_jntadr[b]), int(m.body_jntadr[b]) + int(m.body_jntnum[b])))


def coupled_joints(m: mujoco.MjModel) -> dict[int, str]:
    """Joint id -> why its motion is tied to another joint's: an equality constraint between
    two joints, a fixed tendon over several joints, or a closed loop (a connect or weld
    constraint: the joints between the two bodies and their common ancestor)."""
    out: dict[int, str] = {}
    for e in range(m.neq):
        if not m.eq_active0[e]:
            continue
        kind, o1, o2 = int(m.eq_type[e]), int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
        ename = mujoco.mj_id2name(m, _OBJ.mjOBJ_EQUALITY, e)
        label = f"equality constraint '{ename}'" if ename else "an equality constraint"
        if kind == mujoco.mjtEq.mjEQ_JOINT and o2 >= 0:
            out.setdefault(o1, f"coupled to '{joint_name(m, o2)}' by {label}")
            out.setdefault(o2, f"coupled to '{joint_name(m, o1)}' by {label}")
        elif kind in (mujoco.mjtEq.mjEQ_CONNECT, mujoco.mjtEq.mjEQ_WELD):
            if int(m.eq_objtype[e]) == _OBJ.mjOBJ_SITE:
                o1, o2 = int(m.site_bodyid[o1]), int(m.site_bodyid[max(o2, 0)])
            a1, a2 = _ancestors(m, o1), _ancestors(m, max(o2, 0))
            common = next(b for b in a1 if b in a2)
            for chain in (a1, a2):
                for b in chain[: chain.index(common)]:
                    for j in _body_joints(m, b):
                        out.setdefault(j, f"in a closed loop ({label})")
    for t in range(m.ntendon):
        adr, num = int(m.tendon_adr[t]), int(m.tendon_num[t])
        joints = [
            int(m.wrap_objid[adr + i])
            for i in range(num)
            if m.wrap_type[adr + i] == mujoco.mjtWrap.mjWRAP_JOINT
        ]
        if len(joints) < 2:
            continue
        tname = _name(m, _OBJ.mjOBJ_TENDON, t, "tendon")
        for j in joints:
            others = ", ".join(f"'{joint_name(m, k)}'" for k in joints if k != j)
            out.setdefault(j, f"coupled to {others} by tendon '{tname}'")
    return out


def _matches(pattern: str, name: str) -> bool:
    """A joint name, a shell-style glob (``joint[1-7]``, ``*finger*``) or ``re:REGEX``."""
    if pattern.startswith("re:"):
        return re.fullmatch(pattern[3:], name) is not None
    return name == pattern or fnmatch.fnmatchcase(name, pattern)


def choose_joints(
    m: mujoco.MjModel, patterns=(), servos: bool = False, where: str = "plant.joints"
) -> tuple[list[int], dict[int, str]]:
    """The joints to control, in MJCF order, and why each other joint is left out.

    A joint can be controlled when it is a hinge or a slide with one joint actuator that is a
    motor (or, with ``servos``, a position or velocity servo that ``to_torque`` will turn into
    one). By default every such joint is, but for the coupled ones; ``patterns`` (names,
    globs, ``re:`` regexes) choose instead, coupled joints included.
    """
    acts: dict[int, list[int]] = {}
    for a in range(m.nu):
        if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT:
            acts.setdefault(int(m.actuator_trnid[a, 0]), []).append(a)
    drivable = {"motor", "position", "velocity"} if servos else {"motor"}
    why: dict[int, str] = {}
    for j in range(m.njnt):
        kinds = [actuator_kind(m, a) for a in acts.get(j, [])]
        if _JOINT_KIND[int(m.jnt_type[j])] not in ("hinge", "slide"):
            why[j] = f"a {_JOINT_KIND[int(m.jnt_type[j])]} joint"
        elif not kinds:
            why[j] = "no actuator"
        elif not set(kinds) & drivable:
            why[j] = (
                'driven by a servo (plant.actuation = "torque" makes it a motor)'
                if set(kinds) & {"position", "velocity"}
                else "its actuator is no motor"
            )
    coupled = coupled_joints(m)
    names = [joint_name(m, j) for j in range(m.njnt)]
    if not patterns:
        chosen = [j for j in range(m.njnt) if j not in why and j not in coupled]
        for j, reason in coupled.items():  # the coupling says more than a missing actuator
            why[j] = reason + (f"; {why[j]}" if j in why else "")
        return chosen, why
    for j in why:
        if j in coupled:
            why[j] = f"{coupled[j]}; {why[j]}"
    chosen_set: set[int] = set()
    for i, pattern in enumerate(patterns):
        try:
            hits = [j for j, name in enumerate(names) if _matches(pattern, name)]
        except re.error as exc:
            raise ScenarioError(
                f"{where}[{i}]: bad regular expression {pattern!r}: {exc}"
            ) from None
        if not hits:
            raise ScenarioError(
                f"{where}[{i}]: {pattern!r} matches no joint (joints: {', '.join(names)})"
            )
        for j in hits:
            if j in why:
                raise ScenarioError(
                    f"{where}[{i}]: joint '{names[j]}' cannot be controlled: {why[j]}"
                )
        chosen_set.update(hits)
    why = {j: "not in plant.joints" for j in range(m.njnt) if j not in chosen_set}
    return sorted(chosen_set), why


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
    passive_actuators: tuple[str, ...]  # left to the physics at passive_ctrl
    simple: bool  # qpos = qvel = ctrl = the controlled joints, gear 1 (the C kernel's case)
    passive_actuator_ids: tuple[int, ...] = ()
    passive_ctrl: tuple[float, ...] = ()  # the home keyframe's ctrl, else 0
    left_out: tuple[tuple[str, str], ...] = ()  # (joint, why it is not controlled)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)


def layout(m: mujoco.MjModel, where: str = "plant.model", joints=()) -> ArmLayout:
    """The arm a compiled model is, by the conventions above; bad models get one line.
    ``joints``: the scenario's ``plant.joints`` (empty: the default choice)."""
    for j in range(m.njnt):
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            body = body_name(m, int(m.jnt_bodyid[j]))
            raise ScenarioError(
                f"{where}: joint '{joint_name(m, j)}' of body '{body}' is a free joint (a "
                "floating base); the testbed drives fixed-base arms"
            )
    motors: dict[int, int] = {}
    for a in range(m.nu):
        name = _name(m, _OBJ.mjOBJ_ACTUATOR, a, "actuator")
        if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT or actuator_kind(m, a) != "motor":
            continue
        j = int(m.actuator_trnid[a, 0])
        jkind = _JOINT_KIND[int(m.jnt_type[j])]
        if jkind not in ("hinge", "slide"):
            raise ScenarioError(
                f"{where}: actuator '{name}' drives {jkind} joint "
                f"'{joint_name(m, j)}'; motors must drive hinge or slide "
                "joints"
            )
        if j in motors:
            raise ScenarioError(
                f"{where}: joint '{joint_name(m, j)}' has two motors "
                f"('{_name(m, _OBJ.mjOBJ_ACTUATOR, motors[j], 'actuator')}' and '{name}'); "
                "one per joint"
            )
        if m.actuator_gear[a, 0] == 0:
            raise ScenarioError(f"{where}: actuator '{name}' has gear 0")
        motors[j] = a
    chosen, why = choose_joints(m, tuple(joints), servos=False)
    if not chosen:
        raise ScenarioError(f"{where}: no controllable joint remains ({_refusal(m, why)})")
    acts = [motors[j] for j in chosen]
    gear = [float(m.actuator_gear[a, 0]) for a in acts]
    limits = [_limit(m, a, j) for a, j in zip(acts, chosen, strict=True)]
    passive_ids = [a for a in range(m.nu) if a not in acts]
    ctrl = passive_ctrl(m)
    qadr = [int(m.jnt_qposadr[j]) for j in chosen]
    dadr = [int(m.jnt_dofadr[j]) for j in chosen]
    n = len(chosen)
    simple = (
        m.nq == m.nv == m.nu == n
        and qadr == list(range(n))
        and dadr == list(range(n))
        and acts == list(range(n))
        and all(g == 1.0 for g in gear)
    )
    return ArmLayout(
        joint_names=tuple(joint_name(m, j) for j in chosen),
        joint_kinds=tuple(_JOINT_KIND[int(m.jnt_type[j])] for j in chosen),
        qpos_adr=tuple(qadr),
        dof_adr=tuple(dadr),
        actuators=tuple(acts),
        gear=tuple(gear),
        model_limit=tuple(limits),
        passive_joints=tuple(joint_name(m, j) for j in range(m.njnt) if j not in chosen),
        passive_actuators=tuple(_name(m, _OBJ.mjOBJ_ACTUATOR, a, "actuator") for a in passive_ids),
        simple=simple,
        passive_actuator_ids=tuple(passive_ids),
        passive_ctrl=tuple(ctrl[a] for a in passive_ids),
        left_out=tuple((joint_name(m, j), why[j]) for j in range(m.njnt) if j not in chosen),
    )


def _refusal(m: mujoco.MjModel, why: dict[int, str]) -> str:
    """Why nothing can be controlled: each joint's reason and each non-joint actuator."""
    parts = [f"joint '{joint_name(m, j)}': {reason}" for j, reason in sorted(why.items())]
    for a in range(m.nu):
        what = _TRN_WHAT.get(int(m.actuator_trntype[a]))
        if what:
            parts.append(
                f"actuator '{_name(m, _OBJ.mjOBJ_ACTUATOR, a, 'actuator')}' acts on {what}"
            )
    servos = any(actuator_kind(m, a) in ("position", "velocity") for a in range(m.nu))
    hint = '; set plant.actuation = "torque"' if servos else ""
    return "; ".join(parts or ["no joint"]) + hint


def passive_ctrl(m: mujoco.MjModel) -> list[float]:
    """The ctrl every actuator holds when no controller drives it: the ``home`` keyframe's,
    else 0."""
    key = mujoco.mj_name2id(m, _OBJ.mjOBJ_KEY, "home")
    if key >= 0 and m.nu:
        return [float(x) for x in m.key_ctrl[key]]
    return [0.0] * m.nu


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
    key = mujoco.mj_name2id(m, _OBJ.mjOBJ_KEY, "home")
    if key >= 0:
        return [float(x) for x in m.key_qpos[key]], "keyframe 'home'"
    return [float(x) for x in m.qpos0], "qpos0"


def joint_ranges(m: mujoco.MjModel, lay: ArmLayout) -> list[tuple[float, float] | None]:
    """Each controlled joint's range, None where it is not limited."""
    out = []
    for name in lay.joint_names:
        j = mujoco.mj_name2id(m, _OBJ.mjOBJ_JOINT, name)
        out.append(tuple(float(x) for x in m.jnt_range[j]) if m.jnt_limited[j] else None)
    return out
