import numpy as np
import pytest

from ioc_mujoco.scenario.reference import Constant, Sine, SmoothStep, sample


@pytest.mark.parametrize(
    "shape",
    [Sine(1.4, 0.25), Sine(0.3, 2.0, 0.5, -0.2), Constant(0.7), SmoothStep(-0.5, 1.0, 2.0, 1.5)],
)
def test_velocity_is_the_derivative(shape):
    t = np.linspace(0, 6, 6001)
    q, dq = shape(t)
    h = 1e-6
    fd = (shape(t + h)[0] - shape(t - h)[0]) / (2 * h)
    np.testing.assert_allclose(dq, fd, atol=1e-6)


def test_paper_references():
    t = np.array([0.0, 1.0, 10.0])
    q, dq = sample([Sine(1.4, 0.25), Sine(1.4, 0.34)], t)
    np.testing.assert_allclose(q[:, 0], 1.4 * np.sin(0.25 * t))
    np.testing.assert_allclose(dq[:, 1], 1.4 * 0.34 * np.cos(0.34 * t))


def test_smooth_step_ends():
    q, dq = SmoothStep(0.0, 2.0, 1.0, 0.5)(np.array([0.0, 1.0, 1.5, 3.0]))
    np.testing.assert_allclose(q, [0, 0, 2, 2])
    np.testing.assert_allclose(dq, 0, atol=1e-12)
