"""The neural controller's two derived starting designs on every arm, and their ablation.

    python experiments/derived_design.py [--menagerie DIR]

For each arm, ``run --model ARM`` as derived (the searched design: deadbeat eq. 9, w'2 = 2 b,
fast EKF) and with ``--bandwidth 20`` (the bandwidth design: w'2 = b, a correction of 2wT per
period, the base's EKF values): the worst joint's RMS tracking and identification errors over
[5, 20] s, in mrad (D: diverged); then each design's law with the other's identifier (its
EKF's P(0), Q, R, eta and beta): which of the two sets the error. DIR holds prepared Menagerie
copies (``python ../shared/menagerie/prepare.py DIR``) or is a Menagerie checkout
(docs/results/study_arms.md).
"""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

from ioc_mujoco import api
from ioc_mujoco.tools.study import identifier_of

ROOT = Path(__file__).resolve().parents[1]


def _arm_study():
    """scripts/arm_study.py, whose arms these are."""
    spec = importlib.util.spec_from_file_location("arm_study", ROOT / "scripts" / "arm_study.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


ARMS = {label.split(" ")[0]: model for label, model in _arm_study().ARMS.items()}
MENAGERIE = {
    "panda_nohand": "franka_emika_panda/panda_nohand.xml",
    "ur5e": "universal_robots_ur5e/ur5e.xml",
    "iiwa14": "kuka_iiwa_14/iiwa14.xml",
}


def errors(s) -> str:
    summary = api.simulate(s, keep="none").summary
    if summary["diverged"]:
        return "D"
    track = max(summary["rms_error_rad"]) * 1e3
    ident = max(summary["rms_identification_error"]) * 1e3
    return f"{track:.3g} / {ident:.3g}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--menagerie", help="folder of prepared Menagerie copies")
    args = ap.parse_args()
    arms = dict(ARMS)
    if args.menagerie:
        arms.update({k: str(Path(args.menagerie) / v) for k, v in MENAGERIE.items()})
    print(
        "| arm | searched design (default) | bandwidth design (--bandwidth 20) | searched law, "
        "bandwidth identifier | bandwidth law, searched identifier |"
    )
    print("|---|---|---|---|---|")
    for label, model in arms.items():
        searched = api.resolve(model=model)
        banded = api.resolve(model=model, bandwidth=20.0)
        mixed = (
            api.resolve(searched, overrides=identifier_of(banded)),
            api.resolve(banded, overrides=identifier_of(searched)),
        )
        cells = [errors(s) for s in (searched, banded, *mixed)]
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
