"""Contacts as part of a run: found from each block's logged states, counted per geom pair.

``ContactScanner`` is a loop observer placed before the sinks: it runs the kinematics and
MuJoCo's collision detection on a private MjData for every state of a block
(``arms.contacts.ContactProbe``), hands the contact points on as ``block.contacts`` to the MCAP
and Rerun sinks, and folds them into the summary's counts. It reads the rows only, so the
numbers of a run are the same with and without it, in both engines, and the hot loop stays
free of it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..arms.contacts import ContactPoints, ContactProbe


class ContactScanner:
    """Loop observer: ``block.contacts`` for every block, and per-pair step counts."""

    def __init__(self, model, joint_names: tuple[str, ...]):
        self.probe = ContactProbe(model, tuple(joint_names))
        self.n = len(joint_names)
        self._pairs: dict[tuple[int, int], list[int]] = {}  # pair -> [steps, first step]
        self._start: set[tuple[int, int]] = set()  # pairs in contact at step 0
        self._steps = 0  # steps with any contact

    def __call__(self, block) -> None:
        if not self.probe.active:
            block.contacts = ContactPoints.empty()
            return
        cp = self.probe.at(block.rows[:, : self.n], block.steps)
        block.contacts = cp
        if not len(cp.step):
            return
        self._steps += len(np.unique(cp.step))
        keys = np.unique(np.column_stack([cp.step, cp.geom]), axis=0)  # one per step and pair
        pairs, first, counts = np.unique(keys[:, 1:], axis=0, return_index=True, return_counts=True)
        for (g1, g2), at, count in zip(
            pairs.tolist(), first.tolist(), counts.tolist(), strict=True
        ):
            entry = self._pairs.setdefault((g1, g2), [0, int(keys[at, 0])])
            entry[0] += count
            if keys[at, 0] == 0:
                self._start.add((g1, g2))

    def summary(self) -> dict[str, Any]:
        """``contacts``: every geom pair that touched, most steps first, with its bodies, its
        kind (``ContactProbe.kind``), steps in contact, first step and whether it was there
        at the start; ``contact_steps``: steps with any contact."""
        out = []
        for (g1, g2), (steps, first) in self._pairs.items():
            item = self.probe.describe(g1, g2)
            item.update(steps=steps, first_step=first, at_start=(g1, g2) in self._start)
            out.append(item)
        out.sort(key=lambda c: (-c["steps"], c["geoms"]))
        return {"contacts": out, "contact_steps": self._steps}


def contact_note(summary: dict) -> str | None:
    """One line when the controlled arm touched itself or the world, else None."""
    hits = [c for c in summary.get("contacts", ()) if c["kind"] in ("self", "world")]
    if not hits:
        return None
    steps = summary["steps"] + 1
    shown = ", ".join(
        f"{c['bodies'][0]}/{c['bodies'][1]} ({c['geoms'][0]} | {c['geoms'][1]}) "
        f"{100 * c['steps'] / steps:.0f} % of the steps"
        + (", from the start" if c["at_start"] else "")
        for c in hits[:4]
    )
    more = f", and {len(hits) - 4} more pairs" if len(hits) > 4 else ""
    return f"the arm touched itself or the world: {shown}{more} (summary: contacts)"


def decode_contacts(seqs: list, payloads: list) -> ContactPoints:
    """The contact points of /arm/contacts messages (their steps and raw payloads, as the MCAP
    reader gathers them: arrays of fixed-size rows or lists of bytes), in step order."""
    from .schema import message_class

    cls = message_class("Contacts")
    steps, geoms, pos, dist = [], [], [], []
    for seq, part in zip(seqs, payloads, strict=True):
        rows = [bytes(r) for r in part] if isinstance(part, np.ndarray) else part
        for k, data in zip(np.asarray(seq).tolist(), rows, strict=True):
            msg = cls.FromString(data)
            count = len(msg.geom1)
            steps += [k] * count
            geoms += list(zip(msg.geom1, msg.geom2, strict=True))
            pos += list(msg.position)
            dist += list(msg.distance)
    if not steps:
        return ContactPoints.empty()
    order = np.argsort(np.array(steps), kind="stable")
    return ContactPoints(
        np.array(steps, np.int64)[order],
        np.array(geoms, np.int32).reshape(-1, 2)[order],
        np.array(pos).reshape(-1, 3)[order],
        np.array(dist)[order],
    )
