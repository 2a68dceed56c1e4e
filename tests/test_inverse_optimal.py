"""The control law (9)/(38) against a numerical minimum of the Hamiltonian (4), and (10) => (8)."""

import numpy as np
import pytest

from ioc_mujoco.paper.inverse_optimal import control as law
from ioc_mujoco.paper.inverse_optimal import cost_terms, hamiltonian, pbar


def random_case(rng, g2_scale=1.0):
    P = np.array([[0.02, 0.01], [0.01, 0.02]]) * rng.uniform(0.2, 2)
    K = np.diag([rng.uniform(1, 100), 1.0])
    B = pbar(P, K)
    return {
        "chi": rng.normal(size=2),
        "rk": rng.normal(size=2),
        "f": rng.normal(size=2),
        "rn": rng.normal(size=2),
        "g2": g2_scale * rng.uniform(0.5, 9),
        "B": B,
    }


def H_of(c, u, r_weight):
    B = c["B"]
    return hamiltonian(
        u, *c["chi"], *c["rk"], *c["f"], *c["rn"], c["g2"], B[0, 0], B[0, 1], B[1, 1], r_weight
    )


def u_of(c, gain):
    B = c["B"]
    return law(*c["f"], *c["rn"], c["g2"], B[0, 0], B[0, 1], B[1, 1], gain)


def test_law_equals_matrix_formula():
    rng = np.random.default_rng(3)
    for _ in range(50):
        c = random_case(rng)
        g = np.array([0.0, c["g2"]])
        h = g @ c["B"] @ (c["f"] - c["rn"])
        J = 0.5 * g @ c["B"] @ g
        assert u_of(c, 1.0) == pytest.approx(-h / (1 + J), rel=1e-12)


def test_half_law_minimizes_hamiltonian_with_L_l_plus_uu():
    rng = np.random.default_rng(4)
    for _ in range(100):
        c = random_case(rng)
        u = u_of(c, 0.5)
        h0 = H_of(c, u, 1.0)
        for du in (1e-3, -1e-3, 0.1, -0.1, 1.0, -1.0):
            assert H_of(c, u + du * max(1, abs(u)), 1.0) > h0
        grid = np.linspace(u - 10 * (1 + abs(u)), u + 10 * (1 + abs(u)), 20001)
        assert abs(grid[np.argmin(H_of(c, grid, 1.0))] - u) <= (grid[1] - grid[0])


def test_printed_law_is_twice_the_minimizer_and_minimizes_with_weight_1_minus_J_over_2():
    rng = np.random.default_rng(5)
    checked = 0
    for _ in range(200):
        c = random_case(rng, g2_scale=0.3)
        J = 0.5 * c["g2"] ** 2 * c["B"][1, 1]
        u9 = u_of(c, 1.0)
        assert u9 == pytest.approx(2 * u_of(c, 0.5), rel=1e-12)
        if J >= 1:
            continue
        checked += 1
        R = (1 - J) / 2
        h0 = H_of(c, u9, R)
        for du in (1e-3, -1e-3, 0.1, -0.1, 1.0, -1.0):
            assert H_of(c, u9 + du * max(1, abs(u9)), R) > h0 - 1e-12
    assert checked > 20


def test_condition_10_implies_passivity_8():
    """Independently of cost_terms' algebra: V from matrices, the model step x = f + g u."""
    rng = np.random.default_rng(6)
    held = 0
    for _ in range(2000):
        c = random_case(rng, g2_scale=0.3)
        B, g = c["B"], np.array([0.0, c["g2"]])
        u = u_of(c, 1.0)
        x_next = c["f"] + g * u
        Vk = 0.5 * (c["chi"] - c["rk"]) @ B @ (c["chi"] - c["rk"])
        Vn = 0.5 * (x_next - c["rn"]) @ B @ (x_next - c["rn"])
        h = g @ B @ (c["f"] - c["rn"])
        y = h + 0.5 * (g @ B @ g) * u
        cond10 = (c["f"] - c["rn"]) @ B @ (c["f"] - c["rn"]) - 2 * Vk <= 0
        _, dv, yu, ell = cost_terms(
            *c["chi"], *c["rk"], *c["f"], *c["rn"], c["g2"], B[0, 0], B[0, 1], B[1, 1], u
        )
        assert dv == pytest.approx(Vn - Vk, rel=1e-9, abs=1e-12)
        assert yu == pytest.approx(y * u, rel=1e-9, abs=1e-12)
        assert (ell >= 0) == cond10
        if cond10:
            held += 1
            assert Vn - Vk <= y * u + 1e-12
    assert held > 100
