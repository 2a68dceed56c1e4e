"""The MuJoCo plant: an MJCF arm compiled with the scenario's physics options applied."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from xml.etree import ElementTree

import mujoco
import numpy as np

from ..arms.mjcf import choose_joints, home_qpos, joint_name, layout, to_torque
from ..errors import ScenarioError
from ..resources import models_dir, shipped_models
from ..scenario import Scenario

_INTEGRATORS = {
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "RK4": mujoco.mjtIntegrator.mjINT_RK4,
}


def model_file(name: str) -> Path:
    """A shipped model name (``two_link_planar``) or a path to an MJCF file."""
    if name in shipped_models():
        return models_dir() / f"{name}.xml"
    path = Path(name)
    if not path.is_file():
        raise ScenarioError(
            f"plant.model: '{name}' is neither a shipped model "
            f"({', '.join(shipped_models())}) nor an MJCF file"
        )
    return path


def build_spec(scenario: Scenario, perturbed: bool = True) -> tuple[mujoco.MjSpec, list[str]]:
    """The MJCF as an MjSpec with the scenario's timestep, integrator, actuation and torque
    limits set; and one-line notes on what was changed from the file.

    With ``perturbed`` (the plant), the scenario's perturbations are applied too; without it,
    the spec is the nominal model a model-based controller would be given.
    """
    p = scenario.plant
    path = model_file(p.model)
    spec = load_spec(path, "plant.model")
    notes = []
    if abs(spec.option.timestep - p.timestep) > 1e-15:
        notes.append(
            f"{path.name}: timestep {spec.option.timestep:g} s replaced by the "
            f"scenario's {p.timestep:g} s (control period / substeps)"
        )
    spec.option.timestep = p.timestep
    spec.option.integrator = _INTEGRATORS[p.integrator]
    exclude_contacts(spec, p.exclude_contacts)
    if p.actuation == "torque":  # only the servos of the joints to control become motors
        m0 = _compile(spec)
        chosen, _ = choose_joints(m0, p.joints, servos=True)
        changed = to_torque(spec, {joint_name(m0, j) for j in chosen})
        if changed:
            notes.append(
                f"{path.name}: servos {', '.join(changed)} are torque motors "
                "(plant.actuation = torque)"
            )
    lay = layout(_compile(spec), "plant.model", p.joints)
    n = scenario.n_joints
    if lay.n_joints != n:
        raise ScenarioError(
            f"plant.initial_q: has {n} entries but {path.name} has {lay.n_joints} joints driven "
            f"by motors ({', '.join(lay.joint_names)})"
        )
    by_name = {j.name: j for j in spec.joints}
    joints = [by_name[name] for name in lay.joint_names]
    if perturbed:
        _perturb(spec, joints, p, with_payload=p.payload_mass > 0 or bool(scenario.event))
    unlimited = [
        j for j, limit in zip(lay.joint_names, p.torque_limit, strict=True) if math.isinf(limit)
    ]
    if unlimited and perturbed:
        notes.append(
            f"{path.name}: no force limit on {', '.join(unlimited)}: the torque there is unlimited"
        )
    acts = list(spec.actuators)
    for a, gear, limit in zip(lay.actuators, lay.gear, p.torque_limit, strict=True):
        motor = acts[a]
        if math.isinf(limit):
            motor.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        else:  # the scenario's torque limit, as a ctrl range through the gear
            motor.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            motor.ctrlrange = [-limit / abs(gear), limit / abs(gear)]
    return spec, notes


def exclude_contacts(spec: mujoco.MjSpec, pairs) -> None:
    """No contact between each pair of bodies (``plant.exclude_contacts``), as MJCF's
    <contact><exclude> does."""
    bodies = {b.name for b in spec.bodies}
    for i, pair in enumerate(pairs):
        for name in pair:
            if name not in bodies:
                raise ScenarioError(f"plant.exclude_contacts[{i}]: no body {name!r} in the model")
        spec.add_exclude(bodyname1=pair[0], bodyname2=pair[1])


def load_spec(path: Path, where: str) -> mujoco.MjSpec:
    """The MJCF file as an MjSpec; ``where`` names the field or option in the error."""
    try:  # <include>, meshes and textures resolve relative to the file, as MuJoCo does
        return mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # MuJoCo raises ValueError with its own parser message
        raise ScenarioError(f"{where}: cannot parse {path}: {exc}".splitlines()[0]) from None


def _compile(spec: mujoco.MjSpec) -> mujoco.MjModel:
    try:
        return spec.compile()
    except Exception as exc:
        raise ScenarioError(
            f"plant.model: MuJoCo cannot compile it: {exc}".splitlines()[0]
        ) from None


def assets_of(spec: mujoco.MjSpec) -> dict[str, bytes]:
    """The mesh, texture and height-field files a model reads, by the names its XML gives
    them after ``portable_xml``: what a log must carry to be replayed elsewhere."""
    out = {}
    root = Path(spec.modelfiledir)  # the folder of the file it was read from
    for items, folder in (
        (spec.meshes, spec.meshdir),
        (spec.textures, spec.texturedir),
        (spec.hfields, spec.meshdir),
    ):
        for item in items:
            if not item.file:
                continue
            source = Path(item.file)
            if not source.is_absolute():
                source = root / (folder or "") / source
            if source.is_file():
                out[source.name] = source.read_bytes()
    return out


def portable_xml(spec: mujoco.MjSpec) -> str:
    """The spec's XML with every asset file referred to by its bare name (``assets_of``), so
    that the XML and those files, side by side or as a dict of assets, compile anywhere."""
    root = ElementTree.fromstring(spec.to_xml())
    for compiler in root.iter("compiler"):
        for key in ("meshdir", "texturedir", "assetdir"):
            compiler.attrib.pop(key, None)
    for tag in ("mesh", "texture", "hfield", "skin"):
        for element in root.iter(tag):
            if "file" in element.attrib:
                element.set("file", Path(element.get("file")).name)
    return ElementTree.tostring(root, encoding="unicode")


def _perturb(spec: mujoco.MjSpec, joints: list, p, with_payload: bool) -> None:
    """Payload, mass, inertia, damping and Coulomb friction of the "unknown" plant."""
    for joint, scale, friction in zip(joints, p.damping_scale, p.coulomb_friction, strict=True):
        joint.damping = joint.damping * scale
        joint.frictionloss = friction
    bodies = [j.parent for j in joints]  # the link each joint moves, in joint order
    scales = list(zip(bodies, p.mass_scale, p.inertia_scale, strict=True))
    if any(ms != 1.0 or js != 1.0 for _, ms, js in scales):
        # A link's mass may come from its geoms (no <inertial>): the spec then holds 0 kg, so
        # scale what MuJoCo compiles and give it as the link's explicit inertial.
        compiled = _compile(spec)
        spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_AUTO
        for body, ms, js in scales:
            i = body.id
            body.explicitinertial = True
            body.mass = float(compiled.body_mass[i]) * ms
            body.ipos = compiled.body_ipos[i].copy()
            body.iquat = compiled.body_iquat[i].copy()
            body.inertia = compiled.body_inertia[i] * js
            body.fullinertia = np.full(6, np.nan)
    existing = [b for b in spec.bodies if b.name == "payload"]
    if existing:  # a model that carries it already (a run's attached MJCF): set, don't add
        existing[0].mass = p.payload_mass
    elif with_payload:  # also at 0 kg when an event will set its mass
        sites = [site for site in spec.sites if site.name == "tip"]
        host = sites[0].parent if sites else bodies[-1]
        pos = sites[0].pos if sites else [0.0, 0.0, 0.0]
        payload = host.add_body(name="payload", pos=pos)
        payload.mass = p.payload_mass
        payload.ipos = [0.0, 0.0, 0.0]  # its centre of mass is the site itself
        # A point mass. MuJoCo wants a positive inertia for a loaded body; a 0 kg placeholder
        # (an event sets its mass later) has none, so that it changes no number of the run.
        payload.inertia = [1e-9, 1e-9, 1e-9] if p.payload_mass > 0 else [0.0, 0.0, 0.0]
        payload.explicitinertial = True


class MujocoArm:
    """MuJoCo plant; the torque is applied through the motors' ``ctrl`` (torque / gear), held
    for n substeps. Passive joints move under the physics alone; other actuators hold their
    stated ctrl (``ArmLayout.passive_ctrl``)."""

    def __init__(self, scenario: Scenario):
        self.spec, self.notes = build_spec(scenario)
        self.model = _compile(self.spec)
        self.assets = assets_of(self.spec)
        self.xml = portable_xml(self.spec)
        self.data = mujoco.MjData(self.model)
        self.layout = layout(self.model, joints=scenario.plant.joints)
        lay = self.layout
        # Gripper servos, tendon actuators and motors of joints left out hold a stated ctrl
        self._passive_act = list(lay.passive_actuator_ids)
        self._passive_ctrl = list(lay.passive_ctrl)
        self.joint_names = lay.joint_names
        self.torque_limit = tuple(float(x) for x in scenario.plant.torque_limit)
        self.n_substeps = int(round(scenario.control.period / scenario.plant.timestep))
        self._q0 = np.array(scenario.plant.initial_q)
        self._dq0 = np.array(scenario.plant.initial_dq)
        self._home, _ = home_qpos(self.model)
        # Views into MjData stay valid for its lifetime; fetching them once saves time per step.
        self._qpos, self._qvel, self._ctrl = self.data.qpos, self.data.qvel, self.data.ctrl
        self._qadr, self._dadr = list(lay.qpos_adr), list(lay.dof_adr)
        self._act = list(lay.actuators)
        self._inv_gear = np.array([1.0 / g for g in lay.gear])
        self.reset()

    def twin(self) -> MujocoArm:
        """Another arm on the same compiled model, with an MjData of its own (for arms whose
        model no event changes)."""
        other = copy.copy(self)
        other.data = mujoco.MjData(self.model)
        other._qpos, other._qvel, other._ctrl = other.data.qpos, other.data.qvel, other.data.ctrl
        other.reset()
        return other

    def reset(self) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = self._home  # passive joints start where the file puts them
        self.data.qpos[self._qadr] = self._q0
        self.data.qvel[self._dadr] = self._dq0
        self.data.ctrl[self._passive_act] = self._passive_ctrl
        mujoco.mj_forward(self.model, self.data)

    def state(self) -> tuple[list[float], list[float]]:
        if self.layout.simple:
            return self._qpos.tolist(), self._qvel.tolist()
        return self._qpos[self._qadr].tolist(), self._qvel[self._dadr].tolist()

    def external_torque(self, tau: list[float]) -> None:
        """A disturbance torque per joint, held until changed (``qfrc_applied``)."""
        self.data.qfrc_applied[self._dadr] = tau

    def step(self, u: list[float]) -> None:
        if self.layout.simple:
            self._ctrl[:] = u
        else:
            self._ctrl[self._act] = np.asarray(u) * self._inv_gear
        mujoco.mj_step(self.model, self.data, self.n_substeps)

    def apply_event(self, event) -> None:
        """Change the running model (scenario ``[[event]]``): kind payload sets its mass."""
        pid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "payload")
        self.model.body_mass[pid] = event.mass
        # Derived constants (subtree masses, dof weights) follow the new mass; mj_setConst
        # uses its MjData as scratch, so it gets its own rather than the running one.
        mujoco.mj_setConst(self.model, mujoco.MjData(self.model))
