"""The verdict of every shipped scenario beside its 20 s run: the verdict, the RMS error it
predicts and the one measured over [5, 20] s, per joint, as a Markdown table.

    python experiments/verdict_shipped.py
    python experiments/verdict_shipped.py --chain lab

``docs/results/stability.md`` quotes both tables.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import ioc_mujoco
from ioc_mujoco import api
from ioc_mujoco.verdict import verdict

SHIPPED = Path(ioc_mujoco.__file__).parent / "scenarios"


def _mrad(values) -> str:
    return " / ".join(f"{1e3 * v:.3g}" for v in values)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--chain", help="every scenario with this signal chain")
    args = p.parse_args(argv)
    overrides = [f'chain="{args.chain}"'] if args.chain else []
    print("| scenario | verdict | predicted RMS error (mrad) | measured (mrad) |")
    print("|---|---|---|---|")
    for path in sorted(SHIPPED.glob("*.toml")):
        s = api.resolve(path.stem, overrides=overrides)
        v = verdict(s)
        summ = ioc_mujoco.simulate(s, keep="none").summary
        measured = "diverged" if summ["diverged"] else _mrad(summ["rms_error_rad"])
        why = v.reason.split(":")[0] if v.verdict != "stable" else f"radius {v.radius:.6f}"
        if v.verdict == "stable" and v.radius is not None and v.radius >= 1:
            why = f"radius {v.radius:.4f}, sign alternation"
        if not v.covered:
            why = "no diagnosis for the kind"
        pred = _mrad(v.predicted_rms) if v.predicted_rms is not None else "-"
        ratio = ""
        if v.predicted_rms is not None and not summ["diverged"]:
            r = np.array(summ["rms_error_rad"]) / np.array(v.predicted_rms)
            ratio = f" (x{r.min():.2f} to x{r.max():.2f})"
        print(f"| {path.stem} | {v.verdict} ({why}) | {pred} | {measured}{ratio} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
