"""Poses and geometry of an MJCF arm for drawing, computed on a private MjData.

Sinks never touch the plant's MjData (they are passive); they run ``mj_kinematics`` on their own
copy of the compiled model, so the same code serves a live run and a replay from ``model.xml``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..arms.mjcf import home_qpos


@dataclass(frozen=True)
class Geom:
    """A geom in its body's frame (``body`` is "world" for the fixed ones).

    kind: capsule, cylinder, box, sphere, ellipsoid or mesh. ``pos`` and ``quat`` (wxyz) place
    it; ``size`` is MuJoCo's geom_size (radius, half-length; or half sizes); a mesh carries its
    vertices and triangles in the geom's frame.
    """

    body: str
    kind: str
    pos: np.ndarray
    quat: np.ndarray
    size: np.ndarray
    rgba: tuple[float, float, float, float]
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None


_KINDS = {
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
    int(mujoco.mjtGeom.mjGEOM_BOX): "box",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid",
    int(mujoco.mjtGeom.mjGEOM_MESH): "mesh",
}


def quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) wxyz quaternions."""
    w1, x1, y1, z1 = np.moveaxis(p, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def quat_conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate (..., 3) vectors by (..., 4) unit wxyz quaternions."""
    zero = np.zeros(v.shape[:-1] + (1,))
    return quat_mul(quat_mul(q, np.concatenate([zero, v], axis=-1)), quat_conj(q))[..., 1:]


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def compiled():
    """The compiled kernel whose ``ioc_poses`` computes many poses per call, or None."""
    from ..run.kernel import load

    return load()


class ArmKinematics:
    """World poses of an arm's moving bodies (and its ``tip`` site) as functions of q.

    q holds the controlled joints (``joint_names``, default: every joint); the other joints
    are drawn where the ``home`` keyframe (or qpos0) puts them.
    """

    def __init__(self, model: mujoco.MjModel, joint_names=None):
        self.model = model
        self.data = mujoco.MjData(model)
        self.qpos0 = np.array(home_qpos(model)[0])
        if joint_names is None:
            self.qadr = None
        else:
            ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in joint_names]
            self.qadr = np.array([model.jnt_qposadr[i] for i in ids], dtype=int)
            if self.qadr.tolist() == list(range(model.nq)):
                self.qadr = None
        self.bodies = list(range(1, model.nbody))
        self.body_names = [
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}" for b in self.bodies
        ]
        self.parents = [int(model.body_parentid[b]) for b in self.bodies]
        tip = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tip")
        self.tip_site = tip if tip >= 0 else None
        self.tip_body = int(model.site_bodyid[tip]) if tip >= 0 else self.bodies[-1]

    def poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For q (S, n): body positions (S, B, 3), wxyz quaternions (S, B, 4), tip (S, 3)."""
        m, d = self.model, self.data
        count = len(q)
        pos = np.empty((count, len(self.bodies), 3))
        quat = np.empty((count, len(self.bodies), 4))
        tip = np.empty((count, 3))
        lib = compiled()
        if lib is not None and count:  # the same loop in C (kernel/kinematics.c): 6x faster
            full = np.tile(self.qpos0, (count, 1))
            if self.qadr is None:
                full[:] = q
            else:
                full[:, self.qadr] = q
            tip_at = (
                d.site_xpos[self.tip_site] if self.tip_site is not None else d.xpos[-1]
            ).ctypes.data
            lib.ioc_poses(
                lib.mj_kinematics_address,
                m._address,
                d._address,
                d.qpos.ctypes.data,
                m.nq,
                full.ctypes.data,
                count,
                d.xpos.ctypes.data,
                d.xquat.ctypes.data,
                m.nbody,
                tip_at,
                pos.ctypes.data,
                quat.ctypes.data,
                tip.ctypes.data,
            )
            return pos, quat, tip
        full = self.qpos0.copy()
        for k in range(count):
            if self.qadr is None:
                d.qpos[:] = q[k]
            else:
                full[self.qadr] = q[k]
                d.qpos[:] = full
            mujoco.mj_kinematics(m, d)
            pos[k] = d.xpos[1:]
            quat[k] = d.xquat[1:]
            tip[k] = d.site_xpos[self.tip_site] if self.tip_site is not None else d.xpos[-1]
        return pos, quat, tip

    def frame_tree(self, q: np.ndarray) -> tuple[list[tuple[str, str]], np.ndarray, np.ndarray]:
        """Parent-relative transforms: [(parent, child)], translations (S, F, 3), wxyz (S, F, 4).

        Frames: ``world``, one per moving body, and ``tip`` (relative to the tip's body).
        """
        pos, quat, tip = self.poses(q)
        count = len(q)
        # every frame at once, the tip as one more child of its body (numpy's elementwise
        # operations give each frame the numbers it would get alone)
        world_pos = np.concatenate([np.zeros((count, 1, 3)), pos, tip[:, None]], axis=1)
        world_quat = np.concatenate([np.tile([1.0, 0, 0, 0], (count, 1, 1)), quat], axis=1)
        names = ["world"] + self.body_names
        parents = [*self.parents, self.tip_body]
        children = list(range(1, len(self.parents) + 1))
        inv = quat_conj(world_quat[:, parents])
        trans = quat_rotate(inv, world_pos[:, [*children, len(names)]] - world_pos[:, parents])
        rots = np.empty((count, len(parents), 4))
        rots[:, :-1] = quat_mul(inv[:, :-1], world_quat[:, children])
        rots[:, -1] = [1.0, 0, 0, 0]  # the tip site is drawn in its body's orientation
        pairs = [(names[p], names[c]) for p, c in zip(self.parents, children, strict=True)]
        return [*pairs, (names[self.tip_body], "tip")], trans, rots

    def geoms(self) -> list[Geom]:
        """Every drawable geom (planes, height fields and the like aside), in its body's frame.

        Geoms of group 3 and above are MuJoCo's convention for collision-only copies and are
        left out, as MuJoCo's own viewer hides them by default.
        """
        m = self.model
        out = []
        for g in range(m.ngeom):
            kind = _KINDS.get(int(m.geom_type[g]))
            if kind is None or m.geom_group[g] >= 3 or m.geom_rgba[g, 3] == 0:
                continue
            body = int(m.geom_bodyid[g])
            verts = faces = None
            if kind == "mesh":
                mesh = int(m.geom_dataid[g])
                v0, nv = int(m.mesh_vertadr[mesh]), int(m.mesh_vertnum[mesh])
                f0, nf = int(m.mesh_faceadr[mesh]), int(m.mesh_facenum[mesh])
                verts = np.array(m.mesh_vert[v0 : v0 + nv])
                faces = np.array(m.mesh_face[f0 : f0 + nf])
            out.append(
                Geom(
                    body="world" if body == 0 else self.body_names[body - 1],
                    kind=kind,
                    pos=np.array(m.geom_pos[g]),
                    quat=np.array(m.geom_quat[g]),
                    size=np.array(m.geom_size[g]),
                    rgba=tuple(float(c) for c in m.geom_rgba[g]),
                    vertices=verts,
                    faces=faces,
                )
            )
        return out
