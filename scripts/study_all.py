"""The published studies of docs/study_arms.md: ``ioc-mujoco study`` on every arm, a rerun of the
seven-joint arm's compared byte for byte, and the summary table of all of them.

    python scripts/study_all.py [--out studies_out] [--budget small] [--menagerie DIR]
                                [--arms NAME ...] [--summary-only]

DIR is a folder of runnable Menagerie copies, made by
``python ../shared/menagerie/prepare.py DIR`` from a Menagerie checkout (the repository does not
copy those files). Each study goes to OUT/<arm>; one that is already complete is not run again
(``--resume`` goes on with an interrupted one). Runs are niced: they share the machine.
"""

from __future__ import annotations

import argparse
import filecmp
import math
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ARMS = {  # label -> --model
    "seven_joint_arm": "seven_joint_arm",
    "two_link_planar": "two_link_planar",
    "vertical": str(ROOT / "tests/data/arms/vertical.xml"),
    "servo": str(ROOT / "tests/data/arms/servo.xml"),
    "included": str(ROOT / "tests/data/arms/included.xml"),
    "reacher_gear": str(ROOT / "tests/data/arms/reacher_gear.xml"),
}
MENAGERIE = {
    "panda_nohand": "franka_emika_panda/panda_nohand.xml",
    "ur5e": "universal_robots_ur5e/ur5e.xml",
    "iiwa14": "kuka_iiwa_14/iiwa14.xml",
}
SAME = ("report.md", "results.csv")


def study(model: str, out: Path, budget: str) -> None:
    if (out / "report.md").exists():
        print(f"{out}: done already", file=sys.stderr)
        return
    cmd = ["nice", "ioc-mujoco", "study", "--model", model, "--budget", budget, "--out", str(out)]
    if (out / "journal.log").exists():
        cmd.append("--resume")
    print(" ".join(cmd), file=sys.stderr)
    subprocess.run(cmd, check=True)


def summary(out: Path, labels: list[str]) -> str:
    """Per arm and controller: the nominal case and the median over the test set (mrad)."""
    sys.path.insert(0, str(ROOT / "src"))
    from ioc_mujoco.tools.study import read_rows, table

    lines = ["| arm | controller | nominal case | median over the test set | diverged cases |",
             "|---|---|---|---|---|"]  # fmt: skip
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
    ap.add_argument("--out", default="studies_out")
    ap.add_argument("--budget", default="small")
    ap.add_argument("--menagerie", help="folder of prepared Menagerie copies (prepare.py)")
    ap.add_argument("--arms", nargs="+", help="only these labels")
    ap.add_argument("--summary-only", action="store_true")
    args = ap.parse_args()
    out = Path(args.out)
    arms = dict(ARMS)
    if args.menagerie:
        arms.update({k: str(Path(args.menagerie) / v) for k, v in MENAGERIE.items()})
    labels = args.arms or list(arms)
    if not args.summary_only:
        for label in labels:
            study(arms[label], out / label, args.budget)
        if "seven_joint_arm" in labels:  # the same seed must give the same files
            study(arms["seven_joint_arm"], out / "seven_joint_arm-rerun", args.budget)
            for name in SAME:
                same = filecmp.cmp(out / "seven_joint_arm" / name,
                                   out / "seven_joint_arm-rerun" / name, shallow=False)  # fmt: skip
                print(f"seven_joint_arm rerun: {name} {'identical' if same else 'DIFFERS'}")
    print(summary(out, labels))
    return 0


if __name__ == "__main__":
    sys.exit(main())
