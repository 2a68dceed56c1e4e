"""The recording's default blueprint: the 3D arm, the paper's figures as time series, and the
3D view's eye."""

from __future__ import annotations

import mujoco
import rerun.blueprint as rrb


def _series(name: str, origin: str, start: float | None = None) -> rrb.TimeSeriesView:
    """A time series that shows the whole run (from ``start`` s on: the steady state), not a
    window that follows the cursor."""
    first = rrb.TimeRangeBoundary.infinite()
    if start is not None:
        first = rrb.TimeRangeBoundary.absolute(seconds=start)
    span = rrb.TimeRange(start=first, end=rrb.TimeRangeBoundary.infinite())
    return rrb.TimeSeriesView(name=name, origin=origin, axis_x=rrb.TimeAxis(view_range=span))


def view_of(model: mujoco.MjModel | None) -> tuple[list[float], list[float]]:
    """Where the 3D view's eye stands and where it looks, from MuJoCo's extent and centre of
    the model: from above and in front for an arm in the horizontal plane (every hinge about
    z; for the planar arm this is the view the default blueprint was tuned with), from the
    front and a little above for any other."""
    if model is None:
        return [0.0, -0.65, 0.91], [0.0, 0.0, 0.0]
    hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
    axes = [model.jnt_axis[j] for j in range(model.njnt) if int(model.jnt_type[j]) == hinge]
    planar = bool(axes) and all(abs(abs(float(a[2])) - 1.0) < 1e-9 for a in axes)
    r, c = float(model.stat.extent), [float(x) for x in model.stat.center]
    if planar:
        return [c[0], c[1] - 1.11 * r, c[2] + 1.56 * r], c
    return [c[0] + 0.9 * r, c[1] - 1.3 * r, c[2] + 0.6 * r], c


def blueprint(
    joint_names: tuple[str, ...],
    signals: bool = False,
    eye=((0.0, -0.65, 0.91), (0.0, 0.0, 0.0)),
    neural: bool = True,
    steady: float | None = None,
) -> rrb.Blueprint:
    """3D arm and torques on the left, Fig. 1 per joint in the middle, the controller's own
    signals on the right: the neural identifier's and Theorem 1's where it ran (``neural``),
    a user's controller's signals. The identifier's and the cost's panels open from ``steady``
    seconds on (the evaluation window's start), so that the start's spikes, orders of
    magnitude above the steady state, do not set their scale; zooming out shows the start."""
    eye = rrb.EyeControls3D(position=list(eye[0]), look_target=list(eye[1]), eye_up=[0, 0, 1])
    title = "q_ref, q, neural x̂ (Fig. 1)" if neural else "q_ref, q"
    right = []
    if neural:
        right = [
            rrb.Tabs(
                _series("identification error", "/identifier/error", steady),
                _series("weights", "/identifier/weights", steady),
                *([_series("controller signals", "/controller/signals")] if signals else []),
            ),
            _series("V (control Lyapunov function)", "/controller/V", steady),
            _series("l(x): (10) holds where ≥ 0", "/controller/l", steady),
        ]
    elif signals:
        right = [_series("controller signals", "/controller/signals")]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(name="arm (ghost: reference)", origin="/arm", eye_controls=eye),
                _series("torque u (Fig. 2)", "/torque"),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                *[_series(f"{j}: {title}", f"/tracking/{j}") for j in joint_names],
                _series("tracking error q - q_ref (rad)", "/tracking_error"),
            ),
            *([rrb.Vertical(*right)] if right else []),
            column_shares=[2, 2, 1.5] if right else [2, 2],
        ),
        rrb.TimePanel(timeline="sim_time", state="collapsed"),
        collapse_panels=True,
    )
