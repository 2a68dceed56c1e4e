"""A controller of your own in a dozen lines: a PD law on the sliding variable, with a signal.

    python examples/my_controller.py
    ioc-mujoco run --duration 2 --set 'control.kind="examples/my_controller.py:MyController"'

It follows ioc-mujoco's controller protocol (``ioc_mujoco.control.protocol``): ``reset(arm)``
before a run, ``__call__`` once a control period, and optionally ``signals()``, read after
each call (never before the first), whose values are logged beside the run.
"""

from __future__ import annotations


class MyController:
    def reset(self, arm):
        # arm.n_joints, arm.joint_names, arm.period, arm.torque_limit, and
        # arm.reference(t) -> q, dq, ddq: the trajectory ahead
        self.n = arm.n_joints

    def __call__(self, t, q, dq, q_ref, dq_ref):
        # numpy arrays, once a control period; n torques back, clipped to the limits
        self.s = (dq - dq_ref) + 20.0 * (q - q_ref)
        return -50.0 * self.s

    def signals(self):
        # optional: named floats or arrays, read after each call and logged
        return {"s": self.s}


if __name__ == "__main__":
    import ioc_mujoco

    r = ioc_mujoco.simulate("default", duration=2.0, controller=MyController())
    print("RMS error (rad):", r.summary["rms_error_rad"])
    print("signals:", r.signal_names, r.signals.shape)
