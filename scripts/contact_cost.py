"""What the contact search costs a run without logs, side by side in one process.

    python scripts/contact_cost.py --duration 5 --repeats 3

A run without logs finds its contacts on the loop's thread, between blocks (with logs, on the
writer thread). Per arm this times ``simulate(keep="none")`` as it is and with the contact
search turned off (every block handed on without contacts), alternating, and prints the median
of each and their ratio. The arms: the shipped two-link and seven-joint models (no geom pair
can touch: the search is skipped), two arm files of tests/data/arms, and gen3 and panda from
``../shared/menagerie`` when it is there.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from ioc_mujoco import api
from ioc_mujoco.arms.contacts import ContactPoints
from ioc_mujoco.logs import contacts

ROOT = Path(__file__).resolve().parents[1]


def _arms(tmp: Path) -> dict[str, str]:
    arms = {"two_link_planar (default)": "two_link_planar", "seven_joint_arm": "seven_joint_arm",
            "overlapping_base": str(ROOT / "tests/data/arms/overlapping_base.xml"),
            "tendon_gripper": str(ROOT / "tests/data/arms/tendon_gripper.xml")}  # fmt: skip
    import importlib.util

    spec = importlib.util.spec_from_file_location("table", ROOT / "scripts/menagerie_table.py")
    table = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(table)
    if table.menagerie_dir() is not None:
        prepared = table.prepare(tmp / "menagerie")
        arms.update({"gen3": str(prepared["gen3"]), "panda": str(prepared["panda"])})
    return arms


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    real = contacts.ContactScanner.__call__

    def off(self, block):  # the blocks go on, without contacts
        block.contacts = ContactPoints.empty()

    print("| arm | contacts searched | run with search (s) | without (s) | ratio |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for label, model in _arms(Path(tmp)).items():
            s = api.resolve("default", model=None if model == "two_link_planar" else model,
                            duration=args.duration)  # fmt: skip
            times = {"on": [], "off": []}
            active = None
            for _ in range(args.repeats):
                for mode in ("on", "off"):
                    contacts.ContactScanner.__call__ = real if mode == "on" else off
                    start = time.perf_counter()
                    r = api.simulate(s, keep="none")
                    times[mode].append(time.perf_counter() - start)
            contacts.ContactScanner.__call__ = real
            from ioc_mujoco.arms.contacts import can_collide
            from ioc_mujoco.plants import make_plant

            active = can_collide(make_plant(s).model)
            on, off_ = statistics.median(times["on"]), statistics.median(times["off"])
            assert not r.summary["diverged"]
            print(
                f"| {label} | {'yes' if active else 'no (no pair can touch)'} | {on:.3f} | "
                f"{off_:.3f} | {on / off_:.2f} |"
            )


if __name__ == "__main__":
    main()
