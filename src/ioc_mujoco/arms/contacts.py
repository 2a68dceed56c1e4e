"""Contacts of an arm's poses by kinematics alone: ``mj_kinematics`` + ``mj_collision`` on a
private MjData, so that neither the plant nor the loop is touched (both engines, live runs and
replays get the same contacts from the same joint positions).

The joints not in ``joint_names`` sit where the plant starts them: the ``home`` keyframe, or
qpos0.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from .mjcf import body_name, home_qpos


@dataclass(frozen=True)
class ContactPoints:
    """The contacts of a series of poses, one row per contact point, in pose order."""

    step: np.ndarray  # (C,) the pose (or control step) each contact belongs to
    geom: np.ndarray  # (C, 2) geom ids, geom[:, 0] < geom[:, 1]
    pos: np.ndarray  # (C, 3) world position of the contact point
    dist: np.ndarray  # (C,) signed distance (< 0: penetration)

    @staticmethod
    def empty() -> ContactPoints:
        return ContactPoints(
            np.zeros(0, np.int64), np.zeros((0, 2), np.int32), np.zeros((0, 3)), np.zeros(0)
        )

    def counts(self, steps: np.ndarray) -> np.ndarray:
        """Contact points at each of ``steps`` (sorted)."""
        lo = np.searchsorted(self.step, steps, side="left")
        hi = np.searchsorted(self.step, steps, side="right")
        return hi - lo


def geom_label(m: mujoco.MjModel, g: int) -> str:
    """A geom's name, or ``body/geomK`` (its K-th geom) for an unnamed one."""
    name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
    if name:
        return name
    b = int(m.geom_bodyid[g])
    return f"{body_name(m, b)}/geom{g - int(m.body_geomadr[b])}"


def can_collide(m: mujoco.MjModel) -> bool:
    """Whether any two geoms of the model may ever touch, by MuJoCo's broad-phase filters
    (contype/conaffinity, one welded body, parent and child, <exclude>), or an explicit
    <pair>. False lets a run skip the contact search altogether."""
    if m.npair:
        return True
    filter_parent = not (m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
    excluded = {int(s) for s in m.exclude_signature}
    weld = m.body_weldid
    weld_parent = weld[m.body_parentid[weld]]
    bodies = m.geom_bodyid
    for g1 in range(m.ngeom):
        for g2 in range(g1 + 1, m.ngeom):
            if not (
                m.geom_contype[g1] & m.geom_conaffinity[g2]
                or m.geom_contype[g2] & m.geom_conaffinity[g1]
            ):
                continue
            b1, b2 = int(bodies[g1]), int(bodies[g2])
            w1, w2 = int(weld[b1]), int(weld[b2])
            if w1 == w2:
                continue
            if filter_parent and w1 and w2 and (w1 == weld_parent[b2] or w2 == weld_parent[b1]):
                continue
            if (min(b1, b2) << 16) + max(b1, b2) in excluded:
                continue
            return True
    return False


class ContactProbe:
    """The contacts MuJoCo finds at given positions of the controlled joints."""

    def __init__(self, model: mujoco.MjModel, joint_names: tuple[str, ...]):
        self.model = model
        self.data = mujoco.MjData(model)
        self.qpos0 = np.array(home_qpos(model)[0])
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in joint_names]
        self.qadr = np.array([model.jnt_qposadr[i] for i in ids], dtype=int)
        self.active = can_collide(model)
        # bodies that a controlled joint moves: the arm (the rest is the world or passive)
        moved = np.zeros(model.nbody, bool)
        for j in ids:
            moved[int(model.jnt_bodyid[j])] = True
        for b in range(1, model.nbody):  # parents come before their children
            moved[b] |= moved[int(model.body_parentid[b])]
        self.moved = moved

    def at(self, q: np.ndarray, steps: np.ndarray | None = None) -> ContactPoints:
        """Contacts at each row of q (S, n); ``steps`` labels the rows (default 0..S-1).
        Rows that are not finite (a diverged state) have none."""
        steps = np.arange(len(q)) if steps is None else np.asarray(steps)
        if not self.active or not len(q):
            return ContactPoints.empty()
        m, d = self.model, self.data
        poses = np.tile(self.qpos0, (len(q), 1))
        poses[:, self.qadr] = q
        ok = np.isfinite(q).all(axis=1)
        rows, counts, geom, pos, dist = [], [], [], [], []
        kinematics, collision = mujoco.mj_kinematics, mujoco.mj_collision
        qpos = d.qpos
        for k in np.flatnonzero(ok).tolist():  # the per-pose work kept to MuJoCo's own calls
            qpos[:] = poses[k]
            kinematics(m, d)
            collision(m, d)
            count = d.ncon
            if count:
                c = d.contact  # ncon long; views into MjData: copied
                rows.append(k)
                counts.append(count)
                geom.append(c.geom.copy())
                pos.append(c.pos.copy())
                dist.append(c.dist.copy())
        if not rows:
            return ContactPoints.empty()
        return ContactPoints(
            np.repeat(steps[rows], counts).astype(np.int64),
            np.sort(np.concatenate(geom), axis=1).astype(np.int32),
            np.concatenate(pos),
            np.concatenate(dist),
        )

    def pairs_at(self, q: np.ndarray) -> set[tuple[int, int]]:
        """The geom pairs in contact at any row of q."""
        return {(int(a), int(b)) for a, b in self.at(q).geom}

    def kind(self, g1: int, g2: int) -> str:
        """'self' (the arm touches itself), 'world' (the arm touches something that does not
        move with it) or 'other' (two parts no controlled joint moves)."""
        b1, b2 = (int(self.model.geom_bodyid[g]) for g in (g1, g2))
        m1, m2 = self.moved[b1], self.moved[b2]
        return "self" if m1 and m2 else "world" if m1 or m2 else "other"

    def describe(self, g1: int, g2: int) -> dict:
        """The names of a pair: geoms and bodies."""
        m = self.model
        return {
            "geoms": [geom_label(m, g1), geom_label(m, g2)],
            "bodies": [body_name(m, int(m.geom_bodyid[g])) for g in (g1, g2)],
            "kind": self.kind(g1, g2),
        }
