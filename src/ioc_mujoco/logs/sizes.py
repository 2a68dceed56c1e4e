"""Log sizes known before a run: a model of bytes per step, fitted on measured files.

Measured on 20 s and 40 s runs of the two- and three-joint arms (docs/logs.md): the MCAP
log costs 289 + 96 n bytes per step, the full-rate .rrd 149 + 111 n; decimated, a kept MCAP
step costs about a quarter more (its /tf is no longer shared); an .rrd envelope bucket costs
about 192 + 240 n bytes (26 n values and a row of time stamps per entity) and a 3D pose sample
120 n (the arm and its ghost). The estimates are within about 30 %; the 1 h recording measured
48.7 MB against 49.7 estimated.
"""

from __future__ import annotations

import shutil
from pathlib import Path

MCAP_FIXED, RRD_FIXED = 80e3, 160e3


def estimate(
    steps: int, n: int, mcap_every: int | None, rrd_every: int | None, pose_every: int = 10
) -> dict[str, float]:
    """Approximate bytes of run.mcap and run.rrd (None: that file is not written)."""
    out = {"mcap": 0.0, "rrd": 0.0}
    if mcap_every is not None:
        per = (289 + 96 * n) * (1.25 if mcap_every > 1 else 1.0)
        out["mcap"] = MCAP_FIXED + steps / mcap_every * per
    if rrd_every is not None:
        if rrd_every == 1:
            out["rrd"] = RRD_FIXED + steps * (149 + 111 * n)
        else:
            out["rrd"] = (
                RRD_FIXED + steps / rrd_every * (192 + 240 * n) + steps / pose_every * 120 * n
            )
    return out


def free_bytes(folder: Path) -> int:
    """Free space where ``folder`` is or would be created."""
    probe = Path(folder).absolute()
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    return shutil.disk_usage(probe).free
