"""The paper's figures from a log: Fig. 1 (tracking, per joint) and Fig. 2 (torques)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..logs import outdir

COLUMNS = 4  # joints side by side; more wrap onto further rows
FORMATS = ("png", "pdf", "svg", "svgz", "eps", "ps", "jpg", "jpeg", "tif", "tiff", "webp")


def check_format(out: Path) -> str:
    """The figure format that ``out``'s suffix names; UserError for one matplotlib does not
    write (a log's .mcap, say)."""
    from ..errors import UserError

    fmt = Path(out).suffix.lstrip(".").lower()
    if fmt not in FORMATS:
        raise UserError(
            f"{out}: not a figure's name (its suffix must be one of "
            f"{', '.join('.' + f for f in FORMATS)})"
        )
    return fmt


def plot_log(log, out: Path) -> Path:
    """Fig. 1 (q_ref, q and the neural state x̂1 per joint) over Fig. 2 (u per joint), as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a, t, names = log.arrays, log.t, log.joint_names
    n = len(names)
    cols = min(n, COLUMNS)  # a long chain wraps: Fig. 1 over Fig. 2 for each row of joints
    rows = -(-n // cols)
    fig, grid = plt.subplots(
        2 * rows, cols, figsize=(5.5 * cols, 6.5 * rows), sharex=True, squeeze=False
    )
    for ax in grid.ravel():  # the cells past the last joint stay empty
        ax.set_visible(False)
    for i, name in enumerate(names):
        r, c = divmod(i, cols)
        top, bottom = grid[2 * r, c], grid[2 * r + 1, c]
        top.set_visible(True)
        bottom.set_visible(True)
        ax = top
        ax.plot(t, a["q_ref"][:, i], color="0.55", lw=2.2, label="reference")
        ax.plot(t, a["q"][:, i], color="tab:blue", lw=1.0, label="plant q")
        ax.plot(t, a["xhat"][:, i, 0], color="tab:orange", lw=0.8, ls="--", label="neural x̂1")
        ax.set_title(f"Fig. 1 — {name}")
        ax.set_ylabel("position (rad)")
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
        ax = bottom
        u = a["u"][:, i]
        ax.plot(t[~np.isnan(u)], u[~np.isnan(u)], color="tab:green", lw=0.8)
        ax.set_title(f"Fig. 2 — u{i + 1} ({name})")
        ax.set_ylabel("torque (N m)")
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
    title = f"{log.scenario.get('name', '?')} — {log.path.name}"
    if log.recovered:  # "truncated" or "damaged", as the warning says
        title += f" (recovered: {(log.problem or 'truncated').split(':')[0]} log)"
    fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    fmt = check_format(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:  # under its temporary name until whole, as every file the package writes
        fig.savefig(outdir.partial(out), dpi=110, format=fmt)
    except OSError as exc:
        outdir.partial(out).unlink(missing_ok=True)
        raise outdir.LogWriteError(f"cannot write {out}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
    return outdir.commit(out)
