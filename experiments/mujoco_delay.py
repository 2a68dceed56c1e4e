"""Whether MuJoCo's actuator delay is an exact shift of the command, per integrator.

    python experiments/mujoco_delay.py

A two-link arm with two motors is driven by random torques held over each control period
(1 ms, 1, 2 or 5 physics substeps), once with ``delay = d`` periods on both motors
(``nsample`` large enough) and once without, fed the same torques d periods late. The torques
are zero for the first 20 periods, so that the history's start plays no part. Printed per
integrator, substeps and d: whether qpos and qvel stay equal bit for bit over 300 periods, and
else the first period at which they differ and by how much (qvel, rad/s). The engine's own
command delay (``chain.command_delay``, run/chain.py) is an exact shift under every integrator
(tests/test_chain.py).
"""

from __future__ import annotations

import mujoco
import numpy as np

ARM = """<mujoco><option timestep="{h}" integrator="{integrator}"/><worldbody><body>
<joint name="j" type="hinge" axis="0 0 1" damping="0.1"/>
<geom type="capsule" size=".02" fromto="0 0 0 .3 0 0" mass="1"/>
<body pos=".3 0 0"><joint name="k" type="hinge" axis="0 0 1"/>
<geom type="capsule" size=".02" fromto="0 0 0 .2 0 0" mass=".5"/></body></body></worldbody>
<actuator><motor joint="j" {extra}/><motor joint="k" {extra}/></actuator></mujoco>"""
PERIOD = 1e-3


WARM = 20  # periods of zero torque first


def first_difference(integrator: str, substeps: int, d: int, periods: int = 300):
    """(the first period at which the delayed model leaves the shifted one, the largest qvel
    difference there), or None."""
    h = PERIOD / substeps

    def model(delay: bool) -> mujoco.MjModel:
        extra = f'delay="{d * PERIOD}" nsample="{d * substeps + 2}"' if delay else ""
        return mujoco.MjModel.from_xml_string(ARM.format(h=h, integrator=integrator, extra=extra))

    u = np.random.default_rng(0).standard_normal((periods, 2))
    u[:WARM] = 0.0
    ma, mb = model(True), model(False)
    da, db = mujoco.MjData(ma), mujoco.MjData(mb)
    for k in range(periods):
        da.ctrl[:] = u[k]
        db.ctrl[:] = u[k - d] if k >= d else 0.0
        for _ in range(substeps):
            mujoco.mj_step(ma, da)
            mujoco.mj_step(mb, db)
        if not (np.array_equal(da.qpos, db.qpos) and np.array_equal(da.qvel, db.qvel)):
            return k, float(np.abs(da.qvel - db.qvel).max())
    return None


def main() -> None:
    print(f"MuJoCo {mujoco.__version__}")
    print("| integrator | substeps | delay (periods) | exact shift |")
    print("|---|---|---|---|")
    for integrator in ("Euler", "implicitfast", "RK4"):
        for substeps in (1, 2, 5):
            for d in (1, 2, 3):
                found = first_difference(integrator, substeps, d)
                verdict = (
                    "yes"
                    if found is None
                    else f"no: from period {found[0]} (the torque starts at {WARM}), "
                    f"by {found[1]:.3g} rad/s"
                )
                print(f"| {integrator} | {substeps} | {d} | {verdict} |")


if __name__ == "__main__":
    main()
