"""The published studies of docs/results/study_arms.md: ``ioc-mujoco study`` on every arm, a
rerun of the seven-joint arm's compared byte for byte, and the summary table of all of them.

    python scripts/study_all.py [--menagerie DIR] [--arms LABEL ...] [--summary-only]

DIR is a folder of runnable Menagerie copies, made by
``python ../shared/menagerie/prepare.py DIR`` from a Menagerie checkout (the repository does not
copy those files). Each study goes to studies_out/<label>; one that is complete is not run
again, an interrupted one goes on (``--resume``). Runs are niced: they share the machine.
"""

from __future__ import annotations

import argparse
import filecmp
import math
import shlex
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# label -> the command, run from the repository's root (docs/results/study_arms.md quotes them);
# MENAGERIE stands for --menagerie DIR
COMMANDS = {
    "seven_joint_arm": "ioc-mujoco study --model seven_joint_arm --budget small --out studies_out/seven_joint_arm",  # noqa: E501
    "seven_joint_arm-rerun": "ioc-mujoco study --model seven_joint_arm --budget small --out studies_out/seven_joint_arm-rerun",  # noqa: E501
    "seven_joint_arm-bandwidth": "ioc-mujoco study --model seven_joint_arm --bandwidth 20 --budget small --out studies_out/seven_joint_arm-bandwidth",  # noqa: E501
    "vertical": "ioc-mujoco study --model tests/data/arms/vertical.xml --budget small --out studies_out/vertical",  # noqa: E501
    "two_link_planar": "ioc-mujoco study --model two_link_planar --budget small --out studies_out/two_link_planar",  # noqa: E501
    "servo": "ioc-mujoco study --model tests/data/arms/servo.xml --budget small --out studies_out/servo",  # noqa: E501
    "included": "ioc-mujoco study --model tests/data/arms/included.xml --budget small --out studies_out/included",  # noqa: E501
    "reacher_gear": "ioc-mujoco study --model tests/data/arms/reacher_gear.xml --budget small --out studies_out/reacher_gear",  # noqa: E501
    "panda_nohand": "ioc-mujoco study --model MENAGERIE/franka_emika_panda/panda_nohand.xml --budget small --out studies_out/panda_nohand",  # noqa: E501
    "ur5e": "ioc-mujoco study --model MENAGERIE/universal_robots_ur5e/ur5e.xml --budget small --out studies_out/ur5e",  # noqa: E501
    "iiwa14": "ioc-mujoco study --model MENAGERIE/kuka_iiwa_14/iiwa14.xml --budget small --out studies_out/iiwa14",  # noqa: E501
    # the full budget, three seeds: about 2 hours on 2 cores; its report gives the spread
    "iiwa14-full": "ioc-mujoco study --model MENAGERIE/kuka_iiwa_14/iiwa14.xml --budget full --seeds 3 --out studies_out/iiwa14-full",  # noqa: E501
}
# several seeds' studies: their own report.md gives medians and ranges, not one seed's table
SEVERAL_SEEDS = ("iiwa14-full",)
# the other published figures (docs/results/study_arms.md), printed after the studies
FIGURES = [
    "python experiments/derived_design.py --menagerie MENAGERIE",
    "python experiments/sl_regressor.py",
    "python experiments/sl_regressor.py --model MENAGERIE/franka_emika_panda/panda_nohand.xml",
]
SAME = ("report.md", "results.csv")


def study(label: str, menagerie: str | None) -> Path | None:
    command = COMMANDS[label]
    if "MENAGERIE" in command:
        if not menagerie:
            print(f"{label}: skipped (no --menagerie DIR)", file=sys.stderr)
            return None
        command = command.replace("MENAGERIE", menagerie)
    argv = shlex.split(command)
    out = ROOT / argv[argv.index("--out") + 1]
    if (out / "report.md").exists():
        print(f"{out}: done already", file=sys.stderr)
        return out
    if (out / "journal.log").exists():
        argv.append("--resume")
    print(command, file=sys.stderr)
    subprocess.run(["nice", *argv], check=True, cwd=ROOT)
    return out


def summary(out: Path, labels: list[str]) -> str:
    """Per arm and controller: the nominal case and the median over the test set (mrad)."""
    sys.path.insert(0, str(ROOT / "src"))
    from ioc_mujoco.tools.study import read_rows, table

    lines = [
        "| arm | controller | nominal case | median over the test set | diverged cases |",
        "|---|---|---|---|---|",
    ]
    for label in labels:
        path = out / label / "results.csv"
        if not path.exists():
            continue
        rows = read_rows(path)
        tab = table(rows)
        cases = list(dict.fromkeys(r["case"] for r in rows))
        for ctl in dict.fromkeys(r["controller"] for r in rows):
            vals = [tab[ctl, c] for c in cases]
            med = statistics.median(vals)
            bad = sum(not math.isfinite(v) for v in vals)
            lines.append(f"| {label} | {ctl} | {_fmt(tab[ctl, cases[0]])} | {_fmt(med)} | {bad} |")
    return "\n".join(lines)


def _fmt(v: float) -> str:
    return "D" if not math.isfinite(v) else f"{v:.3g}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--menagerie", help="folder of prepared Menagerie copies (prepare.py)")
    ap.add_argument("--arms", nargs="+", help="only these labels (default: all)")
    ap.add_argument("--summary-only", action="store_true")
    ap.add_argument("--figures", action="store_true", help="also print the other figures")
    args = ap.parse_args()
    labels = args.arms or list(COMMANDS)
    if not args.summary_only:
        for label in labels:
            study(label, args.menagerie)
    out = ROOT / "studies_out"
    pair = [out / "seven_joint_arm", out / "seven_joint_arm-rerun"]
    if {"seven_joint_arm", "seven_joint_arm-rerun"} <= set(labels):  # same seed, same files
        for name in SAME:
            if not all((p / name).exists() for p in pair):
                print(f"seven_joint_arm rerun: {name} not there to compare (run it first)")
                continue
            same = filecmp.cmp(
                out / "seven_joint_arm" / name, out / "seven_joint_arm-rerun" / name, shallow=False
            )
            print(f"seven_joint_arm rerun: {name} {'identical' if same else 'DIFFERS'}")
    print(summary(out, [x for x in labels if not x.endswith("-rerun") and x not in SEVERAL_SEEDS]))
    if args.figures:
        for command in FIGURES:
            if "MENAGERIE" in command and not args.menagerie:
                command = command.replace(" --menagerie MENAGERIE", "")
                if "MENAGERIE" in command:
                    continue
            command = command.replace("MENAGERIE", args.menagerie or "")
            print(f"$ {command}", flush=True)
            subprocess.run(["nice", *shlex.split(command)], check=True, cwd=ROOT)
    return 0


if __name__ == "__main__":
    sys.exit(main())
