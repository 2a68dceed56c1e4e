"""Poses and geometry of an MJCF arm for drawing, computed on a private MjData.

Sinks never touch the plant's MjData (they are passive); they run ``mj_kinematics`` on their own
copy of the compiled model, so the same code serves a live run and a replay from ``model.xml``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class Capsule:
    """A capsule geom in its body's frame: segment from ``a`` to ``b``, radius ``radius``."""

    body: str
    a: np.ndarray
    b: np.ndarray
    radius: float
    rgba: tuple[float, float, float, float]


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


class ArmKinematics:
    """World poses of an arm's moving bodies (and its ``tip`` site) as functions of q."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self.data = mujoco.MjData(model)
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
        for k in range(count):
            d.qpos[:] = q[k]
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
        world_pos = np.concatenate([np.zeros((count, 1, 3)), pos], axis=1)
        world_quat = np.concatenate([np.tile([1.0, 0, 0, 0], (count, 1, 1)), quat], axis=1)
        names = ["world"] + self.body_names
        pairs, trans, rots = [], [], []
        for i, parent in enumerate(self.parents):
            child = i + 1
            inv = quat_conj(world_quat[:, parent])
            pairs.append((names[parent], names[child]))
            trans.append(quat_rotate(inv, world_pos[:, child] - world_pos[:, parent]))
            rots.append(quat_mul(inv, world_quat[:, child]))
        body = self.tip_body
        inv = quat_conj(world_quat[:, body])
        pairs.append((names[body], "tip"))
        trans.append(quat_rotate(inv, tip - world_pos[:, body]))
        rots.append(np.tile([1.0, 0, 0, 0], (count, 1)))
        return pairs, np.stack(trans, axis=1), np.stack(rots, axis=1)

    def capsules(self) -> list[Capsule]:
        """Every capsule or cylinder geom of the moving bodies, in its body's frame."""
        m = self.model
        out = []
        for g in range(m.ngeom):
            body = int(m.geom_bodyid[g])
            if body == 0 or int(m.geom_type[g]) not in (
                int(mujoco.mjtGeom.mjGEOM_CAPSULE),
                int(mujoco.mjtGeom.mjGEOM_CYLINDER),
            ):
                continue
            radius, half = float(m.geom_size[g, 0]), float(m.geom_size[g, 1])
            axis = quat_rotate(m.geom_quat[g], np.array([0.0, 0.0, half]))
            centre = np.array(m.geom_pos[g])
            out.append(
                Capsule(
                    body=self.body_names[body - 1],
                    a=centre - axis,
                    b=centre + axis,
                    radius=radius,
                    rgba=tuple(float(c) for c in m.geom_rgba[g]),
                )
            )
        return out
