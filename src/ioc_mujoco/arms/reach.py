"""References a robot can follow: the derived sines checked along their whole trajectory for
joint ranges and self-collision, by kinematics only (``contacts.ContactProbe``), before a run.

A derived reference is ``q0_i + s(t) a_i sin(w_i t)`` (``s``: the blend from rest), linear in
each amplitude a_i. The trajectory is sampled so that no joint moves more than ``SAMPLE_STEP``
between two checked poses, over the blend and one common period of the sines after it (the
derived frequencies are multiples of 0.1 rad/s: the trajectory repeats every 62.8 s). Where a
pose brings two geoms into contact that were not in contact at the start pose, the amplitude of
one controlled joint between their two bodies shrinks by ``SHRINK``: the joint whose shrinking
frees most of the colliding poses (one joint a round, so that the shrinking is shared among
the joints that cause it); rounds repeat until the trajectory is free (or ``MAX_ROUNDS``).
Contacts present at the start pose are not avoided: they are reported, and
``plant.exclude_contacts`` leaves them out when the user asks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import mujoco
import numpy as np

from ..scenario.reference import blend_from
from .contacts import ContactProbe, geom_label
from .mjcf import ArmLayout, joint_ranges

SAMPLE_STEP = 0.01  # rad (or m): the largest move of a joint between two checked poses
SHRINK = 0.8  # an amplitude's factor per round
MAX_ROUNDS = 40
RANGE_MARGIN = 1e-9


@dataclass
class ReachCheck:
    """What the check found: the amplitudes to use, and one-line notes."""

    amplitudes: list[float]
    start_pairs: list[tuple[str, str]]  # geom pairs already in contact at the start pose
    notes: list[str]
    samples: int  # poses checked per round


def period(omegas, limit: int = 1000) -> float:
    """The common period of sines of these angular frequencies (inf: none found with
    frequencies that are fractions of denominator up to ``limit``)."""
    fracs = [Fraction(float(w)).limit_denominator(limit) for w in omegas if w != 0]
    if not fracs or any(abs(float(f) - w) > 1e-12 for f, w in zip(fracs, omegas, strict=False)):
        return math.inf
    den = math.lcm(*(f.denominator for f in fracs))
    step = math.gcd(*(f.numerator * (den // f.denominator) for f in fracs))
    return 2.0 * math.pi * den / step  # the largest w0 with every w a multiple: 2 pi / w0


def _times(amps, omegas, duration: float, blend: float) -> np.ndarray:
    """Times to check: no joint moves more than SAMPLE_STEP between two, over the blend (its
    quintic's slope peaks at 1.875 / blend) and over one common period of the sines after it
    (the trajectory repeats from there), or the run where it is shorter."""
    end = min(duration, blend + period(omegas))
    speed = max([abs(a) * w for a, w in zip(amps, omegas, strict=True)] + [1e-12])
    parts, start = [], 0.0
    if blend > 0:
        stop = min(blend, end)
        fast = max(
            [abs(a) * (w + 1.875 / blend) for a, w in zip(amps, omegas, strict=True)] + [1e-12]
        )
        parts.append(np.linspace(0.0, stop, int(math.ceil(stop * fast / SAMPLE_STEP)) + 2))
        start = stop
    if end > start:
        count = int(math.ceil((end - start) * speed / SAMPLE_STEP)) + 2
        parts.append(np.linspace(start, end, count)[1 if parts else 0 :])
    return np.concatenate(parts) if parts else np.zeros(1)


def _poses(q0, amps, omegas, t, blend) -> np.ndarray:
    q = np.asarray(q0)[None, :] + np.sin(np.outer(t, omegas)) * np.asarray(amps)[None, :]
    zero = np.zeros_like(q)
    return blend_from(np.asarray(q0), t, blend, q, zero, zero)[0]


def _path_joints(m: mujoco.MjModel, lay: ArmLayout, g1: int, g2: int) -> list[int]:
    """Indices (in the layout) of the controlled joints between the bodies of two geoms."""

    def chain(b):
        out = [b]
        while b > 0:
            b = int(m.body_parentid[b])
            out.append(b)
        return out

    c1, c2 = chain(int(m.geom_bodyid[g1])), chain(int(m.geom_bodyid[g2]))
    between = set(c1) ^ set(c2)
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in lay.joint_names]
    return [i for i, j in enumerate(ids) if int(m.jnt_bodyid[j]) in between]


def check_references(
    m: mujoco.MjModel,
    lay: ArmLayout,
    q0,
    amps,
    omegas,
    duration: float,
    blend: float,
    label: str = "",
) -> ReachCheck:
    """Shrink the amplitudes of derived sine references until their trajectory over
    ``duration`` stays in the joint ranges and brings no two geoms into a new contact."""
    probe = ContactProbe(m, lay.joint_names)
    amps = [float(a) for a in amps]
    first = list(amps)
    q0 = np.asarray(q0, dtype=float)
    start = probe.pairs_at(q0[None, :])
    start_names = [(geom_label(m, a), geom_label(m, b)) for a, b in sorted(start)]
    ranges = joint_ranges(m, lay)
    notes: list[str] = []
    blocked: set[tuple[int, int]] = set()  # pairs no controlled joint can move apart
    t = _times(amps, omegas, duration, blend)

    def colliding(amps, times) -> tuple[np.ndarray, dict]:
        """Which poses collide, and the new pairs with their counts."""
        q = _poses(q0, amps, omegas, times, blend)
        bad = np.zeros(len(times), bool)
        for i, rng in enumerate(ranges):  # a range is one more constraint of the same kind
            if rng is not None:
                bad |= (q[:, i] < rng[0] - RANGE_MARGIN) | (q[:, i] > rng[1] + RANGE_MARGIN)
        cp = probe.at(q)
        pairs: dict[tuple[int, int], int] = {}
        for k, (a, b) in zip(cp.step.tolist(), cp.geom.tolist(), strict=True):
            if (a, b) not in start and (a, b) not in blocked:
                bad[k] = True
                pairs[(a, b)] = pairs.get((a, b), 0) + 1
        return bad, pairs

    rounds = 0
    while rounds < MAX_ROUNDS:
        bad, pairs = colliding(amps, t)
        if not bad.any():
            break
        rounds += 1
        worst = max(pairs, key=pairs.get) if pairs else None
        if worst is not None:
            candidates = [i for i in _path_joints(m, lay, *worst) if amps[i] > 0]
        else:  # a range: the joints outside theirs
            q = _poses(q0, amps, omegas, t[bad], blend)
            candidates = [
                i
                for i, rng in enumerate(ranges)
                if rng is not None and (q[:, i].min() < rng[0] or q[:, i].max() > rng[1])
            ]
        if not candidates:
            if worst is None:  # the start pose itself is out of range: nothing to shrink
                break
            blocked.add(worst)
            continue
        times = t[bad]
        best, best_count = None, None
        for i in candidates:
            trial = list(amps)
            trial[i] *= SHRINK
            count = int(colliding(trial, times)[0].sum())
            if best is None or count < best_count or (count == best_count and amps[i] > amps[best]):
                best, best_count = i, count
        amps[best] *= SHRINK
    bad, pairs = colliding(amps, t)
    for i, (a0, a1) in enumerate(zip(first, amps, strict=True)):
        if a1 != a0:
            notes.append(
                f"{label}reference of {lay.joint_names[i]}: amplitude {a0:.3g} -> "
                f"{a1:.3g}, so that the trajectory stays in the joint ranges and "
                "free of self-collision"
            )
    if bad.any() or blocked:
        left = sorted(set(pairs) | blocked)
        names = ", ".join(f"{geom_label(m, a)} | {geom_label(m, b)}" for a, b in left[:4])
        notes.append(
            f"{label}the references still bring {names} into contact (no controlled "
            "joint between them, or no amplitude left to shrink)"
        )
    if start_names:
        shown = ", ".join(f"{a} | {b}" for a, b in start_names[:4])
        more = f" and {len(start_names) - 4} more" if len(start_names) > 4 else ""
        notes.append(
            f"{label}already in contact at the start pose: {shown}{more} (counted in "
            "the summary; plant.exclude_contacts = [[body, body]] leaves a pair "
            "out)"
        )
    return ReachCheck(amps, start_names, notes, len(t))
