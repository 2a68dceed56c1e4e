"""What the contact search costs a run, per step, timed in one process.

    python experiments/contact_cost.py --duration 5 --repeats 5

Per arm: a run without logs (``simulate(keep="all")``) with the contact search turned off
(every block handed on without contacts), and the search alone (``ContactProbe.at``) over the
same run's states; each the fastest of ``repeats`` (CPU time of this process, so that other
processes on the machine weigh less), in microseconds per step. A run without logs does the
search on the loop's thread, between blocks (with logs, on the writer thread): its cost there is
run + search. The arms: the shipped two-link and seven-joint models (no geom pair can touch: the
search is skipped), two arm files of tests/data/arms, and gen3 and panda from
``../shared/menagerie`` when it is there.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from ioc_mujoco import api
from ioc_mujoco.arms.contacts import ContactPoints, ContactProbe
from ioc_mujoco.logs import contacts
from ioc_mujoco.plants import make_plant
from ioc_mujoco.run.kernel import engine as c_engine

ROOT = Path(__file__).resolve().parents[1]


def _arms(tmp: Path) -> dict[str, str]:
    arms = {
        "two_link_planar (default)": "two_link_planar",
        "seven_joint_arm": "seven_joint_arm",
        "overlapping_base": str(ROOT / "tests/data/arms/overlapping_base.xml"),
        "tendon_gripper": str(ROOT / "tests/data/arms/tendon_gripper.xml"),
    }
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
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    def off(self, block):  # the blocks go on, without contacts
        block.contacts = ContactPoints.empty()

    real = contacts.ContactScanner.__call__
    print(
        "| arm | engine | contacts searched | run (µs/step) | search (µs/step) | "
        "(run + search) / run |"
    )
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for label, model in _arms(Path(tmp)).items():
            s = api.resolve(
                "default",
                model=None if model == "two_link_planar" else model,
                duration=args.duration,
            )
            plant = make_plant(s)
            why = c_engine.why_not([plant], [api.build_controller(s, plant)])
            engine = "c" if why is None else "python"
            contacts.ContactScanner.__call__ = off
            try:
                runs = []
                for _ in range(args.repeats):
                    start = time.process_time()
                    r = api.simulate(s, keep="all")
                    runs.append(time.process_time() - start)
            finally:
                contacts.ContactScanner.__call__ = real
            assert not r.summary["diverged"]
            probe = ContactProbe(plant.model, plant.joint_names)
            searches = []
            for _ in range(args.repeats):
                start = time.process_time()
                probe.at(r.q)
                searches.append(time.process_time() - start)
            steps = len(r.q)
            run_us, search_us = 1e6 * min(runs) / steps, 1e6 * min(searches) / steps
            searched = "yes" if probe.active else "no (no pair can touch)"
            print(
                f"| {label} | {engine} | {searched} | {run_us:.1f} | {search_us:.1f} | "
                f"{(run_us + search_us) / run_us:.2f} |"
            )


if __name__ == "__main__":
    main()
