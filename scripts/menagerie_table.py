"""The MuJoCo Menagerie arms through ``ioc-mujoco run --model``: errors and contacts per
controller per arm, as Markdown tables.

    python scripts/menagerie_table.py [--duration 10] [--menagerie DIR] [--write FILE]

The tables of docs/results/real_robots.md come from:

    python scripts/menagerie_table.py --duration 10 --write docs/results/real_robots.md

The arms are the runnable copies that ``../shared/menagerie/prepare.py`` writes (prepared
into a temporary folder; Menagerie files are never copied into the repository). Every arm runs
with the neural (inverse_optimal), PD and PID controllers, each scenario derived from the arm
by ``--model`` (and gen3 once more with its overlapping base pair excluded); the tables give
what each run printed and wrote in its summary.json. With
``--write FILE`` the tables replace the text between the ``<!-- menagerie tables -->`` and
``<!-- end menagerie tables -->`` lines of FILE.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
KINDS = ("inverse_optimal", "pd", "pid")
# extra rows: (label, arm, overrides)
EXTRA = [
    (
        "gen3, base/shoulder excluded",
        "gen3",
        ['plant.exclude_contacts=[["base_link", "shoulder_link"]]'],
    )
]
START, END = "<!-- menagerie tables -->", "<!-- end menagerie tables -->"


def menagerie_dir() -> Path | None:
    """``../shared/menagerie`` beside the repository (CI has it), or None."""
    path = (ROOT / ".." / "shared" / "menagerie").resolve()
    return path if (path / "prepare.py").is_file() else None


def prepare(out: Path, source: Path | None = None) -> dict[str, Path]:
    """Write the runnable copies into ``out``; label -> MJCF path, in prepare.py's order."""
    source = source or menagerie_dir()
    if source is None:
        raise SystemExit("menagerie_table: no ../shared/menagerie beside the repository")
    done = subprocess.run(
        [sys.executable, str(source / "prepare.py"), str(out)], capture_output=True, text=True
    )
    if done.returncode != 0:
        raise SystemExit(f"menagerie_table: prepare.py failed: {done.stdout[-500:]}")
    manifest = json.loads((out / "manifest.json").read_text())
    arms = {}
    for line in done.stdout.splitlines():  # "label  robot/file.xml: compiles yes; ..."
        label, _, rest = line.partition(" ")
        if label in manifest["models"]:
            arms[label] = out / rest.strip().split(":")[0]
    return arms


def run(model: Path, kind: str, duration: float, out: Path, overrides=()) -> dict:
    """One ``ioc-mujoco run --model``: its exit code, notes and summary."""
    cmd = [
        sys.executable,
        "-m",
        "ioc_mujoco",
        "run",
        "--model",
        str(model),
        "--duration",
        str(duration),
        "--set",
        f"control.kind={kind}",
        "--out",
        str(out),
        "--no-rrd",
    ]
    for item in overrides:
        cmd += ["--set", item]
    done = subprocess.run(cmd, capture_output=True, text=True)
    summary = out / "summary.json"
    return {
        "code": done.returncode,
        "stderr": done.stderr,
        "summary": json.loads(summary.read_text()) if summary.exists() else None,
    }


def _notes(stderr: str, text: str) -> list[str]:
    return [line.split("note: ", 1)[1] for line in stderr.splitlines() if text in line]


def _arm_row(label: str, res: dict) -> str:
    s = res["summary"]
    shrunk = [
        n.split("reference of ", 1)[1].split(", so that")[0]
        for n in _notes(res["stderr"], "reference of ")
    ]
    start = [f"{c['geoms'][0]} \\| {c['geoms'][1]}" for c in s["contacts"] if c["at_start"]]
    why = s.get("passive_why", {})
    passive = ", ".join(why) or "none"
    acts = ", ".join(f"{a} at {c:g}" for a, c in s.get("passive_ctrl", {}).items()) or "none"
    free = s["torque_unlimited"]
    unlimited = "all" if len(free) == len(s["joint_names"]) else ", ".join(free) or "none"
    return (
        f"| {label} | {len(s['joint_names'])} | {passive} | {acts} | "
        f"{'; '.join(shrunk) or 'none'} | {'; '.join(start) or 'none'} | {unlimited} |"
    )


def _run_row(label: str, kind: str, res: dict) -> str:
    s = res["summary"]
    if s is None:
        return f"| {label} | {kind} | {res['code']} | — | — | — |"
    rms = [x for x in s["rms_error_rad"] if x is not None]
    worst = f"{1e3 * max(rms):.3g}" if rms else "—"
    mean = f"{1e3 * sum(rms) / len(rms):.3g}" if rms else "—"
    steps = s["steps"] + 1
    contacts = (
        "; ".join(
            f"{c['geoms'][0]} \\| {c['geoms'][1]}: {c['steps']} ({100 * c['steps'] / steps:.3g} %)"
            for c in s["contacts"]
        )
        or "none"
    )
    return f"| {label} | {kind} | {res['code']} | {worst} | {mean} | {contacts} |"


def tables(results: dict, duration: float) -> str:
    """Markdown: one table of what was derived per arm, one of each run's outcome."""
    first = {label: runs[KINDS[0]] for label, runs in results.items()}
    out = [
        f"Runs of {duration:g} s; errors are RMS over the evaluation window [5, "
        f"{duration:g}] s (the default scenario's window, clipped to the run).",
        "",
        "| arm | joints driven | joints left to the physics | actuators left (ctrl) | "
        "reference amplitudes shrunk | in contact at the start pose | torque unlimited |",
        "|---|---|---|---|---|---|---|",
    ]
    out += [_arm_row(label, res) for label, res in first.items() if res["summary"]]
    out += [
        "",
        "| arm | controller | exit | RMS error, worst joint (mrad) | mean over joints "
        "(mrad) | contacts (geom pair: steps, % of the steps) |",
        "|---|---|---|---|---|---|",
    ]
    for label, runs in results.items():
        out += [_run_row(label, kind, res) for kind, res in runs.items()]
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--menagerie", type=Path, help="default: ../shared/menagerie")
    parser.add_argument("--write", type=Path, help="replace the tables in this Markdown file")
    args = parser.parse_args(argv)
    results: dict[str, dict[str, dict]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        arms = prepare(Path(tmp) / "arms", args.menagerie)
        cases = [(label, model, []) for label, model in arms.items()]
        cases += [(label, arms[arm], over) for label, arm, over in EXTRA]
        for i, (label, model, over) in enumerate(cases):
            results[label] = {}
            for kind in KINDS:
                res = run(model, kind, args.duration, Path(tmp) / "runs" / f"{i}-{kind}", over)
                results[label][kind] = res
                print(f"{label} {kind}: exit {res['code']}", file=sys.stderr)
    text = tables(results, args.duration)
    if args.write:
        doc = args.write.read_text()
        head, _, rest = doc.partition(START + "\n")
        _, _, tail = rest.partition(END)
        args.write.write_text(head + START + "\n" + text + END + tail)
    print(text)
    return 0 if all(r["code"] == 0 for runs in results.values() for r in runs.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
