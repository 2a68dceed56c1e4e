"""The stability condition of DOMAIN.md for the inverse optimal law with a fast EKF.

With the EKF tracking fast, the identifier's velocity neuron follows the plant, and the closed
loop of joint i is stable only where x_i = w'2_i^2 * Pbar22_i < 2 (Pbar = K'PK). ``diagnose``
reports x_i per joint; the sweep's confusion table measures how well it predicts divergence.
"""

from __future__ import annotations

import numpy as np

from .inverse_optimal import pbar
from .scenario import Scenario

BOUND = 2.0


def diagnose(s: Scenario) -> list[dict]:
    """Per joint: x = w'2^2 Pbar22, the bound, and whether it holds (None: not applicable)."""
    out = []
    for i, (P, K, wf) in enumerate(
        zip(s.control.P, s.control.K, s.identifier.w_fixed, strict=True)
    ):
        b22 = float(pbar(np.array(P), np.array(K))[1, 1])
        x = wf[1] ** 2 * b22
        applies = s.control.kind == "inverse_optimal"
        out.append({"joint": i, "x": x, "bound": BOUND, "holds": (x < BOUND) if applies else None})
    return out


def predicted_stable(s: Scenario) -> bool | None:
    verdicts = [d["holds"] for d in diagnose(s)]
    return None if any(v is None for v in verdicts) else all(verdicts)


def format_diagnosis(s: Scenario, joint_names: tuple[str, ...] | None = None) -> str:
    names = joint_names or tuple(f"joint{i + 1}" for i in range(s.n_joints))
    lines = [f"scenario {s.name}: condition w'2^2 * Pbar22 < {BOUND:g} per joint (fast EKF)"]
    for d, name in zip(diagnose(s), names, strict=True):
        verdict = {True: "holds", False: "VIOLATED: expect divergence", None: "n/a"}[d["holds"]]
        lines.append(f"  {name}: x = {d['x']:.4g}  {verdict}")
    if s.control.kind != "inverse_optimal":
        lines.append(f"  (controller {s.control.kind}: the condition is about the inverse "
                     "optimal law)")  # fmt: skip
    return "\n".join(lines)
